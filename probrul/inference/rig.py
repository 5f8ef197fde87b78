"""Learning a record's rig from its healthy start (``probrul.models.rig`` says what is learned).

The healthy start is every snapshot up to a time the caller names (a calibration: its last
noise-baseline snapshot, which the filter also takes as healthy). A record that shows no
healthy start is refused rather than learned from: a rig learned from a growing defect would
carry the defect into the background and hide it from every check.

The defect's path. The modes a healthy spectrum shows are those the broadband excitation rings;
a defect's impacts may ring others (a mode of the housing the healthy rig barely drives, or a
sensor mounted elsewhere). So where the record shows what the defect added, the excess of its
mean PSD after the healthy start over the healthy PSD (by more than ``VISIBLE_EXCESS`` of the
healthy power; both less the shaft lines, ``probrul.models.rig.without_shaft_lines``), the path
is identified from that excess over the spectrum of the 5-DOF model's
own defect excitation (a ``REFERENCE_SPALL_UM`` spall on the race of the model at hand,
``path_for_race``, ``probrul.models.rig.refined_defect_path_taps``: the path is corrected until that excitation
through it has the excess spectrum). The spall's width is identified too: the path fixes
the spectrum of the defect's response but not how impulsive it is, which the spall's width
sets (a narrow one strikes, a wide one rings), so the width of ``REFERENCE_WIDTHS_UM`` is the
one whose response through its path has the kurtosis of what the defect adds to the record
(``defect_kurtosis``, from cumulants over the snapshots where the defect carries most of the
variance). It is a nuisance every candidate model of a diagnosis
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
from probrul.models.extensions import time_scaled
from probrul.models.rig import (MIN_HEALTHY, RigModel, healthy_psd, identify_rig, refined_defect_path_taps, transmit,
                                without_shaft_lines)
from probrul.signal import kurtosis, rms

# A healthy start whose RMS rises monotonically (rank correlation with time over this) by more
# than this factor from its first to its last quarter is already degrading.
TREND_RANK = 0.8
TREND_RISE = 1.5
VISIBLE_EXCESS = 0.1  # excess power over the healthy power for the defect path to be identified
REFERENCE_SPALL_UM = (300.0, 30.0)  # width, depth of the excitation whose spectrum is divided out
# Candidate widths of the reference spall: the path-filtered response's log kurtosis runs from
# about 4.4 (30 um) to 2.7 (300-1000 um) on an independent case; depth barely moves it.
REFERENCE_WIDTHS_UM = (30.0, 50.0, 100.0, 200.0, 300.0, 1000.0)
DEFECT_DOMINANT = 0.5  # share of a snapshot's variance the defect must carry to show its kurtosis
PATH_LEAD_SAMPLES = 512  # 20 ms at 25.6 kHz: the defect path's FIR is 511 taps long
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
    ``defect_path``, the defect's path and waveform from what the rest of the record adds
    (module docstring)."""
    idx = healthy_start(record, until_s)
    h = np.asarray(record.h[idx], dtype=float)
    v = np.asarray(record.v[idx], dtype=float)
    path = identify_rig(h, v, fs_hz=record.fs_hz, rpm=record.rpm, healthy=idx)
    later = np.arange(idx[-1] + 1, record.h.shape[0])
    if defect_path and later.size:
        later = later[np.unique(np.linspace(0, later.size - 1, min(later.size, MAX_EXCESS_SNAPSHOTS)).astype(int))]
        # What the impacts add, without the shaft lines: a growing 1x or 2x would otherwise give
        # the defect path a low-frequency gain and the reference spall a sine's low kurtosis.
        late_h, late_v, calm_h, calm_v = (without_shaft_lines(np.asarray(x, dtype=float), record.fs_hz, record.rpm)
                                          for x in (record.h[later], record.v[later], h, v))
        excess = np.stack([healthy_psd(late, record.fs_hz)[1] - healthy_psd(calm, record.fs_hz)[1]
                           for late, calm in ((late_h, calm_h), (late_v, calm_v))])
        if np.sum(np.clip(excess, 0, None)) > VISIBLE_EXCESS * np.sum(path.psd):
            target = defect_kurtosis(late_v, calm_v)
            path = path_for_race(record, replace(path, defect_excess=excess, defect_log_kurtosis=target), "outer")
    return RigModel(path=path, pool_h=h, pool_v=v)


