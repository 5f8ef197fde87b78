"""Point, interval and probabilistic scores of RUL predictions, and the IEEE PHM 2012 score.

Pure numpy. Point metrics take ``y_true`` and ``y_pred`` of shape (n_points,) (any unit, the same
for both); sample-based metrics take posterior-predictive ``samples`` of shape
(n_draws, n_points). Bad input (shape mismatch, NaN/inf, empty) raises ``ConfigError`` naming
the argument.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from probrul.errors import ConfigError


def rmse(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Root mean squared error over (n_points,) arrays, in the unit of y."""
    y_true, y_pred = _pair(y_true, "y_true", y_pred, "y_pred")
    return float(np.sqrt(np.mean((y_true - y_pred) ** 2)))


def mae(y_true: np.ndarray, y_pred: np.ndarray) -> float:
    """Mean absolute error over (n_points,) arrays, in the unit of y."""
    y_true, y_pred = _pair(y_true, "y_true", y_pred, "y_pred")
    return float(np.mean(np.abs(y_true - y_pred)))


def picp(y_true: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Prediction interval coverage probability: fraction of ``y_true`` inside [lower, upper].

    By convention in probrul the interval is the central 90 % posterior-predictive interval
    (``interval_from_samples(samples, 0.9)``), so a calibrated model scores about 0.9; any
    interval may be passed. All arguments (n_points,); bounds are inclusive.
    """
    y_true, lower = _pair(y_true, "y_true", lower, "lower")
    _, upper = _pair(y_true, "y_true", upper, "upper")
    _check_ordered(lower, upper)
    return float(np.mean((y_true >= lower) & (y_true <= upper)))


def interval_from_samples(samples: np.ndarray, level: float = 0.9) -> tuple[np.ndarray, np.ndarray]:
    """Central ``level`` interval of each point's samples.

    Args:
        samples: (n_draws, n_points) draws of the predictive distribution.
        level: probability mass inside the interval, in (0, 1).

    Returns:
        (lower, upper), each (n_points,): the (1 - level)/2 and (1 + level)/2 sample quantiles.
    """
    samples = _samples(samples)
    if not 0 < level < 1:
        raise ConfigError(f"level must be in (0, 1), was {level!r}")
    lo, hi = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2], axis=0)
    return lo, hi


def mean_interval_width(lower: np.ndarray, upper: np.ndarray) -> float:
    """Mean of upper - lower over (n_points,) bounds, in the unit of y."""
    lower, upper = _pair(lower, "lower", upper, "upper")
    _check_ordered(lower, upper)
    return float(np.mean(upper - lower))


def crps_from_samples(samples: np.ndarray, y_true: np.ndarray) -> np.ndarray:
    """Continuous ranked probability score of each point's empirical predictive distribution.

    Energy form CRPS = E|X - y| - 1/2 E|X - X'|, with X, X' independent draws from the n samples.
    E|X - X'| over all n^2 ordered pairs equals 2/n^2 sum_i (2i - n - 1) x_(i) for the sorted
    samples x_(1) <= ... <= x_(n), so each point costs O(n log n) time and O(n) memory.

    Args:
        samples: (n_draws, n_points) predictive draws.
        y_true: (n_points,) observed values.

    Returns:
        (n_points,) CRPS in the unit of y (lower is better; a point mass at x scores |x - y|).
    """
    samples = _samples(samples)
    y_true = _finite(y_true, "y_true")
    if y_true.shape != samples.shape[1:]:
        raise ConfigError(f"y_true has shape {y_true.shape}, expected (n_points,) = {samples.shape[1:]} of samples")
    n = samples.shape[0]
    sorted_draws = np.sort(samples, axis=0)
    weights = 2.0 * np.arange(1, n + 1) - n - 1.0
    spread = 2.0 / n**2 * np.tensordot(weights, sorted_draws, axes=(0, 0))
    return np.mean(np.abs(samples - y_true), axis=0) - 0.5 * spread


class Phm2012Score(NamedTuple):
    """IEEE PHM 2012 challenge score: ``accuracy`` (n_bearings,) A_i and ``score`` = their mean."""

    accuracy: np.ndarray
    score: float


def phm2012_score(actual_rul: np.ndarray, predicted_rul: np.ndarray) -> Phm2012Score:
    """The challenge score (shared/phm2012-protocol.md).

    %Er_i = 100 (ActRUL_i - RUL^_i) / ActRUL_i;  A_i = exp(-ln(0.5) Er_i / 5) if Er_i <= 0
    (late prediction: A = 0.5 at Er = -5 %), A_i = exp(+ln(0.5) Er_i / 20) if Er_i > 0
    (early: A = 0.5 at Er = +20 %). Score = mean A_i, 1 is perfect.

    Args:
        actual_rul: (n_bearings,) true RUL at the truncation point, > 0 (any time unit).
        predicted_rul: (n_bearings,) predicted RUL, same unit.
    """
    actual, predicted = _pair(actual_rul, "actual_rul", predicted_rul, "predicted_rul")
    if np.any(actual <= 0):
        raise ConfigError(f"actual_rul must be positive (it divides the error), was {actual.tolist()}")
    er = 100.0 * (actual - predicted) / actual
    scale = np.where(er <= 0, 5.0, 20.0)
    accuracy = np.exp(np.log(0.5) * np.abs(er) / scale)
    return Phm2012Score(accuracy=accuracy, score=float(np.mean(accuracy)))


def _finite(x, name: str) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"{name} must be numeric, was {type(x).__name__}") from None
    if arr.size == 0:
        raise ConfigError(f"{name} is empty")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{name} holds NaN or inf at index {int(np.argmax(~np.isfinite(arr.ravel())))}")
    return arr


def _pair(a, a_name: str, b, b_name: str) -> tuple[np.ndarray, np.ndarray]:
    """Two finite (n_points,) arrays of the same shape."""
    a, b = _finite(a, a_name), _finite(b, b_name)
    if a.ndim != 1 or a.shape != b.shape:
        raise ConfigError(f"{a_name} {a.shape} and {b_name} {b.shape} must both be (n_points,)")
    return a, b


def _samples(samples) -> np.ndarray:
    samples = _finite(samples, "samples")
    if samples.ndim != 2:
        raise ConfigError(f"samples must be (n_draws, n_points), was shape {samples.shape}")
    return samples


def _check_ordered(lower: np.ndarray, upper: np.ndarray) -> None:
    if np.any(lower > upper):
        raise ConfigError(f"lower exceeds upper at index {int(np.argmax(lower > upper))}")
