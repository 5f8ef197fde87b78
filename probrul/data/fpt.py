"""First prediction time (FPT) from the kurtosis of the vibration, as in Section IV-A of the paper
(which cites its ref. [5], Cui et al., for the kurtosis criterion but gives no band, baseline or
run length: those below are probrul's, compared with Table I in reports/fpt.md).

::

    h (n, m) ──kurtosis per snapshot──> k (n,)
    k[:B]    ──mean ± k_sigma·std─────> healthy band [lower, upper]
    k[B:]    ──first run of `run_length` consecutive snapshots outside the band──> FPT

The rule is one rule for every bearing (``FptRule`` defaults, no per-bearing tuning). The band
is computed from the first ``B = min(baseline_snapshots, baseline_max_fraction * n)`` snapshots:
100 snapshots is 16.7 min of PRONOSTIA (a snapshot every 10 s); the fraction cap only binds on
records shorter than 400 snapshots (e.g. XJTU-SY bearings, a snapshot a minute). If no run
occurs, the rule "never" fires: ``FptResult.fpt_snapshot`` is None, nothing is invented.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from probrul.data.readers import DEFAULT_WINDOW, iter_bearings
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError, DataError
from probrul.signal import kurtosis

_MIN_BASELINE = 10  # fewer snapshots give no usable estimate of the healthy spread
_CHUNK = 512  # snapshots per kurtosis call: bounds the float64 temporaries to ~10 MB each


@dataclass(frozen=True)
class FptRule:
    """Parameters of the kurtosis FPT rule (see the module docstring).

    Attributes:
        channel: "h" (horizontal, default) or "v". PRONOSTIA loads the bearing radially and the
            horizontal kurtosis is the usual choice in the literature; reports/fpt.md compares.
        baseline_snapshots: B, snapshots from the start taken as healthy.
        baseline_max_fraction: cap B at this fraction of the record for short records.
        k_sigma: half-width of the healthy band in baseline standard deviations (the 3σ rule).
        run_length: consecutive out-of-band snapshots needed; 3 ignores the isolated impulsive
            snapshots that healthy PRONOSTIA records show (30 s of PRONOSTIA, 3 min of XJTU-SY).
    """

    channel: str = "h"
    baseline_snapshots: int = 100
    baseline_max_fraction: float = 0.25
    k_sigma: float = 3.0
    run_length: int = 3

    def __post_init__(self) -> None:
        if self.channel not in ("h", "v"):
            raise ConfigError(f"FptRule.channel must be 'h' or 'v', was {self.channel!r}")
        if not (isinstance(self.baseline_snapshots, int) and self.baseline_snapshots >= _MIN_BASELINE):
            raise ConfigError(
                f"FptRule.baseline_snapshots must be an integer >= {_MIN_BASELINE}, was {self.baseline_snapshots!r}"
            )
        if not 0 < self.baseline_max_fraction < 1:
            raise ConfigError(f"FptRule.baseline_max_fraction must be in (0, 1), was {self.baseline_max_fraction!r}")
        if not self.k_sigma > 0:
            raise ConfigError(f"FptRule.k_sigma must be positive, was {self.k_sigma!r}")
        if not (isinstance(self.run_length, int) and self.run_length >= 1):
            raise ConfigError(f"FptRule.run_length must be an integer >= 1, was {self.run_length!r}")

    def baseline(self, n_snapshots: int) -> int:
        """B: how many of a record's first snapshots count as healthy."""
        return min(self.baseline_snapshots, int(self.baseline_max_fraction * n_snapshots))

    def can_judge(self, n_snapshots: int) -> bool:
        """Whether a record of ``n_snapshots`` has the healthy baseline the rule needs."""
        return self.baseline(n_snapshots) >= _MIN_BASELINE


