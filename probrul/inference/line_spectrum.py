"""Fault lines of a whole record: where the envelope lines of the late life are, and how strong.

The per-snapshot summaries of the filter see one 0.1 s snapshot at a time: 10 Hz bins, in
which a 1 % slip of a 168 Hz BPFO (1.7 Hz) or a weak inner-race line is below the noise of one
peak. Averaged over the late life and read through a harmonic comb, the squared envelope
spectrum resolves both (the textbook rule of Randall & Antoni, MSSP 25(2), 2011). This module
computes those record-level statistics of any late snapshots (``probrul.inference.fault_lines``
replicates them from a calibration, for the checks of ``probrul.inference.criticism``):

- ``line:bpfo_order``: the fundamental of the outer-race comb, over the kinematic BPFO (slip
  lowers it by 1 - s);
- ``line:bpfi_over_bpfo``, ``line:ball_over_bpfo``: log of the comb's best mean line ratio of
  the inner-race family (BPFI) and of the rolling-element family (2 BSF: a ball defect strikes
  both races once per spin), each less that of the outer-race family. Contrasts, not
  strengths: a model whose defect is too quiet in the envelope (its lines too weak for the
  data's, a wide spall that rings rather than strikes) shifts every family's strength alike,
  which is not a defect elsewhere; a family that stands out of the outer race's is.

The line ratio L(f) is the mean SES of the late snapshots (the last ``LATE_FRACTION`` of the
scored ones) over its own median over +-``BACKGROUND_HZ``: how far a line stands out of the
envelope's local background. Not over the healthy start's SES: a record whose defect is there
from its first snapshot would divide its own lines out. Lines of the healthy rig (shaft
harmonics) stand in the replicated records too, whose background is measured. Each family's comb
searches the fundamentals of its window (``probrul.bearings.fault_families``: 3 % below to
0.5 % above its kinematic rate, never nearer another family's than halfway). The band demodulated is where the
late measured snapshots are most impulsive (``probrul.signal.impulsive_band``, a kurtogram's
level); chosen from the data alone, it is the same for every model under comparison.

``located_slip`` reads the slip of a record's outer-race comb from the same spectrum: the
criticism's slip prior and the slipping variants' defect path (``probrul.inference.calibrate``)
are placed by it.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.ndimage import median_filter

from probrul.bearings import fault_families
from probrul.data.record import BearingRecord
from probrul.signal import harmonic_comb, impulsive_band, squared_envelope_spectrum

PAD = 16  # a 0.625 Hz grid on a 0.1 s snapshot
COMB_MAX_HZ = 1000.0
LATE_FRACTION = 0.2
MIN_LATE = 3
BACKGROUND_HZ = 50.0
GRID_STEP = 0.0005  # relative step of the comb's fundamentals (0.05 %)
MAX_LOCATE = 60  # late snapshots located_slip averages
LINE_VISIBLE = 4.0  # a comb 6 dB over its background is a line (the usual detection threshold)
LINE_NAMES = ("line:bpfo_order", "line:bpfi_over_bpfo", "line:ball_over_bpfo")


def family_grids(families: dict[str, tuple[float, float, float]]) -> dict[str, np.ndarray]:
    """(G,) candidate fundamentals (Hz) of each family of ``probrul.bearings.fault_families``,
    its window in relative steps of ``GRID_STEP``."""
    return {name: f * np.arange(lo / f, hi / f + 1e-12, GRID_STEP) for name, (f, lo, hi) in families.items()}


def family_combs(freqs: np.ndarray, ratio: np.ndarray, families: dict) -> tuple[dict, np.ndarray]:
    """({family: (...,) log of its comb's best mean line ratio}, (...,) the outer-race comb's
    fundamental over the kinematic BPFO) of line ratios ``ratio`` (..., m) on ``freqs``."""
    strength, order = {}, None
    for name, grid in family_grids(families).items():
        scores = harmonic_comb(freqs, ratio, grid, COMB_MAX_HZ)
        strength[name] = np.log(np.maximum(scores.max(axis=-1), 1e-12))
        if name == "bpfo":
            order = grid[np.argmax(scores, axis=-1)] / families[name][0]
    return strength, order


def line_statistics(freqs: np.ndarray, ratio: np.ndarray, families: dict) -> np.ndarray:
    """(..., S) the ``LINE_NAMES`` statistics of line ratios ``ratio`` (..., m) on ``freqs``."""
    strength, order = family_combs(freqs, ratio, families)
    out = {"line:bpfo_order": order, "line:bpfi_over_bpfo": strength["bpfi"] - strength["bpfo"],
           "line:ball_over_bpfo": strength["ball"] - strength["bpfo"]}
    return np.stack([out[n] for n in LINE_NAMES], axis=-1)


class LateSpectrum:
    """The squared envelope spectrum of a record's late snapshots, in the band where they are
    most impulsive, and the line ratio of any mean SES on its grid (module docstring)."""

    def __init__(self, record: BearingRecord, late_v: np.ndarray):
        self.fs_hz = record.fs_hz
        self.band = impulsive_band(late_v, record.fs_hz)
        self.families = fault_families(record.geometry, record.rpm)
        self.freqs, ses = self.ses(late_v)
        self.observed = ses.mean(axis=0)
        self._size = 2 * int(BACKGROUND_HZ / (self.freqs[1] - self.freqs[0])) + 1

    def ses(self, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return squared_envelope_spectrum(np.asarray(v, dtype=float), self.fs_hz, band_hz=self.band, pad=PAD,
                                         max_hz=COMB_MAX_HZ * 1.01)

    def ratio(self, mean_ses: np.ndarray) -> np.ndarray:
        """(..., m) how far each bin of ``mean_ses`` stands out of its median over +-BACKGROUND_HZ."""
        local = median_filter(mean_ses, size=(1,) * (mean_ses.ndim - 1) + (self._size,), mode="nearest")
        return mean_ses / np.maximum(local, 1e-300)


def located_slip(record: BearingRecord) -> float | None:
    """The slip the record's own lines show, 1 - (outer-race comb fundamental / BPFO) over its
    last ``LATE_FRACTION`` (at most ``MAX_LOCATE`` snapshots, evenly spaced), if the outer-race
    comb stands ``LINE_VISIBLE`` over its background there and the fundamental is below BPFO
    and above the window's lower edge; else None (no line to place, one at or above the
    kinematic rate, or one the window may have cut: a slip beyond ``FAMILY_SLIP``)."""
    n = record.v.shape[0]
    late = np.arange(n - max(MIN_LATE, math.ceil(LATE_FRACTION * n)), n)
    late = late[np.unique(np.linspace(0, late.size - 1, min(late.size, MAX_LOCATE)).astype(int))]
    spectrum = LateSpectrum(record, record.v[late])
    strength, order = family_combs(spectrum.freqs, spectrum.ratio(spectrum.observed), spectrum.families)
    f0, low, _ = spectrum.families["bpfo"]
    if strength["bpfo"] < np.log(LINE_VISIBLE) or order >= 1.0 or order <= low / f0 + GRID_STEP / 2:
        return None
    return float(1.0 - order)
