"""The measured rig: the path from the defect's excitation to each sensor, learned from healthy data.

The paper's 5-DOF model (eq. 6) carries the paper's rig: one unit resonator stands for the
housing, and white noise of eq. 15 for everything else. A measured rig has its own structural
modes, its own noise floor and its own shaft-synchronous content, and a model that does not
know them misfits every snapshot before any defect is weighed. So probrul identifies them from
a bearing's own healthy snapshots (before the first predicting time) and simulates through them:

    healthy snapshots --Welch PSD per channel--> floor (smooth lower envelope) + modes (peaks over
        the floor: f_n, zeta by half-power bandwidth, gain) + shaft lines (1x, 2x amplitudes)
    5-DOF pedestal acceleration (defect part) --transmit: broadband + sum of mode band-passes-->
        sensor channel  + a resampled measured healthy snapshot (the background)

Why each choice:

- *A healthy spectrum shows the path.* Before a defect the structure is driven by broadband
  excitation (roughness, the drive, the hydraulic load), so the healthy PSD is the excitation's
  smooth spectrum times ``|H(f)|^2``. Peaks over the smooth floor are the modes; a mode whose PSD
  stands ``r`` times over the floor has an amplitude gain ``sqrt(r) - 1`` over the broadband
  pass-through. A defect's impacts drive the same path, so its response rings the same modes.
- *One excitation for both channels.* The 5-DOF model's defect force acts along its load line
  (the outer-race defect sits in the load zone; an inner-race defect passes it once a turn), and
  the rig's sensors are not on the model's axes. The pedestal's load-line acceleration
  (``simulate_batch(sensor="pedestal")``, channel 1) drives both channels' paths; the channels'
  broadband gains keep the ratio of their healthy RMS (their sensitivity to the same structure).
- *The background is measured, not modelled.* What a healthy bearing sends to the sensors is
  what the healthy snapshots are, non-Gaussian, tonal and coloured alike. The simulated defect
  response (the 5-DOF run less its defect-free twin) is added to a healthy snapshot drawn from
  the record, circularly shifted by a random lag, in place of eq. 15's white noise.

``LearnedRig`` is stored with a calibration (``to_dataset`` / ``from_dataset``: the netCDF
group ``rig``); ``healthy_psd``, ``simulated_psd`` feed the report's spectrum figures.

    >>> import numpy as np
    >>> fs, n = 25600.0, 2560
    >>> t = np.arange(n) / fs
    >>> rng = np.random.default_rng(0)
    >>> def snap():  # white noise through one 5 kHz mode, and a 1x line at 30 Hz
    ...     e = rng.standard_normal(n)
    ...     return mode_response(e[None], 5000.0, 0.03, fs)[0] * 4 + e + 0.3 * np.sin(2 * np.pi * 30 * t)
    >>> x = np.stack([[snap(), snap()] for _ in range(8)])
    >>> rig = identify_rig(x[:, 0], x[:, 1], fs_hz=fs, rpm=1800.0)
    >>> round(float(rig.modes_hz[1][0]) / 100) * 100, rig.n_modes(1) >= 1
    (5000, True)
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.fft
from numba import njit, prange
from scipy.ndimage import minimum_filter1d, uniform_filter1d
from scipy.signal import bilinear, fftconvolve, find_peaks, lfilter, minimum_phase, welch

from probrul.errors import DataError
from probrul.signal import fft_workers

STEADY_BELOW_HZ = 1000.0  # a shifted background keeps its content below this in place (steady_part)
NPERSEG = 512  # 50 Hz bins at 25.6 kHz: a mode with 1 % damping at 2.5 kHz is 50 Hz wide
MIN_MODE_HZ = 500.0  # below it the PSD holds the shaft harmonics, not structural modes
FLOOR_WINDOW_HZ = 2000.0  # the floor follows the excitation, not a mode 2 x zeta f_n wide
MODE_PROMINENCE = 3.0  # a mode stands at least 3x (4.8 dB) over the floor in power
MAX_MODES = 6
MIN_HEALTHY = 3  # snapshots: fewer cannot separate a mode from one snapshot's burst
DAMPING_RANGE = (0.005, 0.2)
PATH_PASSES = 1  # one correction took every 800 Hz band from up to 2.4x to within 13 % on an independent case
PATH_SMOOTH_BINS = 9  # 450 Hz, several ball-pass harmonics: the correction follows bands, not lines


@dataclass(frozen=True)
class LearnedRig:
    """The rig identified from healthy snapshots.

    Attributes:
        fs_hz, rpm: sampling rate (Hz) and shaft speed (rev/min) of the record.
        freqs_hz: (F,) frequency grid of the PSDs (Hz).
        psd: (2, F) mean healthy PSD per channel, horizontal then vertical (g^2/Hz).
        floor: (2, F) its smooth floor, the broadband excitation (g^2/Hz).
        modes_hz, damping, gains: per channel, (M_c,) natural frequencies (Hz), damping ratios
            and amplitude gains over the broadband pass-through.
        broadband: (2,) broadband gain of each channel's path (vertical 1; horizontal the ratio
            of healthy RMS).
        shaft_g: (2, 2) amplitude (g) of the 1x and 2x shaft lines per channel.
        rms_g: (2,) healthy RMS per channel (g).
        healthy: (H,) snapshot indices of the record the rig was learned from.
        defect_taps: (2, 2F - 3) minimum-phase FIR of the defect's path, or None (no visible excess).
        defect_width_um: width (um) of the reference spall whose waveform the record's defect
            matches (``probrul.inference.rig.identify_defect_width``), or None.
        defect_excess: (2, F) what the record adds after its healthy start (g^2/Hz), from which
            the path is identified (again for a defect on another race), or None.
        defect_log_kurtosis: log kurtosis of what the defect adds (``defect_kurtosis``), or None.
        defect_slip_ratio: how much slower than eq. 9 the cage of the excitation ran that the
            defect path was identified against (``probrul.inference.rig.path_for_race``).
    """

    fs_hz: float
    rpm: float
    freqs_hz: np.ndarray
    psd: np.ndarray
    floor: np.ndarray
    modes_hz: tuple[np.ndarray, np.ndarray]
    damping: tuple[np.ndarray, np.ndarray]
    gains: tuple[np.ndarray, np.ndarray]
    broadband: np.ndarray
    shaft_g: np.ndarray
    rms_g: np.ndarray
    healthy: np.ndarray
    defect_taps: np.ndarray | None = None
    defect_width_um: float | None = None
    defect_excess: np.ndarray | None = None
    defect_log_kurtosis: float | None = None
    defect_slip_ratio: float = 0.0

    def n_modes(self, channel: int) -> int:
        return int(self.modes_hz[channel].size)

    def summary(self) -> dict:
        """JSON-ready description: modes per channel, noise floor, shaft lines."""
        out = {}
        for c, name in enumerate(("horizontal", "vertical")):
            out[name] = {
                "modes": [
                    {"hz": float(f), "damping": float(z), "gain": float(g)}
                    for f, z, g in zip(self.modes_hz[c], self.damping[c], self.gains[c])
                ],
                "rms_g": float(self.rms_g[c]),
                "floor_g_per_sqrt_hz": float(np.sqrt(np.median(self.floor[c]))),
                "shaft_1x_g": float(self.shaft_g[c, 0]),
                "shaft_2x_g": float(self.shaft_g[c, 1]),
                "broadband_gain": float(self.broadband[c]),
            }
        out["healthy_snapshots"] = int(self.healthy.size)
        out["defect_path"] = "excess spectrum" if self.defect_taps is not None else "healthy modes"
        if self.defect_width_um is not None:
            out["defect_width_um"] = float(self.defect_width_um)
        if self.defect_slip_ratio:
            out["defect_slip_ratio"] = float(self.defect_slip_ratio)
        return out

    def to_dataset(self):
        """The rig as an ``xarray.Dataset`` (the calibration netCDF's ``rig`` group)."""
        import xarray as xr

        data = {
            "psd": (("channel", "freq_hz"), self.psd, {"units": "g^2/Hz", "semantics": "mean healthy PSD"}),
            "floor": (("channel", "freq_hz"), self.floor, {"units": "g^2/Hz", "semantics": "smooth floor of psd"}),
            "broadband": (("channel",), self.broadband, {"semantics": "broadband gain of the path"}),
            "shaft_g": (("channel", "harmonic"), self.shaft_g, {"units": "g"}),
            "rms_g": (("channel",), self.rms_g, {"units": "g"}),
            "healthy": (("healthy",), self.healthy, {"semantics": "snapshot indices the rig was learned from"}),
        }
        if self.defect_taps is not None:
            data["defect_taps"] = (("channel", "tap"), self.defect_taps, {"semantics": "minimum-phase FIR of the defect path"})
        if self.defect_excess is not None:
            data["defect_excess"] = (("channel", "freq_hz"), self.defect_excess,
                                     {"units": "g^2/Hz", "semantics": "mean PSD after the healthy start less the healthy PSD"})
        for c, ch in enumerate("hv"):
            dim = f"mode_{ch}"
            data[f"modes_hz_{ch}"] = ((dim,), self.modes_hz[c], {"units": "Hz"})
            data[f"damping_{ch}"] = ((dim,), self.damping[c], {"semantics": "damping ratio"})
            data[f"gains_{ch}"] = ((dim,), self.gains[c], {"semantics": "amplitude gain over broadband"})
        attrs = {"fs_hz": self.fs_hz, "rpm": self.rpm, "semantics": "rig learned from healthy snapshots (probrul.models.rig)"}
        if self.defect_width_um is not None:
            attrs["defect_width_um"] = float(self.defect_width_um)  # the reference spall's width, um
        if self.defect_log_kurtosis is not None:
            attrs["defect_log_kurtosis"] = float(self.defect_log_kurtosis)
        if self.defect_taps is not None:
            attrs["defect_slip_ratio"] = float(self.defect_slip_ratio)
        return xr.Dataset(
            data,
            coords={"channel": ["horizontal", "vertical"], "freq_hz": self.freqs_hz, "harmonic": [1, 2]},
            attrs=attrs,
        )

    @classmethod
    def from_dataset(cls, ds) -> LearnedRig:
        return cls(
            fs_hz=float(ds.attrs["fs_hz"]),
            rpm=float(ds.attrs["rpm"]),
            freqs_hz=ds["freq_hz"].values,
            psd=ds["psd"].values,
            floor=ds["floor"].values,
            modes_hz=tuple(ds[f"modes_hz_{c}"].values for c in "hv"),
            damping=tuple(ds[f"damping_{c}"].values for c in "hv"),
            gains=tuple(ds[f"gains_{c}"].values for c in "hv"),
            broadband=ds["broadband"].values,
            shaft_g=ds["shaft_g"].values,
            rms_g=ds["rms_g"].values,
            healthy=ds["healthy"].values,
            defect_taps=ds["defect_taps"].values if "defect_taps" in ds else None,
            defect_width_um=float(ds.attrs["defect_width_um"]) if "defect_width_um" in ds.attrs else None,
            defect_excess=ds["defect_excess"].values if "defect_excess" in ds else None,
            defect_log_kurtosis=float(ds.attrs["defect_log_kurtosis"]) if "defect_log_kurtosis" in ds.attrs else None,
            defect_slip_ratio=float(ds.attrs.get("defect_slip_ratio", 0.0)),
        )


def healthy_psd(x: np.ndarray, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean Welch PSD of snapshots x (n, n_samples) in g: (freqs (F,) Hz, psd (F,) g^2/Hz)."""
    x = np.asarray(x, dtype=float)
    freqs, p = welch(x, fs=fs_hz, nperseg=min(NPERSEG, x.shape[-1]), axis=-1)
    return freqs, p.reshape(-1, freqs.size).mean(axis=0)


def spectral_floor(freqs: np.ndarray, psd: np.ndarray) -> np.ndarray:
    """The smooth lower envelope of ``psd``: a running minimum over ``FLOOR_WINDOW_HZ``, smoothed,
    in log power. A mode narrower than the window stands over it; the excitation does not."""
    df = float(freqs[1] - freqs[0])
    width = max(3, int(round(FLOOR_WINDOW_HZ / df)) | 1)
    logp = np.log(np.maximum(psd, 1e-30))
    logp[0] = logp[1]  # Welch detrends each segment: the DC bin is empty, not a floor
    floor = uniform_filter1d(minimum_filter1d(logp, width, mode="nearest"), width, mode="nearest")
    return np.exp(np.minimum(floor, logp))


def find_modes(freqs: np.ndarray, psd: np.ndarray, floor: np.ndarray, *, max_modes: int = MAX_MODES):
    """Structural modes: peaks of ``psd`` over ``floor`` above ``MIN_MODE_HZ`` standing at least
    ``MODE_PROMINENCE`` times over it. Returns (f_n (M,) Hz, zeta (M,), gain (M,)), sorted by f_n.

    zeta from the half-power bandwidth of the excess over the floor, ``(f_hi - f_lo) / (2 f_n)``;
    gain ``sqrt(psd / floor) - 1`` at the peak (amplitude over the broadband pass-through).
    """
    ratio = psd / floor
    df = float(freqs[1] - freqs[0])
    peaks, props = find_peaks(np.log(ratio), height=np.log(MODE_PROMINENCE), distance=max(1, int(500 / df)))
    keep = freqs[peaks] >= MIN_MODE_HZ
    peaks, heights = peaks[keep], props["peak_heights"][keep]
    peaks = np.sort(peaks[np.argsort(heights)[::-1][:max_modes]])
    excess = ratio - 1.0
    f_n, zeta, gain = [], [], []
    for k in peaks:
        half = excess[k] / 2.0
        lo = k
        while lo > 0 and excess[lo] > half:
            lo -= 1
        hi = k
        while hi < ratio.size - 1 and excess[hi] > half:
            hi += 1
        # The half-power crossings, interpolated between the bins that bracket them.
        f_lo = freqs[lo] + df * _crossing(excess[lo], excess[lo + 1], half) if lo < k else freqs[lo]
        f_hi = freqs[hi - 1] + df * _crossing(excess[hi - 1], excess[hi], half) if hi > k else freqs[hi]
        # Parabolic peak location in log ratio, a fraction of a bin.
        if 0 < k < ratio.size - 1:
            a, b, c = np.log(ratio[k - 1 : k + 2])
            shift = 0.5 * (a - c) / (a - 2 * b + c) if (a - 2 * b + c) < 0 else 0.0
        else:
            shift = 0.0
        f = float(freqs[k] + shift * df)
        bandwidth = max(float(f_hi - f_lo), 0.5 * df)
        f_n.append(f)
        zeta.append(float(np.clip(bandwidth / (2 * f), *DAMPING_RANGE)))
        gain.append(float(np.sqrt(ratio[k]) - 1.0))
    return np.array(f_n), np.array(zeta), np.array(gain)


def _crossing(a: float, b: float, level: float) -> float:
    """Fraction of the way from a to b at which a straight line crosses ``level``."""
    return float(np.clip((level - a) / (b - a), 0.0, 1.0)) if b != a else 0.5


def shaft_lines(x: np.ndarray, fs_hz: float, rpm: float) -> np.ndarray:
    """(2,) amplitudes (g) of the 1x and 2x shaft lines of snapshots x (n, n_samples): the
    magnitude of the mean-removed DFT at the nearest bin, Hann-windowed, averaged over snapshots."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    window = np.hanning(n)
    spec = np.abs(np.fft.rfft((x - x.mean(axis=-1, keepdims=True)) * window, axis=-1)) * 2 / window.sum()
    freqs = np.fft.rfftfreq(n, 1 / fs_hz)
    fr = rpm / 60.0
    return np.array([float(spec[..., np.argmin(np.abs(freqs - k * fr))].mean()) for k in (1, 2)])


def without_shaft_lines(x: np.ndarray, fs_hz: float, rpm: float, harmonics=(1, 2)) -> np.ndarray:
    """Snapshots x (n, n_samples) g less their shaft-synchronous sinusoids (``harmonics`` of the
    shaft rate), each snapshot's least-squares fit of a sine and a cosine per harmonic and a
    mean: the lines of unbalance or looseness, which the rig keeps as ``shaft_g`` and a model
    as ``shaft_modulation``, not as the ringing of the defect's impacts."""
    x = np.asarray(x, dtype=float)
    t = np.arange(x.shape[-1]) / fs_hz
    w = 2 * np.pi * (rpm / 60.0) * np.asarray(harmonics, dtype=float)[:, None] * t[None]
    basis = np.concatenate([np.ones((1, t.size)), np.sin(w), np.cos(w)])  # (1 + 2K, n_samples)
    coef, *_ = np.linalg.lstsq(basis.T, x.reshape(-1, t.size).T, rcond=None)
    lines = (coef[1:].T @ basis[1:]).reshape(x.shape)
    return x - lines


def identify_rig(h: np.ndarray, v: np.ndarray, *, fs_hz: float, rpm: float, healthy=None, max_modes: int = MAX_MODES) -> LearnedRig:
    """Learn the rig from healthy snapshots h, v (H, n_samples) in g (module docstring).

    ``healthy``: the snapshot indices they are (kept with the rig; default 0..H-1).

    Raises:
        DataError: fewer than ``MIN_HEALTHY`` snapshots, or a non-finite sample.
    """
    h, v = np.asarray(h, dtype=float), np.asarray(v, dtype=float)
    if h.ndim != 2 or h.shape != v.shape:
        raise DataError(f"healthy snapshots must be two (H, n_samples) arrays of one shape, got {h.shape} and {v.shape}")
    if h.shape[0] < MIN_HEALTHY:
        raise DataError(
            f"{h.shape[0]} healthy snapshot(s) are too few to learn the rig from (need {MIN_HEALTHY}); "
            "give a record with a healthy start"
        )
    if not (np.all(np.isfinite(h)) and np.all(np.isfinite(v))):
        raise DataError("a healthy snapshot holds a NaN or an infinite sample; clean the record first")
    psds, floors, modes = [], [], []
    for x in (h, v):
        freqs, p = healthy_psd(x, fs_hz)
        floor = spectral_floor(freqs, p)
        psds.append(p)
        floors.append(floor)
        modes.append(find_modes(freqs, p, floor, max_modes=max_modes))
    rms_g = np.sqrt(np.array([np.mean(h**2), np.mean(v**2)]))
    broadband = np.array([rms_g[0] / rms_g[1] if rms_g[1] > 0 else 1.0, 1.0])
    return LearnedRig(
        fs_hz=float(fs_hz),
        rpm=float(rpm),
        freqs_hz=freqs,
        psd=np.stack(psds),
        floor=np.stack(floors),
        modes_hz=(modes[0][0], modes[1][0]),
        damping=(modes[0][1], modes[1][1]),
        gains=(modes[0][2], modes[1][2]),
        broadband=broadband,
        shaft_g=np.stack([shaft_lines(h, fs_hz, rpm), shaft_lines(v, fs_hz, rpm)]),
        rms_g=rms_g,
        healthy=np.arange(h.shape[0]) if healthy is None else np.asarray(healthy, dtype=int),
    )


def mode_response(x: np.ndarray, f_n: float, zeta: float, fs_hz: float) -> np.ndarray:
    """x (..., n_samples) through one mode's band-pass ``2 zeta w s / (s^2 + 2 zeta w s + w^2)``
    (gain 1 at f_n), by the bilinear transform prewarped at f_n, from rest."""
    b, a = _mode_filter(f_n, zeta, fs_hz)
    return lfilter(b, a, x, axis=-1)


def _mode_filter(f_n: float, zeta: float, fs_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital (b, a) of a mode's band-pass; prewarped so that the peak stays at f_n."""
    w = 2 * fs_hz * np.tan(np.pi * min(f_n, 0.49 * fs_hz) / fs_hz)
    return bilinear([2 * zeta * w, 0.0], [1.0, 2 * zeta * w, w * w], fs=fs_hz)


def transmit(excitation: np.ndarray, rig: LearnedRig) -> np.ndarray:
    """excitation (..., n_samples) g at the pedestal -> (..., 2, n_samples) g at the sensors:
    per channel, the defect path's FIR if the rig has one (``defect_path_taps``), else
    ``broadband * (e + sum_m gain_m * mode_m(e))``, the path the healthy modes imply."""
    if rig.defect_taps is not None:
        # fftconvolve's products, with the excitation's transform shared by both channels' taps
        n = excitation.shape[-1]
        nfft = scipy.fft.next_fast_len(n + rig.defect_taps.shape[-1] - 1, real=True)
        spec = scipy.fft.rfft(excitation, nfft, axis=-1, workers=fft_workers())
        return np.stack([scipy.fft.irfft(spec * scipy.fft.rfft(taps, nfft), nfft, axis=-1, workers=fft_workers())[..., :n]
                         for taps in rig.defect_taps], axis=-2)
    out = []
    for c in range(2):
        y = np.array(excitation, dtype=float, copy=True)
        for f, z, g in zip(rig.modes_hz[c], rig.damping[c], rig.gains[c]):
            y += g * mode_response(excitation, f, z, rig.fs_hz)
        out.append(rig.broadband[c] * y)
    return np.stack(out, axis=-2)


def healthy_background(pool_h: np.ndarray, pool_v: np.ndarray, shape: tuple[int, ...], rng: np.random.Generator,
                       onto: np.ndarray | None = None, steady: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
    """(*shape, 2, n_samples) measured healthy snapshots, drawn with replacement from the pool
    (H, n_samples) and circularly shifted by a random lag each, so two draws of one snapshot do
    not repeat its impulses at the same times; added to ``onto`` (*shape, 2, n_samples), if given
    (a view will do), in the same pass. ``steady``: (H, n_samples) per channel, the part of each
    pool snapshot drawn in place, unshifted (:func:`steady_part`); the pool then holds the rest."""
    n = pool_h.shape[-1]
    count = int(np.prod(shape))
    pick = rng.integers(0, pool_h.shape[0], size=count)
    lag = rng.integers(0, n, size=count)
    out = np.empty((count, 2, n))
    base = np.zeros((1, 2, n)) if onto is None else onto.reshape(count, 2, n)
    steady_h, steady_v = (np.zeros((0, n)), np.zeros((0, n))) if steady is None else steady
    _shifted_onto(np.asarray(pool_h, dtype=float), np.asarray(pool_v, dtype=float), np.asarray(steady_h, dtype=float),
                  np.asarray(steady_v, dtype=float), pick, lag, base, out)
    return out.reshape(*shape, 2, n)


@njit(parallel=True, cache=True)
def _shifted_onto(pool_h, pool_v, steady_h, steady_v, pick, lag, base, out):
    """out[i, c] = base[i] + pool_c[pick[i]] circularly shifted left by lag[i] (base (1 or m, 2, n))
    + steady_c[pick[i]] in place (steady (H or 0, n))."""
    n = pool_h.shape[1]
    for i in prange(out.shape[0]):
        b = base[i] if base.shape[0] > 1 else base[0]
        for c in range(2):
            row = pool_h[pick[i]] if c == 0 else pool_v[pick[i]]
            head = n - lag[i]
            for j in range(head):
                out[i, c, j] = b[c, j] + row[lag[i] + j]
            for j in range(head, n):
                out[i, c, j] = b[c, j] + row[j - head]
            if steady_h.shape[0]:
                keep = steady_h[pick[i]] if c == 0 else steady_v[pick[i]]
                for j in range(n):
                    out[i, c, j] += keep[j]


def steady_part(x: np.ndarray, fs_hz: float, below_hz: float = STEADY_BELOW_HZ) -> np.ndarray:
    """(..., n_samples) the content of snapshots x below ``below_hz`` (an FFT low-pass): what a
    shifted background draws in place. Shaft lines rarely fit a snapshot a whole number of
    times, and a circular shift splices them (and any slow drift) mid-snapshot: on the shared
    bearings (1_1, 1_4, 2_1, 3_1) that took 1.1-1.8 off ``shaft_1x_v``; with
    the content below 1 kHz in place the shifted pool reads within 0.15 of the unshifted one."""
    x = np.asarray(x, dtype=float)
    spec = scipy.fft.rfft(x, axis=-1, workers=fft_workers())
    spec[..., np.fft.rfftfreq(x.shape[-1], 1.0 / fs_hz) > below_hz] = 0.0
    return scipy.fft.irfft(spec, n=x.shape[-1], axis=-1, workers=fft_workers())


@dataclass(frozen=True)
class RigModel:
    """What a calibration on a learned rig simulates through: the ``path`` identified from the
    healthy pool (H, n_samples) g, and the pool itself, from which the background is drawn."""

    path: LearnedRig
    pool_h: np.ndarray
    pool_v: np.ndarray

    @functools.cached_property
    def _split(self) -> tuple[np.ndarray, ...]:
        """(steady_h, steady_v, rest_h, rest_v) of the pool (:func:`steady_part`)."""
        steady = [steady_part(p, self.path.fs_hz) for p in (self.pool_h, self.pool_v)]
        return (*steady, self.pool_h - steady[0], self.pool_v - steady[1])

    def background(self, shape: tuple[int, ...], rng: np.random.Generator, onto: np.ndarray | None = None) -> np.ndarray:
        """:func:`healthy_background` of the pool, its content below ``STEADY_BELOW_HZ`` in place."""
        steady_h, steady_v, rest_h, rest_v = self._split
        return healthy_background(rest_h, rest_v, shape, rng, onto=onto, steady=(steady_h, steady_v))


def path_response(rig: LearnedRig, channel: int, freqs_hz: np.ndarray | None = None) -> np.ndarray:
    """|H(f)|^2 of a channel's path over ``freqs_hz`` (default the rig's grid), broadband gain 1."""
    from scipy.signal import freqz

    f = rig.freqs_hz if freqs_hz is None else np.asarray(freqs_hz, dtype=float)
    h = np.ones(f.size, dtype=complex)
    for f_n, z, g in zip(rig.modes_hz[channel], rig.damping[channel], rig.gains[channel]):
        b, a = _mode_filter(f_n, z, rig.fs_hz)
        h += g * freqz(b, a, worN=f, fs=rig.fs_hz)[1]
    return np.abs(h) ** 2


def model_psd(rig: LearnedRig) -> np.ndarray:
    """(2, F) the healthy PSD the identified path implies: the floor (the excitation through the
    broadband gain) times ``|H|^2``. Set beside ``rig.psd``, it shows what the identification caught."""
    return np.stack([rig.floor[c] * path_response(rig, c) for c in range(2)])


def defect_path_taps(excess_psd: np.ndarray, excitation_psd: np.ndarray) -> np.ndarray:
    """(2, 2F - 3) minimum-phase FIR taps of the defect path, from the measured excess PSD
    (2, F) (what the defect added to each channel, g^2/Hz) over the simulated excitation's PSD
    (F,) on the same grid, both as band powers over ``PATH_SMOOTH_BINS``:
    ``|H| = sqrt(excess / excitation)``, so the simulated defect response lands where the
    measured one does, whatever modes carry it; the simulation keeps its timing (ball passes,
    modulation) and its growth. Both are line spectra whose combs need not align (a slipping
    race puts its 50th harmonic 2.5 bins off the model's), and a ratio taken line by line would
    lift the bins between the model's lines by decades: a slipped excitation through that path
    came out 1.8x too loud, up to 4.5x in a band, on an independent case. Minimum phase: a mode
    rings after the impact, not before it."""
    tiny = 1e-30
    out = []

    def band_power(psd):  # a running mean over five decades may round a bin below zero
        return np.maximum(uniform_filter1d(np.asarray(psd, dtype=float), PATH_SMOOTH_BINS), tiny)

    excitation_band = band_power(excitation_psd)
    for excess in np.atleast_2d(excess_psd):
        mag = np.sqrt(band_power(excess) / excitation_band)
        mag[0] = 0.0  # no DC path: an accelerometer does not read a static force
        h = np.roll(np.fft.irfft(mag), mag.size - 1)[1:]  # linear phase, odd length
        out.append(minimum_phase(h * np.hanning(h.size), method="homomorphic", half=False))
    return np.stack(out)


def refined_defect_path_taps(excess_psd: np.ndarray, excitation: np.ndarray, fs_hz: float, *,
                             passes: int = PATH_PASSES) -> np.ndarray:
    """:func:`defect_path_taps` corrected until ``excitation`` through the path has the excess PSD.

    The FIR's window smooths ``|H|`` over a few bins, and the excitation is a line spectrum (the
    ball passes) spanning five decades, so one pass misses the excess by up to 2x in power where
    the excitation is weakest. Each pass runs the excitation (n_samples,) g through the path,
    compares the two PSDs smoothed over ``PATH_SMOOTH_BINS``, and rescales the target by their
    ratio. Returns (2, 2F - 3) taps, as :func:`defect_path_taps`.
    """
    excitation = np.atleast_2d(np.asarray(excitation, dtype=float))
    excitation_psd = healthy_psd(excitation, fs_hz)[1]
    excess = np.maximum(np.atleast_2d(excess_psd), 1e-30)
    target = excess.copy()
    taps = defect_path_taps(target, excitation_psd)
    for _ in range(passes):
        n = excitation.shape[-1]
        # from rest, the path rings at the excitation's first sample: judge it after its length
        y = np.stack([fftconvolve(excitation, t[None], axes=-1)[..., t.size:n] for t in taps])  # (2, k, n - len)
        for c in range(target.shape[0]):
            got = healthy_psd(y[c], fs_hz)[1]
            target[c] *= uniform_filter1d(excess[c], PATH_SMOOTH_BINS) / np.maximum(uniform_filter1d(got, PATH_SMOOTH_BINS), 1e-30)
        taps = defect_path_taps(target, excitation_psd)
    return taps
