"""Learning a record's rig from its healthy start (``probrul.models.rig`` says what is learned).

The healthy start is every snapshot up to a time the caller names (a calibration: its last
noise-baseline snapshot, which the filter also takes as healthy). A record that shows no
healthy start is refused rather than learned from: a rig learned from a growing defect would
carry the defect into the background and hide it from every check.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from probrul.data.record import BearingRecord
from probrul.errors import DataError
from probrul.models.rig import MIN_HEALTHY, RigModel, identify_rig
from probrul.signal import rms

# A healthy start whose RMS rises monotonically (rank correlation with time over this) by more
# than this factor from its first to its last quarter is already degrading.
TREND_RANK = 0.8
TREND_RISE = 1.5


def healthy_start(record: BearingRecord, until_s: float) -> np.ndarray:
    """Indices of the snapshots at or before ``until_s`` (s), checked to be a healthy start.

    Raises:
        DataError: fewer than ``MIN_HEALTHY`` snapshots, or an RMS that grows through them.
    """
    idx = np.flatnonzero(record.t_s <= until_s + 1e-9)
    if idx.size < MIN_HEALTHY:
        raise DataError(
            f"{record.bearing}: {idx.size} snapshot(s) in the first {until_s / 60:.1f} min are too few to "
            f"learn the rig from (need {MIN_HEALTHY}); give a longer healthy start or more baseline snapshots"
        )
    level = rms(np.asarray(record.h[idx], dtype=float)) + rms(np.asarray(record.v[idx], dtype=float))
    if idx.size >= 8:
        q = max(1, idx.size // 4)
        rank = spearmanr(np.arange(idx.size), level).statistic
        rise = float(np.mean(level[-q:]) / np.mean(level[:q]))
        if rank > TREND_RANK and rise > TREND_RISE:
            raise DataError(
                f"{record.bearing}: the record shows no healthy part: its RMS rises {rise:.1f}x over the first "
                f"{until_s / 60:.1f} min (rank correlation {rank:.2f}); the rig can only be learned from a healthy start"
            )
    return idx


def learn_rig(record: BearingRecord, until_s: float) -> RigModel:
    """The rig of ``record`` learned from its healthy start up to ``until_s`` (s)."""
    idx = healthy_start(record, until_s)
    h = np.asarray(record.h[idx], dtype=float)
    v = np.asarray(record.v[idx], dtype=float)
    path = identify_rig(h, v, fs_hz=record.fs_hz, rpm=record.rpm, healthy=idx)
    return RigModel(path=path, pool_h=h, pool_v=v)