@dataclass(frozen=True)
class FptResult:
    """The FPT of one bearing; ``fpt_snapshot``/``fpt_min`` are None when the rule never fired.

    Attributes:
        kurtosis: (n_snapshots,) non-excess kurtosis of the rule's channel (3 for Gaussian noise).
        t_min: (n_snapshots,) snapshot times in min from the first snapshot.
        lower, upper: the healthy band (kurtosis units).
        baseline_snapshots: B actually used.
    """

    bearing: str
    dataset: str
    fpt_snapshot: int | None
    fpt_min: float | None
    life_min: float
    baseline_snapshots: int
    lower: float
    upper: float
    kurtosis: np.ndarray
    t_min: np.ndarray
    rule: FptRule

    @property
    def rul_min(self) -> float | None:
        """Minutes from FPT to the end of life (Table I's "RUL" column), None if never fired."""
        return None if self.fpt_min is None else self.life_min - self.fpt_min

    def row(self) -> dict:
        """Flat JSON-able row: bearing, fpt_min, fpt_snapshot, life_min, then rul_min, status."""
        return {
            "bearing": self.bearing,
            "fpt_min": self.fpt_min,
            "fpt_snapshot": self.fpt_snapshot,
            "life_min": self.life_min,
            "rul_min": self.rul_min,
            "status": "fired" if self.fpt_snapshot is not None else "never",
        }


def detect_fpt(record: BearingRecord, rule: FptRule = FptRule()) -> FptResult:
    """Apply ``rule`` to ``record`` (signals (n_snapshots, n_samples) in g)."""
    signal = record.h if rule.channel == "h" else record.v
    n = record.n_snapshots
    base = rule.baseline(n)
    if base < _MIN_BASELINE or signal.shape[1] < 2:
        raise DataError(
            f"{record.bearing}: {n} snapshots of {signal.shape[1]} samples are too few for the FPT rule "
            f"(baseline of {_MIN_BASELINE}+ snapshots = {rule.baseline_max_fraction:g} of the record); "
            "pass FptRule(baseline_max_fraction=...) for short records"
        )
    kurt = np.concatenate([kurtosis(signal[i : i + _CHUNK]) for i in range(0, n, _CHUNK)])
    mean, std = float(kurt[:base].mean()), float(kurt[:base].std())
    lower, upper = mean - rule.k_sigma * std, mean + rule.k_sigma * std
    outside = ((kurt < lower) | (kurt > upper))[base:].astype(np.int64)
    # window sums: a run of run_length outside-band snapshots starts where the sum is full
    csum = np.concatenate([[0], np.cumsum(outside)])
    starts = np.flatnonzero(csum[rule.run_length :] - csum[: -rule.run_length] == rule.run_length)
    fpt = int(starts[0]) + base if starts.size else None
    t_min = record.t_s / 60.0
    return FptResult(
        bearing=record.bearing,
        dataset=record.dataset,
        fpt_snapshot=fpt,
        fpt_min=None if fpt is None else float(t_min[fpt]),
        life_min=record.life_min,
        baseline_snapshots=base,
        lower=lower,
        upper=upper,
        kurtosis=kurt,
        t_min=t_min,
        rule=rule,
    )


def fpt_results(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    rule: FptRule = FptRule(),
    layout=None,
    geometry=None,
) -> list[FptResult]:
    """``detect_fpt`` for each bearing at or under ``path``, loading one bearing at a time
    (``layout``, ``geometry``: a user's layout and rig, as for ``load_bearing``)."""
    records = iter_bearings(path, rpm=rpm, load_n=load_n, window=window, layout=layout, geometry=geometry)
    return [detect_fpt(rec, rule) for rec in records]


def fpt_rows(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    rule: FptRule = FptRule(),
    layout=None,
    geometry=None,
) -> list[dict]:
    """``FptResult.row()`` of each bearing under ``path``, for the CLI."""
    return [r.row() for r in fpt_results(path, rpm=rpm, load_n=load_n, window=window, rule=rule, layout=layout,
                                         geometry=geometry)]
