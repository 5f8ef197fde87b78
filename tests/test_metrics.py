"""Point, interval, CRPS and PHM 2012 metrics against hand-computed and closed-form values."""

import math

import numpy as np
import pytest
from scipy.stats import norm

from probrul.errors import ConfigError
from probrul.metrics import (
    crps_from_samples,
    interval_from_samples,
    mae,
    mean_interval_width,
    phm2012_score,
    picp,
    rmse,
)


def test_rmse_mae_by_hand():
    y, yhat = np.array([1.0, 2.0, 3.0, 4.0]), np.array([2.0, 2.0, 1.0, 4.0])  # errors 1, 0, -2, 0
    assert rmse(y, yhat) == pytest.approx(math.sqrt(5 / 4))
    assert mae(y, yhat) == pytest.approx(3 / 4)


def test_picp_and_width():
    y = np.array([0.0, 1.0, 2.0, 3.0])
    lo, hi = np.array([0.0, 1.5, 1.0, -1.0]), np.array([1.0, 2.0, 3.0, 2.0])  # in (edge), out, in, out
    assert picp(y, lo, hi) == 0.5
    assert mean_interval_width(lo, hi) == pytest.approx((1.0 + 0.5 + 2.0 + 3.0) / 4)


def test_interval_from_samples():
    samples = np.tile(np.arange(1001.0)[:, None], (1, 2)) + [0.0, 10.0]  # (1001, 2), uniform 0..1000
    lo, hi = interval_from_samples(samples, 0.9)
    np.testing.assert_allclose(lo, [50.0, 60.0])
    np.testing.assert_allclose(hi, [950.0, 960.0])


def test_crps_point_mass_is_absolute_error():
    samples = np.full((7, 3), 2.0)
    np.testing.assert_allclose(crps_from_samples(samples, np.array([2.0, 5.0, -1.0])), [0.0, 3.0, 3.0])


def test_crps_matches_pairwise_definition():
    rng = np.random.default_rng(1)
    samples, y = rng.normal(size=(50, 4)), rng.normal(size=4)
    pairwise = np.abs(samples - y).mean(0) - 0.5 * np.abs(samples[:, None] - samples[None]).mean((0, 1))
    np.testing.assert_allclose(crps_from_samples(samples, y), pairwise, rtol=1e-12)


def test_crps_of_normal_samples_matches_closed_form():
    mu, sigma, y = 1.0, 2.0, np.array([1.0, 2.5, -4.0])
    samples = np.random.default_rng(0).normal(mu, sigma, size=(200_000, 1)) * np.ones(3)
    z = (y - mu) / sigma
    exact = sigma * (z * (2 * norm.cdf(z) - 1) + 2 * norm.pdf(z) - 1 / math.sqrt(math.pi))
    np.testing.assert_allclose(crps_from_samples(samples, y), exact, rtol=0.01)


@pytest.mark.parametrize(
    "predicted, accuracy",
    [(100.0, 1.0), (105.0, 0.5), (80.0, 0.5), (110.0, 0.25), (60.0, 0.25)],
    ids=["exact", "late-Er-5", "early-Er+20", "late-Er-10", "early-Er+40"],
)
def test_phm2012_accuracy(predicted, accuracy):
    a, score = phm2012_score(np.array([100.0]), np.array([predicted]))
    assert a[0] == pytest.approx(accuracy) and score == pytest.approx(accuracy)


def test_phm2012_mean_over_bearings():
    result = phm2012_score(np.array([5730.0, 339.0]), np.array([5730.0, 339.0 * 1.05]))
    np.testing.assert_allclose(result.accuracy, [1.0, 0.5])
    assert result.score == pytest.approx(0.75)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: rmse(np.ones(3), np.ones(4)), r"y_true \(3,\) and y_pred \(4,\) must both be \(n_points,\)"),
        (lambda: mae(np.array([1.0, np.nan]), np.ones(2)), "y_true holds NaN or inf at index 1"),
        (lambda: picp(np.ones(2), np.ones(2), np.zeros(2)), "lower exceeds upper at index 0"),
        (lambda: interval_from_samples(np.ones(5)), r"samples must be \(n_draws, n_points\)"),
        (lambda: interval_from_samples(np.ones((5, 2)), 1.0), r"level must be in \(0, 1\)"),
        (lambda: crps_from_samples(np.ones((5, 2)), np.ones(3)), r"y_true has shape \(3,\), expected"),
        (lambda: crps_from_samples(np.full((5, 2), np.inf), np.ones(2)), "samples holds NaN or inf"),
        (lambda: phm2012_score(np.array([0.0]), np.array([1.0])), "actual_rul must be positive"),
        (lambda: rmse(np.array([]), np.array([])), "y_true is empty"),
    ],
    ids=["shape", "nan", "order", "samples-1d", "level", "crps-shape", "crps-inf", "phm-zero", "empty"],
)
def test_bad_input(call, match):
    with pytest.raises(ConfigError, match=match):
        call()
