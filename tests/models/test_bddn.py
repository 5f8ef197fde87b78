"""The Bayesian deep dual network: shapes, randomness of weights, GRU equations, gradient reversal."""

import pyro
import pytest
import torch
from pyro import poutine
from pyro.infer.autoguide import AutoNormal

from probrul.errors import ConfigError, DataError
from probrul.models.bddn import NOISE_INIT, BayesGRU, BDDN, BDDNConfig, grad_reverse, iid_normal_prior, init_loc


@pytest.fixture(autouse=True)
def one_thread():
    """The CPUs are shared: one torch thread is faster than two contending ones."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _inputs(n=4, channels=1, seq_len=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    return torch.rand(n, seq_len, 16, generator=g), torch.rand(n, channels, 80, 80, generator=g)


@pytest.mark.parametrize("channels", [1, 2], ids=["one-channel", "h-and-v"])
def test_shapes(channels):
    """Shapes, and values that depend on the inputs: with one network fixed (the guide's median
    at its LeCun initialisation, so the sigmoid is not saturated), each row's outputs are those
    of the row alone, the fused feature is [GRU(features), CNN(images)] with each half moved by
    its own input only (every image channel counts), and dropout acts in training only, after G."""
    cfg = BDDNConfig(in_channels=channels, seq_len=5)
    net = BDDN(cfg)
    f, v = _inputs(channels=channels, seq_len=5)
    prior_draw = net(f, v)
    assert prior_draw.noise_scale.shape == () and float(prior_draw.noise_scale) > 0
    assert bool(((prior_draw.mean >= 0) & (prior_draw.mean <= 1)).all())  # a prior draw may saturate
    f2, v2 = _inputs(channels=channels, seq_len=5, seed=1)
    g = cfg.gru_hidden
    with pyro.get_param_store().scope(), torch.no_grad():
        torch.manual_seed(0)
        guide = AutoNormal(net, init_loc_fn=init_loc)
        guide(f, v)
        fixed = poutine.condition(net, data=guide.median())
        net.eval()
        out = fixed(f, v)
        assert out.fused.shape == (4, cfg.fused_dim) == (4, g + cfg.cnn_out) == (4, 64)
        assert out.mean.shape == (4,) and out.noise_scale.shape == ()
        assert bool(torch.isfinite(out.fused).all()) and bool(((out.mean > 0.01) & (out.mean < 0.99)).all())
        assert float(out.noise_scale) == pytest.approx(NOISE_INIT)
        assert torch.equal(fixed(f, v).mean, out.mean)  # eval: one network, one answer
        # rows are independent, and differ because their inputs do
        alone = fixed(f[2:3], v[2:3])
        torch.testing.assert_close(alone.fused, out.fused[2:3], rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(alone.mean, out.mean[2:3], rtol=1e-5, atol=1e-6)
        assert float(out.mean.std()) > 1e-3 and float(torch.cdist(out.fused, out.fused).triu(1).max()) > 1e-2
        # new features move the GRU half only; new images (or their last channel) the CNN half only
        by_features, by_images = fixed(f2, v), fixed(f, v2)
        v_last = v.clone()
        v_last[:, -1] = v2[:, -1]
        by_last_channel = fixed(f, v_last)
        for moved, half, kept in ((by_features, slice(0, g), slice(g, None)), (by_images, slice(g, None), slice(0, g)),
                                  (by_last_channel, slice(g, None), slice(0, g))):
            assert (moved.fused[:, half] - out.fused[:, half]).abs().max() > 1e-3
            assert torch.equal(moved.fused[:, kept], out.fused[:, kept])
            assert (moved.mean - out.mean).abs().max() > 1e-4
        # training mode: dropout on the fused feature, before the regressor
        net.train()
        torch.manual_seed(1)
        train_a = fixed(f, v)
        torch.manual_seed(2)
        train_b = fixed(f, v)
        assert torch.equal(train_a.fused, out.fused)
        assert not torch.allclose(train_a.mean, train_b.mean) and not torch.allclose(train_a.mean, out.mean)


def test_observation_site_covers_source_rows_only():
    net = BDDN(BDDNConfig())
    f, v = _inputs(n=6)
    trace = poutine.trace(net).get_trace(f, v, torch.full((4,), 0.5), torch.full((4,), 3.0))
    site = trace.nodes["rul"]
    assert site["is_observed"] and site["value"].shape == (4,)
    assert torch.equal(site["scale"], torch.full((4,), 3.0))


def test_prior_draws_differ_but_guide_median_is_deterministic():
    net = BDDN(BDDNConfig())
    net.eval()
    f, v = _inputs()
    assert not torch.allclose(net(f, v).fused, net(f, v).fused)  # every call draws new weights
    with pyro.get_param_store().scope():
        guide = AutoNormal(net, init_loc_fn=init_loc, init_scale=0.01)
        guide(f, v)
        draws = [poutine.condition(net, data=guide())(f, v).mean for _ in range(2)]
        medians = [poutine.condition(net, data=guide.median())(f, v).mean for _ in range(2)]
    assert not torch.allclose(*draws)
    assert torch.equal(*medians)


@pytest.mark.parametrize("hidden, reset_open", [(5, True), (1, False)], ids=["H5-reset-open", "H1"])
def test_gru_is_eqs_17_to_20(hidden, reset_open):
    """Against torch.nn.GRU with mapped weights. torch's update gate is 1 - z of eq. 17 (its
    weights are negated); its reset multiplies W_hn h, eq. 19's multiplies h before W_h, which
    agree for H = 1, or for any H with the reset gate held open (b_r = 50, r = 1)."""
    inputs = 3
    gru = BayesGRU(inputs, hidden, iid_normal_prior(0.5))
    x = torch.randn(2, 4, inputs)
    trace = poutine.trace(gru).get_trace(x)
    if reset_open:
        trace.nodes["reset.bias"]["value"] = torch.full((hidden,), 50.0)
    w = {name: trace.nodes[name]["value"] for name in trace.stochastic_nodes}
    ref = torch.nn.GRU(inputs, hidden, batch_first=True)
    wz, wr, wh = w["update.weight"], w["reset.weight"], w["candidate.weight"]
    with torch.no_grad():  # torch's gate order: reset, update, candidate
        ref.weight_ih_l0.copy_(torch.cat([wr[:, hidden:], -wz[:, hidden:], wh[:, hidden:]]))
        ref.weight_hh_l0.copy_(torch.cat([wr[:, :hidden], -wz[:, :hidden], wh[:, :hidden]]))
        ref.bias_ih_l0.copy_(torch.cat([w["reset.bias"], -w["update.bias"], w["candidate.bias"]]))
        ref.bias_hh_l0.zero_()
        _, h_ref = ref(x)
    h_ours = poutine.replay(gru, trace=trace)(x)
    torch.testing.assert_close(h_ours, h_ref[0], rtol=1e-5, atol=1e-6)


def test_grad_reverse_flips_and_scales_the_gradient():
    x = torch.randn(3, 4, requires_grad=True)
    c = torch.randn(3, 4)
    y = grad_reverse(x, 0.5)
    assert torch.equal(y, x)
    (y * c).sum().backward()
    torch.testing.assert_close(x.grad, -0.5 * c)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"cnn_channels": ()}, "cnn_channels"),
        ({"prior": "laplace"}, "prior must be one of"),
        ({"image_size": 32}, "image_size must be >= 40"),
        ({"dropout": 1.0}, "dropout"),
        ({"noise_scale": 0.0}, "noise_scale"),
        ({"seq_len": 0}, "seq_len"),
    ],
    ids=["no-blocks", "prior", "image-too-small", "dropout", "noise", "seq-len"],
)
def test_config_rejects(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        BDDNConfig(**kwargs)


@pytest.mark.parametrize(
    "features, images, match",
    [
        (torch.zeros(3, 7, 16), torch.zeros(3, 1, 80, 80), r"features must have shape \(n, 8, 16\)"),
        (torch.zeros(3, 8, 16), torch.zeros(3, 2, 80, 80), r"images must have shape \(n, 1, 80, 80\)"),
        (torch.zeros(3, 8, 16), torch.zeros(2, 1, 80, 80), "same rows"),
        (torch.full((3, 8, 16), float("nan")), torch.zeros(3, 1, 80, 80), "NaN"),
    ],
    ids=["window", "channels", "rows", "nan"],
)
def test_check_inputs_rejects(features, images, match):
    with pytest.raises(DataError, match=match):
        BDDN(BDDNConfig()).check_inputs(features, images)


def test_elapsed_input_reaches_the_regressor_but_not_the_discriminators_features():
    """With ``elapsed_input`` the last feature column is the time since FPT: it moves the mean RUL
    and leaves the fused feature (what G gives the discriminators) as it is."""
    net = BDDN(BDDNConfig(elapsed_input=True))
    net.eval()
    f, v = _inputs()
    early = torch.cat([f, torch.zeros(4, 8, 1)], dim=-1)
    late = torch.cat([f, torch.full((4, 8, 1), 2.0)], dim=-1)
    guide = AutoNormal(net, init_loc_fn=init_loc)
    with pyro.get_param_store().scope(), torch.no_grad():
        torch.manual_seed(0)
        guide(early, v)  # LeCun-initialised means: a network whose sigmoid is not saturated
        median = poutine.condition(net, data=guide.median())
        out_a, out_b = median(early, v), median(late, v)
    assert torch.equal(out_a.fused, out_b.fused)
    assert (out_a.mean - out_b.mean).abs().max() > 1e-3
    with pytest.raises(DataError, match=r"\(n, 8, 17\).*the last the elapsed time"):
        net.check_inputs(f, v)
