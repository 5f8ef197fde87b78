"""Learning a record's rig from its healthy start (``probrul.models.rig`` says what is learned).

The healthy start is every snapshot up to a time the caller names (a calibration: its last
noise-baseline snapshot, which the filter also takes as healthy). A record that shows no
healthy start is refused rather than learned from: a rig learned from a growing defect would
carry the defect into the background and hide it from every check.

The defect's path. The modes a healthy spectrum shows are those the broadband excitation rings;
a defect's impacts may ring others (a mode of the housing the healthy rig barely drives, or a
sensor mounted elsewhere). So where the record shows what the defect added, the excess of its
mean PSD after the healthy start over the healthy PSD (by more than ``VISIBLE_EXCESS`` of the
healthy power), the path is identified from that excess over the spectrum of the 5-DOF model's
own defect excitation (a ``REFERENCE_SPALL_UM`` spall on the outer race,
``probrul.models.rig.defect_path_taps``). It is a nuisance every candidate model of a diagnosis
shares, so it moves no comparison between them; a record cut at "now" identifies it from the
snapshots up to now only. Without a visible excess the healthy modes are the path.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import spearmanr

from probrul.data.record import BearingRecord
from probrul.errors import DataError
from dataclasses import replace

from probrul.models.dynamics import simulate_batch
from probrul.models.rig import MIN_HEALTHY, RigModel, defect_path_taps, healthy_psd, identify_rig
from probrul.signal import rms

# A healthy start whose RMS rises monotonically (rank correlation with time over this) by more
# than this factor from its first to its last quarter is already degrading.
TREND_RANK = 0.8
TREND_RISE = 1.5
VISIBLE_EXCESS = 0.1  # excess power over the healthy power for the defect path to be identified
REFERENCE_SPALL_UM = (300.0, 30.0)  # width, depth of the excitation whose spectrum is divided out
MAX_EXCESS_SNAPSHOTS = 200  # evenly spaced; a mean PSD needs no more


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


def learn_rig(record: BearingRecord, until_s: float, *, defect_path: bool = True) -> RigModel:
    """The rig of ``record`` learned from its healthy start up to ``until_s`` (s), and, with
    ``defect_path``, the defect's path from what the rest of the record adds (module docstring)."""
    idx = healthy_start(record, until_s)
    h = np.asarray(record.h[idx], dtype=float)
    v = np.asarray(record.v[idx], dtype=float)
    path = identify_rig(h, v, fs_hz=record.fs_hz, rpm=record.rpm, healthy=idx)
    later = np.arange(idx[-1] + 1, record.h.shape[0])
    if defect_path and later.size:
        later = later[np.unique(np.linspace(0, later.size - 1, min(later.size, MAX_EXCESS_SNAPSHOTS)).astype(int))]
        excess = np.stack([healthy_psd(np.asarray(x[later], dtype=float), record.fs_hz)[1] for x in (record.h, record.v)]) - path.psd
        if np.sum(np.clip(excess, 0, None)) > VISIBLE_EXCESS * np.sum(path.psd):
            path = replace(path, defect_taps=defect_path_taps(excess, excitation_psd(record)))
    return RigModel(path=path, pool_h=h, pool_v=v)


def excitation_psd(record: BearingRecord) -> np.ndarray:
    """(F,) PSD (g^2/Hz) of the 5-DOF model's defect excitation at the record's operating point:
    the pedestal's vertical acceleration with a ``REFERENCE_SPALL_UM`` outer-race spall, less
    its defect-free twin."""
    kw = dict(rpm=record.rpm, load_n=record.load_n, n_samples=record.h.shape[1], fs_hz=record.fs_hz, sensor="pedestal")
    width, depth = REFERENCE_SPALL_UM
    x = simulate_batch(record.geometry, location="outer", stage="spall", width_m=width * 1e-6, depth_m=depth * 1e-6, **kw)
    x = x - simulate_batch(record.geometry, location="none", **kw)
    return healthy_psd(x[:, 1], record.fs_hz)[1]
