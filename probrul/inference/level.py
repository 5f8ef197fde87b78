"""RUL given the degradation level reached: how long the training bearings lasted once their
vibration had reached the level this bearing has reached now (similarity-based prognosis on one
health indicator, in the spirit of Wang et al., 2008, "A similarity-based prognostics approach").

::

    a record's log peak y_j (log g) per snapshot (probrul.inference.trend.log_peak)
        ──minus the healthy baseline (median of its first B snapshots, B the FPT rule's),
          median over the last w snapshots, running maximum──> level x_j (log g above healthy;
          causal)
    the sources' snapshots from their FPT on: pairs (x_i, RUL_i), RUL in the target's time (ISO 281)
        ──Silverman's bandwidth h over their levels, with one degree of freedom per source──>
        LevelReference
    a bearing at level x now: kernel exp(-(x_i - x)^2 / 2 h^2); within a source its snapshots
        share the source's weight in proportion to the kernel, and the source's weight is its
        largest kernel value ──draws of RUL_i──> RUL draws (min)

Why the level and not the clock: PRONOSTIA's lives after FPT run from 2 to 307 min, so the time
since FPT says little of what is left (the ``onset`` life model); the level says how far the
damage has gone whatever the clock says. Why the running maximum of a median: one impulsive
snapshot is no level (the median over ``w`` snapshots, about a minute), and damage does not heal
(the maximum), so a level only rises. Why a source's weight is its largest kernel value: a source
that passed through this level counts fully however long it stayed there (a bearing slow at a level
would otherwise outweigh one that passed it fast), and one that never came near counts little.
Where no source came within ``sqrt(-2 FAR_LOG_KERNEL)`` bandwidths, each counts alike with its
nearest snapshots: past every source's last level that gives RUL near 0; below every source's
level at its FPT, their whole lives after FPT.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from probrul.errors import ConfigError, DataError

FAR_LOG_KERNEL = -30.0  # a source's log weight is never below this: far sources count alike
WINDOW_MIN = 1.0  # the median's span: about a minute of snapshots (w = WINDOW_MIN / snapshot interval)


class LevelError(DataError):
    """The sources make no level reference (fewer than two with a snapshot from their FPT on)."""


@dataclass(frozen=True)
class LevelReference:
    """The sources' (level, RUL) pairs from their FPT on.

    Attributes:
        levels: per source, (n_k,) level (log g above its healthy baseline).
        ruls_min: per source, (n_k,) RUL (min) at those snapshots, in the target's time.
        bandwidth: h (log g).
    """

    levels: tuple[np.ndarray, ...]
    ruls_min: tuple[np.ndarray, ...]
    bandwidth: float


def degradation_level(log_peak_g: np.ndarray, *, baseline_snapshots: int, window_snapshots: int) -> np.ndarray:
    """(n,) level of each snapshot (module docstring): log peaks (n,) in log g, the baseline over
    the first ``min(baseline_snapshots, n)`` of them, the median over the last ``window_snapshots``
    (fewer at the start). From j = ``baseline_snapshots`` - 1 on, entry j reads snapshots 0..j only."""
    y = np.asarray(log_peak_g, dtype=float)
    if y.ndim != 1 or y.size == 0:
        raise ConfigError(f"degradation_level needs a non-empty 1-D series of log peaks, got shape {y.shape}")
    if baseline_snapshots < 1 or window_snapshots < 1:
        raise ConfigError(f"baseline_snapshots and window_snapshots must be >= 1, got {baseline_snapshots} "
                          f"and {window_snapshots}")
    w = min(window_snapshots, y.size)
    # The first w - 1 medians are over the snapshots there are: pad with NaN, take nanmedian.
    padded = np.concatenate([np.full(w - 1, np.nan), y])
    with np.errstate(all="ignore"):
        rolling = np.nanmedian(sliding_window_view(padded, w), axis=1)
    return np.maximum.accumulate(rolling - np.median(y[:baseline_snapshots]))


def fit_level_reference(levels: Sequence[np.ndarray], ruls_min: Sequence[np.ndarray]) -> LevelReference:
    """The reference from the sources' post-FPT levels and RULs (min, in the target's time).

    Raises:
        LevelError: fewer than two sources with a post-FPT snapshot.
        ConfigError: a source's levels and RULs differ in length, or hold a NaN.
    """
    kept_x, kept_r = [], []
    for x, r in zip(levels, ruls_min, strict=True):
        x, r = np.asarray(x, dtype=float), np.asarray(r, dtype=float)
        if x.shape != r.shape or x.ndim != 1:
            raise ConfigError(f"a source's levels and RULs must be 1-D and alike, got {x.shape} and {r.shape}")
        if not (np.isfinite(x).all() and np.isfinite(r).all()):
            raise ConfigError("a source's levels or RULs hold a NaN or an infinity")
        if x.size:
            kept_x.append(x)
            kept_r.append(np.maximum(r, 0.0))
    if len(kept_x) < 2:
        raise LevelError(f"a level reference needs two source bearings with a post-FPT record, got {len(kept_x)}")
    # A source's snapshots are one series, not independent draws: Silverman's n is the sources.
    spread = float(np.std(np.concatenate(kept_x)))
    bandwidth = max(1.06 * spread * len(kept_x) ** -0.2, 1e-3)
    return LevelReference(tuple(kept_x), tuple(kept_r), bandwidth)


def level_rul(reference: LevelReference, level_now: float, num_samples: int, rng: np.random.Generator) -> np.ndarray:
    """(num_samples,) RUL draws (min) of a bearing at ``level_now`` (log g above healthy)."""
    if not np.isfinite(level_now):
        raise ConfigError(f"level_now must be finite, was {level_now!r}")
    weights = []
    for x in reference.levels:
        log_k = -0.5 * ((x - level_now) / reference.bandwidth) ** 2
        top = float(log_k.max())
        within = np.exp(log_k - top)
        weights.append(within / within.sum() * np.exp(max(top, FAR_LOG_KERNEL)))
    w = np.concatenate(weights)
    values = np.concatenate(reference.ruls_min)
    return values[rng.choice(values.size, size=num_samples, p=w / w.sum())]
