"""The blind baseline of issue 14: envelope analysis with fixed thresholds and no model.

The textbook rule of bearing diagnostics (Randall & Antoni, Mech. Syst. Signal Process. 25(2),
2011): band-pass the vibration where the impacts ring, take the squared envelope and look for
lines at the fault frequencies. Here, for a run-to-failure record:

1. Squared envelope spectrum (SES) of each snapshot and channel: an FFT brick-wall band-pass of
   ``BAND_HZ`` (2-10 kHz: above the shaft and gear-mesh content, below the anti-alias edge; the
   usual fixed choice for a 25.6 kHz bearing record, not the generator's modes), the analytic
   signal by the FFT, its squared magnitude e(t); the spectrum of Hann(t) (e - mean e), zero-padded
   ``PAD`` times, divided by sum Hann^2 and by mean(e)^2. This normalisation makes the SES of
   Gaussian vibration about 1 at every frequency whatever its level, so only impulsiveness
   (lines) shows, not a plain rise of energy.
2. The mean SES of the late snapshots (the last ``LATE_FRACTION`` of the life) over that of the
   early ones (the first ``EARLY_FRACTION``), the early one taken as max(its value, its median
   over +-``BACKGROUND_HZ``) so that a line already there when healthy does not count and noise
   in the early spectrum does not divide: the line ratio L(f).
3. For each fault family, outer race (BPFO), inner race (BPFI) and ball (2 BSF), the
   fundamental f0 within [-``MAX_SLIP``, +``MAX_SLIP_UP``] of the kinematic value (and no nearer
   another family's kinematic value than halfway: BPFI and 2 BSF are 3 % apart) that maximises
   the sum of L over its harmonics up to ``COMB_MAX_HZ`` (a harmonic comb, which resolves the
   fundamental far finer than the 10 Hz bin of a 0.1 s snapshot), and its score, the mean of L
   over those harmonics.

Rule (thresholds fixed a priori, not fitted to any case):

- no family scores at least ``DETECT`` (6 dB over the early envelope) -> "unexplained" (no fault
  line: whatever changed, a bearing defect of the vocabulary does not show it);
- the best family is inner race -> "inner_race", ball -> "ball" (the 1x / FTF sidebands are
  reported as evidence, not required: the FTF ones, 13 Hz away, are barely resolved in 0.1 s);
- outer race: f0 below BPFO by more than ``SLIP_THRESHOLD`` (0.4 %) -> "slip";
- else, a line not explained by the BPFO harmonics (more than ``MAINLOBE_HZ`` from each, within
  ``COMB_MAX_HZ``) with L above half the BPFO score -> "unexplained";
- else "none": a plain outer-race defect.

It cannot see a change of growth rate, a dormant onset, a new resonance (out of the lines) or
shaft-synchronous vibration (below the band); it is the baseline a model should beat.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from probrul.bearings import BearingGeometry, fault_frequencies, get_bearing

BAND_HZ = (2000.0, 10000.0)
PAD = 16  # zero-padding factor: a 0.625 Hz grid on a 0.1 s snapshot
EARLY_FRACTION = 0.2
LATE_FRACTION = 0.2
BACKGROUND_HZ = 50.0
COMB_MAX_HZ = 1000.0
MAX_SLIP = 0.03  # real bearings run up to ~2-3 % below the kinematic rate
MAX_SLIP_UP = 0.005  # and never faster; 0.5 % covers the estimate's scatter
DETECT = 4.0  # 6 dB
SLIP_THRESHOLD = 0.004
MAINLOBE_HZ = 20.0  # half-width of a Hann line: 2 bins of a 0.1 s snapshot
_ACC = re.compile(r"^acc_(\d+)\.csv$")


def read_native(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """(h, v), each (n_snapshots, n_samples) in g, of a native ``BearingC_N/acc_XXXXX.csv`` folder,
    comma-separated, read here so that the baseline shares no code with probrul's readers."""
    files = sorted((int(m.group(1)), p) for p in Path(path).iterdir() if (m := _ACC.match(p.name)))
    table = np.stack([np.loadtxt(p, delimiter=",", usecols=(4, 5)) for _, p in files])
    return table[:, :, 0], table[:, :, 1]


def squared_envelope_spectrum(
    x: np.ndarray, fs_hz: float, band_hz: tuple[float, float] = BAND_HZ, pad: int = PAD,
) -> tuple[np.ndarray, np.ndarray]:
    """(freq Hz, SES (n_snapshots, n_freq)) of ``x`` (n_snapshots, n_samples), normalised as the
    module docstring says (dimensionless, ~1 for Gaussian vibration)."""
    n = x.shape[1]
    spectrum = np.fft.fft(x, axis=1)
    f = np.fft.fftfreq(n, 1 / fs_hz)
    # Analytic band-passed signal: positive frequencies of the band, doubled.
    spectrum *= np.where((f >= band_hz[0]) & (f <= band_hz[1]), 2.0, 0.0)
    e = np.abs(np.fft.ifft(spectrum, axis=1)) ** 2
    w = np.hanning(n)
    mean = e.mean(axis=1, keepdims=True)
    ses = np.abs(np.fft.rfft(w * (e - mean), n * pad, axis=1)) ** 2 / np.sum(w**2) / mean**2
    return np.fft.rfftfreq(n * pad, 1 / fs_hz), ses


