"""Kernel MMD: about 0 for one distribution, growing with shift; eq. 28 weights."""

import numpy as np
import pytest
import torch

from probrul.errors import ConfigError, DataError
from probrul.inference.mmd import median_bandwidth, mmd2, physics_weights


@pytest.fixture
def rng():
    return np.random.default_rng(0)


def test_identical_distribution_near_zero_and_grows_with_shift(rng):
    x = rng.normal(size=(200, 3))
    same = float(mmd2(x, rng.normal(size=(200, 3))))
    shifted = [float(mmd2(x, rng.normal(size=(200, 3)) + s)) for s in (0.5, 1.0, 2.0)]
    assert abs(same) < 0.01
    assert same < shifted[0] < shifted[1] < shifted[2]


def test_estimators_on_hand_computed_cases(rng):
    x = rng.normal(size=(30, 2))
    assert float(mmd2(x, x, unbiased=False)) == pytest.approx(0.0, abs=1e-12)
    # two single points far apart: kernel ~ 0 between them, 1 with themselves -> MMD^2 = 2
    assert float(mmd2([[0.0]], [[100.0]], bandwidths=[1.0], unbiased=False)) == pytest.approx(2.0)
    # x = y = {0, 1}, sigma 1, c = k(0, 1) = exp(-1/2): unbiased xx = yy = c, xy = (1 + c) / 2
    pts = [[0.0], [1.0]]
    c = np.exp(-0.5)
    assert float(mmd2(pts, pts, bandwidths=[1.0])) == pytest.approx(c - 1.0)


def test_torch_loss_has_finite_gradients():
    torch.manual_seed(0)
    x = torch.randn(64, 4, requires_grad=True)
    y = torch.randn(64, 4) + 1.0
    loss = mmd2(x, torch.cat([y, x[:1].detach()]))  # a duplicate point: distance 0 in the graph
    loss.backward()
    assert loss.item() > 0 and torch.isfinite(x.grad).all() and x.grad.abs().sum() > 0


def test_median_bandwidth():
    pts = torch.tensor([[0.0], [1.0], [3.0]], dtype=torch.float64)  # distances 1, 2, 3
    assert float(median_bandwidth(pts)) == pytest.approx(2.0)
    assert float(median_bandwidth(torch.zeros(4, 2))) == 1.0


def test_physics_weights_favour_closest_source(rng):
    target = rng.normal(size=(100, 3))
    sources = [rng.normal(size=(100, 3)) + shift for shift in (3.0, 0.2, 1.5)]
    w = physics_weights(sources, target)
    assert w.shape == (3,) and w.sum() == pytest.approx(1.0)
    assert np.argmax(w) == 1 and w[1] > w[2] > w[0]


def test_physics_weights_scale_free_and_guarded(rng):
    target = rng.normal(size=(50, 2))
    sources = [target + 0.5, target.copy()]  # the second is the target itself: MMD 0 -> floor
    w = physics_weights(sources, target)
    assert np.all(np.isfinite(w)) and w[1] > 0.99
    scaled = physics_weights([s * [1.0, 1e6] for s in sources], target * [1.0, 1e6])
    np.testing.assert_allclose(scaled, w, rtol=1e-9)  # standardised: units do not matter
    same = physics_weights([target, target], target)
    np.testing.assert_allclose(same, [0.5, 0.5])


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda: mmd2(np.zeros((3, 2)), np.zeros((3, 3))), DataError, "same dimension"),
        (lambda: mmd2(np.zeros((1, 2)), np.zeros((3, 2))), DataError, "unbiased=False"),
        (lambda: mmd2(np.zeros(3), np.zeros(3)), DataError, r"\(n_samples, d\)"),
        (lambda: mmd2(np.zeros((3, 1)), np.ones((3, 1)), bandwidths=[0.0]), ConfigError, "positive"),
        (lambda: physics_weights([], np.zeros((3, 2))), DataError, "at least one source"),
        (lambda: physics_weights([np.zeros((3, 2))], np.zeros((3, 3))), DataError, "same d"),
        (lambda: physics_weights([np.full((3, 2), np.nan)], np.zeros((3, 2))), DataError, "NaN"),
    ],
    ids=["dims", "unbiased-small", "1d", "bandwidth", "no-source", "ragged-d", "nan"],
)
def test_bad_input(call, error, match):
    with pytest.raises(error, match=match):
        call()
