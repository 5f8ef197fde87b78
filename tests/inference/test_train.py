"""BDDN training: ELBO estimator, weighted adversarial term, a learnable toy problem, variants, I/O."""

import numpy as np
import pyro
import pytest
import torch
from pyro.infer import Trace_ELBO

from probrul.errors import ConfigError, DataError
from probrul.inference.train import (
    FittedBDDN,
    SourceRegion,
    _make_discriminators,
    _make_guide,
    _setup_guide,
    domain_loss,
    elbo_loss,
    fit_bddn,
)
from probrul.metrics import interval_from_samples, picp, rmse
from probrul.models.bddn import BDDN, BDDNConfig


@pytest.fixture(autouse=True)
def one_thread():
    """The CPUs are shared: one torch thread is faster than two contending ones."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def _region(n, seed):
    """Windows of 4 snapshots of 16 uniform features; RUL = feature 0 of the last snapshot."""
    g = torch.Generator().manual_seed(seed)
    features = torch.rand(n, 4, 16, generator=g)
    images = 0.1 * torch.rand(n, 1, 80, 80, generator=g)
    return SourceRegion(features, images, features[:, -1, 0].clone())


@pytest.fixture(scope="module")
def toy():
    return [_region(48, 1), _region(48, 2)], _region(32, 3)[:2]


def test_elbo_loss_equals_trace_elbo():
    net = BDDN(BDDNConfig(seq_len=4))
    net.eval()  # no dropout: both estimators then draw the same numbers in the same order
    r = _region(6, 0)
    scale = torch.full((6,), 2.0)
    with pyro.get_param_store().scope():
        guide = _make_guide(net, 0.01)
        _setup_guide(net, guide)
        pyro.set_rng_seed(5)
        ours, out = elbo_loss(net, guide, r.features, r.images, r.rul, obs_scale=scale)
        pyro.set_rng_seed(5)
        ref = Trace_ELBO(max_plate_nesting=1).differentiable_loss(net, guide, r.features, r.images, r.rul, scale)
    torch.testing.assert_close(ours, ref)
    assert out.fused.shape == (6, 64)


def test_zero_weight_discriminator_gets_no_gradient():
    config = BDDNConfig()
    discs = _make_discriminators(2, config)
    fused = torch.randn(10, config.fused_dim, requires_grad=True)
    region = torch.tensor([0, 1] * 3)
    total, bce = domain_loss(fused[:6], region, fused[6:], discs, torch.tensor([1.0, 0.0]))
    total.backward()
    assert all(p.grad is not None and bool(p.grad.abs().sum() > 0) for p in discs[0].parameters())
    assert all(p.grad is None for p in discs[1].parameters())
    assert bce[1] == 0 and 0 < float(bce[0]) == pytest.approx(float(total.detach()))
    # the feature extractor receives the reversed gradient of what D_0 minimises
    fused_plain = fused.detach().clone().requires_grad_()
    logit_s, logit_t = discs[0](fused_plain[:6][region == 0]), discs[0](fused_plain[6:])
    plain = 0.5 * (
        torch.nn.functional.binary_cross_entropy_with_logits(logit_s, torch.ones_like(logit_s))
        + torch.nn.functional.binary_cross_entropy_with_logits(logit_t, torch.zeros_like(logit_t))
    )
    plain.backward()
    torch.testing.assert_close(fused.grad, -fused_plain.grad)


NOISE_SD = 0.1  # of the labels of _noisy_region


def _noisy_region(n, seed):
    """RUL = 0.2 + 0.6 x feature 0 of the last snapshot + Normal(0, NOISE_SD) (4 sd from 0 and 1,
    so clipping to [0, 1] almost never acts): a 90 % predictive interval must cover about 90 %."""
    g = torch.Generator().manual_seed(seed)
    features = torch.rand(n, 4, 16, generator=g)
    images = 0.1 * torch.rand(n, 1, 80, 80, generator=g)
    truth = 0.2 + 0.6 * features[:, -1, 0]
    return SourceRegion(features, images, (truth + NOISE_SD * torch.randn(n, generator=g)).clamp(0, 1)), truth.numpy()


@pytest.mark.slow
def test_fit_learns_a_known_function_with_calibrated_intervals():
    """The mean recovers the noise-free function; the 90 % interval covers 90 % of fresh noisy
    labels to within 3 binomial standard errors of the number of test points (too narrow and too
    wide both fail: measured 0.87-0.94 over seeds 0-6; the noise-free label would be covered by
    any interval that is wide enough)."""
    (a, _), (b, _), (t, _) = _noisy_region(128, 1), _noisy_region(128, 2), _noisy_region(32, 3)
    fit = fit_bddn([a, b], t[:2], variant="V1", iterations=100, batch_size=64, lr=1e-2, seed=0, progress=False)
    test, truth = _noisy_region(400, 4)
    y = test.rul.numpy()
    samples = fit.predict(test.features, test.images, num_samples=200)
    assert samples.shape == (200, 400) and samples.min() >= 0 and samples.max() <= 1
    constant = rmse(truth, np.full_like(truth, truth.mean()))  # 0.6 / sqrt(12)
    assert rmse(truth, fit.predict_mean(test.features, test.images)) < 0.6 * constant
    assert rmse(truth, samples.mean(axis=0)) < 0.6 * constant
    lower, upper = interval_from_samples(samples, 0.9)
    se = np.sqrt(0.9 * 0.1 / len(y))  # 0.015 for 400 points
    assert abs(picp(y, lower, upper) - 0.9) < 3 * se
    # no narrower than the label noise alone allows, and well below the [0, 1] range
    assert 2 * 1.645 * NOISE_SD * 0.9 < float(np.mean(upper - lower)) < 0.6
    assert fit.history["loss"].shape == (100,) and fit.history["bce"].shape == (100, 2)


def test_same_seed_same_fit_and_caller_state_untouched(toy):
    source, target = toy
    pyro.clear_param_store()
    pyro.param("callers_param", torch.ones(2))
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    kwargs = dict(variant="V1", iterations=4, batch_size=16, lr=1e-2, progress=False)
    a = fit_bddn(source, target, seed=7, **kwargs)
    b = fit_bddn(source, target, seed=7, **kwargs)
    c = fit_bddn(source, target, seed=8, **kwargs)
    assert torch.equal(torch.rand(1), expected_next)  # fits draw inside fork_rng
    assert set(pyro.get_param_store().keys()) == {"callers_param"}
    np.testing.assert_array_equal(a.history["loss"], b.history["loss"])
    assert not np.array_equal(a.history["loss"], c.history["loss"])
    t = source[0]
    np.testing.assert_array_equal(a.predict(t.features, t.images, 5, seed=1), b.predict(t.features, t.images, 5, seed=1))
    assert not np.array_equal(a.predict(t.features, t.images, 5, seed=1), a.predict(t.features, t.images, 5, seed=2))


def test_save_load_round_trip(toy, tmp_path):
    source, target = toy
    fit = fit_bddn(source, target, region_weights=[0.7, 0.3], variant="full", iterations=3, batch_size=16, progress=False)
    path = fit.save(tmp_path / "bddn.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["bddn.pt"]  # no temp file left
    loaded = FittedBDDN.load(path)
    t = source[1]
    np.testing.assert_array_equal(loaded.predict(t.features, t.images, 10, seed=3), fit.predict(t.features, t.images, 10, seed=3))
    np.testing.assert_array_equal(loaded.predict_mean(t.features, t.images), fit.predict_mean(t.features, t.images))
    assert loaded.variant == "full" and loaded.config == fit.config
    np.testing.assert_allclose(loaded.region_weights, [0.7, 0.3], rtol=1e-6)
    np.testing.assert_array_equal(loaded.history["loss"], fit.history["loss"])
    for p, q in zip(loaded.discriminators.parameters(), fit.discriminators.parameters()):
        assert torch.equal(p, q)
    (tmp_path / "junk.pt").write_bytes(b"not a model")
    with pytest.raises(DataError, match="cannot read fitted BDDN"):
        FittedBDDN.load(tmp_path / "junk.pt")


@pytest.mark.parametrize("variant, n_disc", [("dann", 1), ("mmd", 0), ("V2", 2)])
def test_baselines_and_variants_run(toy, variant, n_disc):
    source, target = toy
    fit = fit_bddn(source, target, variant=variant, iterations=2, batch_size=16, progress=False)
    assert len(fit.discriminators) == n_disc
    assert fit.history["bce"].shape == (2, n_disc)
    assert np.isfinite(fit.history["domain"]).all()


def test_callback_stops_early(toy):
    source, target = toy
    seen = []
    fit = fit_bddn(source, target, variant="V1", iterations=50, batch_size=16, progress=False,
                   callback=lambda it, rec: seen.append(rec["loss"]) or it == 2)
    assert len(seen) == 3 and fit.history["loss"].tolist() == seen


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"variant": "V7"}, ConfigError, "variant must be one of"),
        ({"variant": "full"}, ConfigError, "needs region_weights"),
        ({"variant": "V1", "region_weights": [0.5, 0.5]}, ConfigError, "uniformly; pass region_weights=None"),
        ({"variant": "V3", "region_weights": [1.0]}, ConfigError, "one weight per source region"),
        ({"variant": "V3", "region_weights": [0.5, 0.6]}, ConfigError, "sum to 1"),
        ({"variant": "V1", "batch_size": 2}, ConfigError, "batch_size must be at least 3"),
        ({"variant": "V1", "lr": 0.0}, ConfigError, "lr must be positive"),
    ],
    ids=["unknown-variant", "missing-weights", "weights-for-uniform", "weights-length", "weights-sum", "batch", "lr"],
)
def test_fit_rejects_bad_arguments(toy, kwargs, error, match):
    source, target = toy
    with pytest.raises(error, match=match):
        fit_bddn(source, target, iterations=1, progress=False, **kwargs)


def test_fit_rejects_bad_data(toy):
    source, target = toy
    f, v, y = source[0]
    with pytest.raises(DataError, match=r"rul must be the normalised RUL in \[0, 1\]"):
        fit_bddn([SourceRegion(f, v, y * 3)], target, variant="V1", iterations=1, progress=False)
    with pytest.raises(DataError, match=r"target: features must have shape \(n, 4, 16\)"):
        fit_bddn(source, (target[0][:, :3], target[1]), variant="V1", iterations=1, progress=False)
    with pytest.raises(DataError, match="one label per row"):
        fit_bddn([SourceRegion(f, v, y[:-1])], target, variant="V1", iterations=1, progress=False)