def line_ratio(early: np.ndarray, late: np.ndarray, freq: np.ndarray) -> np.ndarray:
    """L(f): the late mean SES over the early one's max(value, median over +-BACKGROUND_HZ)."""
    half = int(round(BACKGROUND_HZ / (freq[1] - freq[0])))
    padded = np.pad(early, half, mode="edge")
    windows = np.lib.stride_tricks.sliding_window_view(padded, 2 * half + 1)
    return late / np.maximum(early, np.median(windows, axis=1))


def comb(
    ratio: np.ndarray, freq: np.ndarray, nominal: float, low: float, high: float,
) -> tuple[float, float, np.ndarray]:
    """(f0, score, L at each harmonic) of the harmonic comb of fundamental f0 in [low, high] Hz
    that maximises the sum of L over the harmonics k f0, k = 1 .. COMB_MAX_HZ // nominal."""
    k = np.arange(1, int(COMB_MAX_HZ // nominal) + 1)
    # A grid step of one bin at the highest harmonic: no comb position falls between bins.
    candidates = np.arange(low, high, (freq[1] - freq[0]) / k[-1])
    sums = np.interp(np.outer(candidates, k), freq, ratio).sum(axis=1)
    f0 = float(candidates[np.argmax(sums)])
    lines = np.interp(f0 * k, freq, ratio)
    return f0, float(lines.mean()), lines


def envelope_diagnosis(
    record_or_path, rpm: float, *, fs_hz: float = 25600.0, geometry: BearingGeometry | None = None,
) -> dict:
    """The baseline's cause of a record and its evidence.

    Args:
        record_or_path: a native PRONOSTIA folder, or anything with ``h`` and ``v`` arrays
            (n_snapshots, n_samples) in g (a ``BearingRecord``).
        rpm: shaft speed (rev/min).
        fs_hz: sampling rate (Hz).
        geometry: the bearing; default PRONOSTIA's.

    Returns:
        ``{"cause": "none" | "slip" | "inner_race" | "ball" | "unexplained", "evidence": {...}}``;
        evidence: each family's f0 (Hz), score and harmonic ratios, the slip estimate, the
        sideband ratios, the strongest unexplained line (Hz, L).
    """
    if isinstance(record_or_path, (str, os.PathLike)):
        h, v = read_native(record_or_path)
    else:
        h, v = np.asarray(record_or_path.h, dtype=np.float64), np.asarray(record_or_path.v, dtype=np.float64)
    n = h.shape[0]
    n_early, n_late = max(1, int(EARLY_FRACTION * n)), max(1, int(LATE_FRACTION * n))
    freq, ses_h = squared_envelope_spectrum(h, fs_hz)
    _, ses_v = squared_envelope_spectrum(v, fs_hz)
    ses = ses_h + ses_v
    ratio = line_ratio(ses[:n_early].mean(axis=0), ses[-n_late:].mean(axis=0), freq)

    ff = fault_frequencies(geometry or get_bearing("femto"), rpm)
    families = {"outer": ff.bpfo, "inner": ff.bpfi, "ball": 2 * ff.bsf}
    evidence: dict = {}
    for family, nominal in families.items():
        # The search stops halfway to another family's line (BPFI and 2 BSF are 3 % apart).
        others = [f for fam, f in families.items() if fam != family]
        low = max([nominal * (1 - MAX_SLIP)] + [(nominal + f) / 2 for f in others if f < nominal])
        high = min([nominal * (1 + MAX_SLIP_UP)] + [(nominal + f) / 2 for f in others if f > nominal])
        f0, score, lines = comb(ratio, freq, nominal, low, high)
        evidence[family] = {"f0_hz": f0, "score": score, "harmonics": lines.round(2).tolist()}
    for family, side in (("inner", ff.shaft), ("ball", ff.ftf)):
        f0 = evidence[family]["f0_hz"]
        evidence[family]["sidebands"] = np.interp([f0 - side, f0 + side], freq, ratio).round(2).tolist()
    best = max(families, key=lambda fam: evidence[fam]["score"])
    evidence["best"] = best
    evidence["slip"] = 1.0 - evidence["outer"]["f0_hz"] / ff.bpfo

    if evidence[best]["score"] < DETECT:
        return {"cause": "unexplained", "evidence": evidence}
    if best == "inner":
        return {"cause": "inner_race", "evidence": evidence}
    if best == "ball":
        return {"cause": "ball", "evidence": evidence}
    if evidence["slip"] > SLIP_THRESHOLD:
        return {"cause": "slip", "evidence": evidence}
    f0 = evidence["outer"]["f0_hz"]
    span = (freq >= 5.0) & (freq <= COMB_MAX_HZ)
    harmonics = f0 * np.arange(1, int(COMB_MAX_HZ // f0) + 2)
    unexplained = span & (np.min(np.abs(freq[:, None] - harmonics[None, :]), axis=1) > MAINLOBE_HZ)
    i = int(np.argmax(np.where(unexplained, ratio, -np.inf)))
    evidence["other_line"] = {"f_hz": float(freq[i]), "ratio": float(ratio[i])}
    if ratio[i] > 0.5 * evidence["outer"]["score"]:
        return {"cause": "unexplained", "evidence": evidence}
    return {"cause": "none", "evidence": evidence}
