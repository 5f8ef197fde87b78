"""Held-out-source interval calibration: the shift noise it adds, and the widening."""

import numpy as np
import pytest

from probrul.errors import ConfigError
from probrul.inference.intervals import shift_noise_sd, widen


def test_noise_matches_a_constant_bias_of_sharp_draws():
    y = np.linspace(1.0, 0.0, 30)
    draws = np.tile(y + 0.2, (50, 1))  # no spread, 0.2 off everywhere
    assert shift_noise_sd([y], [draws]) == pytest.approx(0.2)


def test_noise_is_zero_when_the_predictive_already_covers_the_error():
    rng = np.random.default_rng(0)
    y = np.linspace(1.0, 0.0, 40)
    draws = y + rng.normal(0.0, 0.3, size=(400, 40)) + 0.05  # spread 0.3 > error 0.05
    assert shift_noise_sd([y], [draws]) == 0.0


def test_noise_weighs_each_held_out_bearing_equally():
    rng = np.random.default_rng(1)
    long_y, short_y = rng.uniform(size=500), rng.uniform(size=5)
    sharp = lambda y, bias: np.tile(y + bias, (10, 1))  # noqa: E731
    sd = shift_noise_sd([long_y, short_y], [sharp(long_y, 0.1), sharp(short_y, 0.3)])
    assert sd == pytest.approx(np.sqrt((0.1**2 + 0.3**2) / 2))  # not dominated by the 500 snapshots


def test_noise_subtracts_the_predictive_variance():
    rng = np.random.default_rng(2)
    y = np.zeros(2000)
    error = rng.normal(0.0, 0.25, size=2000)
    draws = error + rng.normal(0.0, 0.1, size=(300, 2000))  # spread 0.1 about an error of rms 0.25
    # widened spread^2 = 0.1^2 + sd^2 must equal the mean squared error
    assert shift_noise_sd([y], [draws]) == pytest.approx(np.sqrt(np.mean(error**2) - 0.1**2), rel=0.02)


def test_bad_shapes_are_named():
    with pytest.raises(ConfigError, match=r"draws must be \(num_samples, 3\)"):
        shift_noise_sd([np.zeros(3)], [np.zeros((5, 4))])
    with pytest.raises(ConfigError, match="one draws array per truth"):
        shift_noise_sd([np.zeros(3)], [])


def test_widen_adds_the_noise_and_clips():
    rng = np.random.default_rng(3)
    samples = np.full((4000, 3), 0.5, dtype=np.float32)
    wide = widen(samples, 0.1, rng)
    assert wide.shape == samples.shape and wide.dtype == samples.dtype
    np.testing.assert_allclose(wide.std(axis=0), 0.1, rtol=0.05)
    assert widen(np.full((100, 2), 0.95), 0.5, rng).max() <= 1.0
    np.testing.assert_array_equal(widen(samples, 0.0, rng), samples)


def test_one_source_bearing_cannot_be_held_out():
    from types import SimpleNamespace

    from probrul.pipeline.fit import held_out_source_interval

    prepared = SimpleNamespace(regions=[object()], sources=[object()], weights=None)
    out, truths, draws = held_out_source_interval(prepared, task=None, num_samples=10)
    assert truths == [] and draws == []
    assert out["noise_sd"] == 0.0 and out["held_out"] == [] and "none can be held out" in out["warning"]