def path_for_race(record: BearingRecord, path, location: str, *, slip_ratio: float = 0.0):
    """``path`` (a ``LearnedRig`` holding the record's ``defect_excess``) with the defect's path
    and reference width identified against a defect on ``location`` ("outer", "inner", "ball")
    whose cage runs ``slip_ratio`` slow: each race and each cage speed excites its own
    spectrum, so a path identified against the outer race's at the kinematic speed would not
    reproduce the excess for another defect. ``path`` itself if it holds no excess."""
    if path.defect_excess is None:
        return path
    width, taps = identify_defect_width(record, path.defect_excess, path, path.defect_log_kurtosis, location=location,
                                        slip_ratio=slip_ratio)
    return replace(path, defect_taps=taps, defect_width_um=width, defect_slip_ratio=float(slip_ratio))


def defect_kurtosis(late: np.ndarray, healthy: np.ndarray) -> float | None:
    """log kurtosis of what the defect adds to the snapshots ``late`` (n, n_samples) g over the
    ``healthy`` ones (H, n_samples), from cumulants, which add for independent parts:
    ``k4_d = k4_late - k4_healthy``, ``var_d = var_late - var_healthy``, over the snapshots where
    the defect carries at least half the variance (``DEFECT_DOMINANT``); None if none does."""
    def cumulants(x):
        x = x - x.mean(axis=-1, keepdims=True)
        var = np.mean(x**2, axis=-1)
        return var, np.mean(x**4, axis=-1) - 3 * var**2

    var_b, k4_b = (float(np.mean(c)) for c in cumulants(healthy))
    var_x, k4_x = cumulants(late)
    var_d = var_x - var_b
    keep = var_d >= DEFECT_DOMINANT * var_x
    if not keep.any():
        return None
    kurt = (k4_x[keep] - k4_b) / var_d[keep] ** 2 + 3.0
    return float(np.log(np.median(np.maximum(kurt, 1.0))))


def identify_defect_width(record: BearingRecord, excess: np.ndarray, path, target_log_kurtosis: float | None, *,
                          location: str = "outer", slip_ratio: float = 0.0):
    """(width_um, taps): the reference spall of ``REFERENCE_WIDTHS_UM`` whose response through its
    own defect path (``refined_defect_path_taps``) has the log kurtosis nearest the defect's
    (``defect_kurtosis``), and that path. A narrow spall strikes sharply and a wide one rings:
    the path carries the spectrum, the width the impulsiveness. Without a target (no snapshot
    where the defect dominates), ``REFERENCE_SPALL_UM``'s width."""
    widths = REFERENCE_WIDTHS_UM if target_log_kurtosis is not None else (REFERENCE_SPALL_UM[0],)
    n = record.h.shape[1]
    best = None
    for width in widths:
        excitation = reference_excitation(record, width, n_samples=n + PATH_LEAD_SAMPLES, location=location,
                                          slip_ratio=slip_ratio)
        taps = refined_defect_path_taps(excess, excitation[:, :n], record.fs_hz)
        if target_log_kurtosis is None:
            return float(width), taps
        y = transmit(excitation, replace(path, defect_taps=taps))[..., 1, PATH_LEAD_SAMPLES:]
        miss = abs(float(np.log(kurtosis(y)[0])) - target_log_kurtosis)
        if best is None or miss < best[0]:
            best = (miss, float(width), taps)
    return best[1], best[2]


def reference_excitation(record: BearingRecord, width_um: float = REFERENCE_SPALL_UM[0], *,
                         n_samples: int | None = None, location: str = "outer", slip_ratio: float = 0.0) -> np.ndarray:
    """(1, n_samples) g: the 5-DOF model's defect excitation at the record's operating point, the
    pedestal's vertical acceleration with a ``width_um`` x ``REFERENCE_SPALL_UM[1]`` spall on
    ``location``, less its defect-free twin, played ``slip_ratio`` slower
    (``probrul.models.extensions.time_scaled``): the very excitation a slipping variant simulates
    (a 5-DOF run at the slipped cage speed would keep the model's own resonances where they
    were, which the played response moves). ``n_samples`` defaults to the record's snapshot
    length."""
    n = record.h.shape[1] if n_samples is None else int(n_samples)
    kw = dict(rpm=record.rpm, load_n=record.load_n, n_samples=n, fs_hz=record.fs_hz, sensor="pedestal")
    x = simulate_batch(record.geometry, location=location, stage="spall", width_m=width_um * 1e-6,
                       depth_m=REFERENCE_SPALL_UM[1] * 1e-6, **kw)
    x = (x - simulate_batch(record.geometry, location="none", **kw))[:, 1]
    return time_scaled(x, np.array([1.0 - slip_ratio])) if slip_ratio else x
