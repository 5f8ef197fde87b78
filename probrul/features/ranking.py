"""Rank degradation features by monotonicity, prognosability and trendability (Section IV-A, Fig. 6).

The paper keeps the top 16 of the 32 Table II features but gives neither the formulas nor how the
three indices are combined. probrul uses the standard definitions (Coble & Hines, PHM 2009;
Lei et al., MSSP 104, 2018) over U run-to-failure units, for each feature column:

::

    trajectories [(n_u, F)] ──moving mean (window w)──> smoothed s_u
    monotonicity   = mean_u |#(diff s_u > 0) - #(diff s_u < 0)| / (n_u - 1)
    prognosability = exp(-std_u(s_u[-1]) / mean_u |s_u[-1] - s_u[0]|)
    trendability   = min over unit pairs |corr(r_u, r_v)|, r_u = s_u resampled to the shortest n_u
                     (one unit: |corr(r_u, time)|)
    score          = w_M monotonicity + w_P prognosability + w_T trendability, weights summing to 1
                     (equal thirds by default: the mean of the three, each in [0, 1])

Smoothing: raw snapshot features are noisy, and unsmoothed monotonicity of a rising but noisy
feature is near 0; a centred moving mean of ``window`` snapshots (default 5, shrunk at the ends)
is applied before all three indices. A feature that is constant over a unit has correlation 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import uniform_filter1d

from probrul.errors import ConfigError, DataError

DEFAULT_WINDOW = 5  # snapshots; 5 min of PRONOSTIA resampled to one snapshot a minute
DEFAULT_WEIGHTS = (1 / 3, 1 / 3, 1 / 3)  # monotonicity, prognosability, trendability


@dataclass(frozen=True)
class FeatureScores:
    """The three indices and the combined score of each feature, each (F,) in [0, 1]."""

    monotonicity: np.ndarray
    prognosability: np.ndarray
    trendability: np.ndarray
    score: np.ndarray


def rank_features(
    trajectories: Sequence[np.ndarray],
    *,
    window: int = DEFAULT_WINDOW,
    weights: tuple[float, float, float] = DEFAULT_WEIGHTS,
) -> tuple[np.ndarray, FeatureScores]:
    """Order the features of ``trajectories`` from best to worst combined score.

    Args:
        trajectories: one (n_u, F) array per unit, rows in time order (e.g. the source bearings
            from FPT to end of life); n_u >= 3.
        window: moving-mean length in snapshots (1: no smoothing).
        weights: non-negative weights of monotonicity, prognosability and trendability;
            normalised to sum to 1.

    Returns:
        (order (F,) feature indices, best first, ties kept in column order; the scores).
    """
    units = _check(trajectories, window)
    w = np.asarray(weights, dtype=float)
    if w.shape != (3,) or np.any(w < 0) or not w.sum() > 0:
        raise ConfigError(f"weights must be 3 non-negative numbers, not all 0, was {weights!r}")
    w = w / w.sum()
    smooth = [uniform_filter1d(u, size=window, axis=0, mode="nearest") for u in units]
    mono, prog, trend = monotonicity(smooth), prognosability(smooth), trendability(smooth)
    score = w[0] * mono + w[1] * prog + w[2] * trend
    order = np.argsort(-score, kind="stable")
    return order, FeatureScores(mono, prog, trend, score)


def select_top(
    trajectories: Sequence[np.ndarray],
    k: int = 16,
    *,
    window: int = DEFAULT_WINDOW,
    weights: tuple[float, float, float] = DEFAULT_WEIGHTS,
) -> np.ndarray:
    """The ``k`` best feature columns (indices into F, best first); 16 in the paper."""
    order, _ = rank_features(trajectories, window=window, weights=weights)
    if not (isinstance(k, (int, np.integer)) and 1 <= k <= order.size):
        raise ConfigError(f"k must be an integer in 1..{order.size} features, was {k!r}")
    return order[:k]


def monotonicity(units: Sequence[np.ndarray]) -> np.ndarray:
    """(F,) mean over units of |#positive - #negative steps| / (n_u - 1); 1 for a monotone feature."""
    per_unit = [np.abs(np.sum(np.sign(np.diff(u, axis=0)), axis=0)) / (u.shape[0] - 1) for u in units]
    return np.mean(per_unit, axis=0)


def prognosability(units: Sequence[np.ndarray]) -> np.ndarray:
    """(F,) exp(-std of failure values / mean |failure - start|); 1 when all units fail alike."""
    start = np.stack([u[0] for u in units])
    end = np.stack([u[-1] for u in units])
    travel = np.mean(np.abs(end - start), axis=0)
    spread = np.std(end, axis=0)
    ratio = np.divide(spread, travel, out=np.full_like(travel, np.inf), where=travel > 0)
    return np.exp(-ratio)


def trendability(units: Sequence[np.ndarray]) -> np.ndarray:
    """(F,) smallest |correlation| between any two units' trajectories at a common length.

    Each unit is linearly resampled onto the shortest unit's length; a single unit is
    correlated with time instead.
    """
    length = min(u.shape[0] for u in units)
    grid = np.linspace(0.0, 1.0, length)
    resampled = [_resample(u, grid) for u in units]
    if len(resampled) == 1:
        resampled.append(np.repeat(grid[:, None], resampled[0].shape[1], axis=1))
    worst = np.ones(resampled[0].shape[1])
    for i in range(len(resampled)):
        for j in range(i + 1, len(resampled)):
            worst = np.minimum(worst, np.abs(_column_corr(resampled[i], resampled[j])))
    return worst


def _resample(u: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """(len(grid), F): u (n, F) linearly interpolated at fractions ``grid`` of its duration."""
    t = np.linspace(0.0, 1.0, u.shape[0])
    return np.column_stack([np.interp(grid, t, u[:, f]) for f in range(u.shape[1])])


def _column_corr(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F,) Pearson correlation of matching columns of a and b (n, F); 0 for a constant column."""
    da, db = a - a.mean(axis=0), b - b.mean(axis=0)
    den = np.sqrt(np.sum(da * da, axis=0) * np.sum(db * db, axis=0))
    num = np.sum(da * db, axis=0)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def _check(trajectories: Sequence[np.ndarray], window: int) -> list[np.ndarray]:
    if not (isinstance(window, (int, np.integer)) and window >= 1):
        raise ConfigError(f"window must be an integer >= 1 snapshots, was {window!r}")
    units = [np.asarray(u, dtype=float) for u in trajectories]
    if not units:
        raise DataError("feature ranking needs at least one unit's (n, F) trajectory")
    n_features = units[0].shape[-1] if units[0].ndim == 2 else None
    for i, u in enumerate(units):
        if u.ndim != 2 or u.shape[0] < 3 or u.shape[1] != n_features:
            raise DataError(
                f"trajectory {i} has shape {u.shape}; each must be (n_snapshots >= 3, F) with the same F"
            )
        if not np.all(np.isfinite(u)):
            raise DataError(f"trajectory {i} holds NaN or inf")
    return units
