"""Vibration signal summaries shared by FPT detection, features, the likelihood and criticism.

All functions take signals of shape (..., n_samples) and reduce the last axis.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import butter, hilbert, sosfiltfilt


def rms(x: np.ndarray) -> np.ndarray:
    """Root mean square over the last axis (same unit as x)."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.mean(x * x, axis=-1))


def kurtosis(x: np.ndarray) -> np.ndarray:
    """Non-excess kurtosis E[(x - mean)^4] / var^2 over the last axis (3 for a Gaussian)."""
    x = np.asarray(x, dtype=float)
    d = x - x.mean(axis=-1, keepdims=True)
    d *= d  # squared deviations in place: d**4 would go through pow, several times slower
    var = np.mean(d, axis=-1)
    d *= d
    return np.mean(d, axis=-1) / np.where(var > 0, var * var, np.inf)


def envelope_spectrum(
    x: np.ndarray, fs_hz: float, *, band_hz: tuple[float, float] | None = None, pad_to: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of the Hilbert envelope of x, optionally band-passed first.

    Args:
        x: (..., n) signal.
        fs_hz: sampling rate (Hz).
        band_hz: (low, high) band-pass before demodulation, the usual way to isolate the
            resonance that defect impacts excite; None uses the raw signal.
        pad_to: zero-pad the envelope to this length for a finer frequency grid.

    Returns:
        (freqs (m,), amplitude (..., m)): one-sided spectrum of the mean-removed envelope.
    """
    x = np.asarray(x, dtype=float)
    if band_hz is not None:
        sos = butter(4, band_hz, btype="bandpass", fs=fs_hz, output="sos")
        x = sosfiltfilt(sos, x, axis=-1)
    env = np.abs(hilbert(x, axis=-1))
    env = env - env.mean(axis=-1, keepdims=True)
    n = x.shape[-1]
    nfft = max(n, pad_to or n)
    spec = np.abs(np.fft.rfft(env * np.hanning(n), n=nfft, axis=-1)) * 2.0 / n
    return np.fft.rfftfreq(nfft, 1.0 / fs_hz), spec


def peak_frequency(freqs: np.ndarray, spec: np.ndarray, near_hz: float, rel_window: float = 0.1) -> float:
    """Frequency of the largest spectral line within ``near_hz * (1 +- rel_window)``.

    The line is located to a fraction of a bin by parabolic interpolation of the log amplitude.
    """
    lo, hi = near_hz * (1 - rel_window), near_hz * (1 + rel_window)
    idx = np.nonzero((freqs >= lo) & (freqs <= hi))[0]
    if idx.size == 0:
        raise ValueError(f"no frequency bins within {lo:.1f}-{hi:.1f} Hz")
    k = idx[np.argmax(spec[idx])]
    if 0 < k < len(spec) - 1:
        a, b, c = np.log(spec[k - 1 : k + 2] + 1e-300)
        denom = a - 2 * b + c
        shift = 0.5 * (a - c) / denom if denom != 0 else 0.0
        return float(freqs[k] + shift * (freqs[1] - freqs[0]))
    return float(freqs[k])
