"""Vibration signal summaries shared by FPT detection, features, the likelihood and criticism.

All functions take signals of shape (..., n_samples) and reduce the last axis.
"""

from __future__ import annotations

import functools

import numpy as np
import scipy.fft
from numba import get_num_threads, njit, prange
from scipy.signal import butter, sosfiltfilt


def fft_workers() -> int:
    """Threads for the FFTs of a batch of snapshots: numba's count in the calling thread (all
    cores, or the one a cluster's worker pins), so one setting governs both pools. Each row's
    numbers do not depend on how the rows are split."""
    return get_num_threads()


def rms(x: np.ndarray) -> np.ndarray:
    """Root mean square over the last axis (same unit as x)."""
    return rms_and_kurtosis(x)[0]


def kurtosis(x: np.ndarray) -> np.ndarray:
    """Non-excess kurtosis E[(x - mean)^4] / var^2 over the last axis (3 for a Gaussian; 0 for a
    constant)."""
    return rms_and_kurtosis(x)[1]


def rms_and_kurtosis(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(rms, kurtosis) over the last axis of x (..., n), each (...,): two passes over each row
    (numpy's temporaries made them ten, a fifth of a criticism fit)."""
    x = np.asarray(x, dtype=float)
    rows = np.ascontiguousarray(x.reshape(-1, x.shape[-1]))
    r, k = _row_moments(rows)
    return r.reshape(x.shape[:-1]), k.reshape(x.shape[:-1])


@njit(parallel=True, cache=True)
def _row_moments(x):
    m, n = x.shape
    r, k = np.empty(m), np.empty(m)
    for i in prange(m):
        total, square = 0.0, 0.0
        for j in range(n):
            total += x[i, j]
            square += x[i, j] * x[i, j]
        mean = total / n
        m2, m4 = 0.0, 0.0
        for j in range(n):
            d2 = (x[i, j] - mean) ** 2
            m2 += d2
            m4 += d2 * d2
        m2 /= n
        r[i] = np.sqrt(square / n)
        k[i] = 0.0 if m2 == 0.0 else (m4 / n) / (m2 * m2)  # a NaN row stays NaN
    return r, k


def spectrum(x: np.ndarray) -> np.ndarray:
    """(..., n // 2 + 1) complex ``rfft`` of x (..., n) over the last axis, on every core: what
    :func:`power_spectrum` and :func:`envelope` share when a caller wants both."""
    return scipy.fft.rfft(np.asarray(x, dtype=float), axis=-1, workers=fft_workers())


def power_spectrum(x: np.ndarray, spec: np.ndarray | None = None) -> np.ndarray:
    """(..., n // 2 + 1) |rfft(x - mean)|^2 of x (..., n), unnormalised (x's unit squared);
    ``spec``: x's :func:`spectrum`, if the caller has it."""
    spec = spectrum(x) if spec is None else spec
    power = spec.real**2 + spec.imag**2
    power[..., 0] = 0.0  # the mean's bin: removing the mean only zeroes it
    return power


def envelope_spectrum(
    x: np.ndarray,
    fs_hz: float,
    *,
    band_hz: tuple[float, float] | None = None,
    pad_to: int | None = None,
    range_hz: tuple[float, float] | None = None,
    spec: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Amplitude spectrum of the Hilbert envelope of x, optionally band-passed first.

    Args:
        x: (..., n) signal.
        fs_hz: sampling rate (Hz).
        band_hz: (low, high) band-pass before demodulation, the usual way to isolate the
            resonance that defect impacts excite; None uses the raw signal.
        pad_to: zero-pad the envelope to this length for a finer frequency grid.
        range_hz: (low, high): only the bins of the padded grid within it, the same values as
            the full spectrum's there (``zoom_bins``); None keeps every bin.
        spec: x's :func:`spectrum`, if the caller has it (not with ``band_hz``).

    Returns:
        (freqs (m,), amplitude (..., m)): one-sided spectrum of the mean-removed envelope.
    """
    x = np.asarray(x, dtype=float)
    if band_hz is not None:
        if spec is not None:
            raise ValueError("envelope_spectrum: spec is the unfiltered signal's; give band_hz or spec, not both")
        sos = butter(4, band_hz, btype="bandpass", fs=fs_hz, output="sos")
        x = sosfiltfilt(sos, x, axis=-1)
    n = x.shape[-1]
    nfft = max(n, pad_to or n)
    freqs = np.fft.rfftfreq(nfft, 1.0 / fs_hz)
    windowed = _centred_windowed(envelope(x, spec), _hanning(n))
    if range_hz is None:
        return freqs, np.abs(np.fft.rfft(windowed, n=nfft, axis=-1)) * 2.0 / n
    first, stop = np.searchsorted(freqs, range_hz[0]), np.searchsorted(freqs, range_hz[1], side="right")
    return freqs[first:stop], np.abs(zoom_bins(windowed, nfft, first, stop)) * 2.0 / n


# A matrix product runs near the machine's peak and an FFT far from it: the direct sum is the
# cheaper way to a few hundred bins of a long zero-padded transform (PRONOSTIA's 2560 samples
# padded 8-fold, about 200 bins: 5x), the FFT to thousands (XJTU-SY's 32768 samples).
_DIRECT_DFT_SPEEDUP = 8.0


def zoom_bins(x: np.ndarray, nfft: int, first: int, stop: int) -> np.ndarray:
    """(..., stop - first) complex bins ``first..stop-1`` of ``np.fft.rfft(x, n=nfft)``, x (..., n).

    By the direct sum over the n samples where that costs less than the whole transform, else
    by the FFT: the same numbers either way, to rounding.
    """
    n = x.shape[-1]
    if (stop - first) * n > _DIRECT_DFT_SPEEDUP * nfft * np.log2(max(nfft, 2)):
        return np.fft.rfft(x, n=nfft, axis=-1)[..., first:stop]
    k = stop - first
    # one 2-D product: numpy runs a stacked (3-D) matmul as many small ones, 9x slower here
    both = (x.reshape(-1, n) @ _dft_matrix(n, nfft, first, stop)).reshape(*x.shape[:-1], 2 * k)
    return both[..., :k] - 1j * both[..., k:]


@functools.lru_cache(maxsize=8)
def _dft_matrix(n: int, nfft: int, first: int, stop: int) -> np.ndarray:
    """(n, 2K) [cos | sin] of the DFT kernel ``exp(-2 pi i m j / nfft)``, j = first..stop-1; the
    phase is reduced modulo nfft in integers, so it keeps its precision for large m j."""
    phase = (np.arange(n, dtype=np.int64)[:, None] * np.arange(first, stop, dtype=np.int64)[None, :]) % nfft
    angle = (2.0 * np.pi / nfft) * phase
    return np.ascontiguousarray(np.concatenate([np.cos(angle), np.sin(angle)], axis=1))


def envelope(x: np.ndarray, spec: np.ndarray | None = None) -> np.ndarray:
    """(..., n) Hilbert envelope |x + i H(x)| of real x (..., n): ``|scipy.signal.hilbert(x)|`` to
    rounding. H(x) is a real inverse FFT of the quarter-turned spectrum, so the whole envelope
    costs one real FFT each way (scipy's complex inverse is twice that); ``spec``: x's
    :func:`spectrum`, if the caller has it (left as it is)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    turned = (spectrum(x) if spec is None else spec) * -1j
    turned[..., 0] = 0.0  # H leaves out the mean and, for even n, the Nyquist bin
    if n % 2 == 0:
        turned[..., n // 2] = 0.0
    # (not overwrite_x: pocketfft's in-place real inverse is 4x slower here)
    quadrature = scipy.fft.irfft(turned, n=n, axis=-1, workers=fft_workers())
    return _modulus_onto(quadrature, np.ascontiguousarray(x))


@njit(parallel=True, cache=True)
def _modulus_onto(q, x):
    """sqrt(q^2 + x^2) into q (..., n), one pass a row: numpy's x * x temporary alone cost as much
    as the inverse FFT (its pages are new each call); the same operations, so the same numbers.
    (np.hypot guards overflow, at twice the cost.)"""
    rows = q.reshape(-1, q.shape[-1])
    xs = x.reshape(-1, x.shape[-1])
    for i in prange(rows.shape[0]):
        for j in range(rows.shape[1]):
            a = rows[i, j]
            b = xs[i, j]
            rows[i, j] = np.sqrt(a * a + b * b)
    return q


@functools.lru_cache(maxsize=4)
def _hanning(n: int) -> np.ndarray:
    return np.hanning(n)


@njit(parallel=True, cache=True)
def _centred_windowed(env, window):
    """(env - its row mean) * window, env (..., n) and window (n,), in one pass a row."""
    rows = env.reshape(-1, env.shape[-1])
    out = np.empty_like(rows)
    n = rows.shape[1]
    for i in prange(rows.shape[0]):
        mean = rows[i].mean()
        for j in range(n):
            out[i, j] = (rows[i, j] - mean) * window[j]
    return out.reshape(env.shape)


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


def impulsive_band(x: np.ndarray, fs_hz: float, *, width_share: float = 0.125) -> tuple[float, float]:
    """(low, high) Hz: of the half-overlapping bands ``width_share`` of Nyquist wide, the one
    where ``x`` (n, n_samples), band-passed, has the largest mean kurtosis: where impacts ring
    (one level of Antoni's kurtogram, MSSP 21(1), 2007). A fixed band misses a rig whose
    defect rings elsewhere (the paper's rig rings near 1.5 kHz, the shared bearings higher)."""
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    f = np.fft.rfftfreq(n, 1.0 / fs_hz)
    spectrum = np.fft.rfft(x - x.mean(axis=-1, keepdims=True), axis=-1)
    width = width_share * fs_hz / 2
    best = (-np.inf, (0.0, width))
    for lo in np.arange(0.0, fs_hz / 2 - width + 1e-9, width / 2):
        y = np.fft.irfft(np.where((f >= lo) & (f < lo + width), spectrum, 0.0), n=n, axis=-1)
        score = float(np.mean(np.log(kurtosis(y))))
        if score > best[0]:
            best = (score, (float(lo), float(lo + width)))
    return best[1]


def squared_envelope_spectrum(
    x: np.ndarray, fs_hz: float, *, band_hz: tuple[float, float], pad: int = 16, max_hz: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Squared envelope spectrum (SES) of x, normalised so that Gaussian vibration gives about 1.

    The analytic signal of the band ``band_hz`` (an FFT brick wall), its squared magnitude e(t),
    then ``|FFT(Hann (e - mean e))|^2 / sum Hann^2 / mean(e)^2`` zero-padded ``pad`` times
    (Randall & Antoni, MSSP 25(2), 2011). The normalisation removes the level, so a louder
    background leaves it in place and only impulsiveness at a rate (a line) stands out.

    Args:
        x: (..., n) signal.
        max_hz: keep the frequencies up to this (the fault lines' range), None keeps all.

    Returns:
        (freqs (m,) Hz, SES (..., m), dimensionless).
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[-1]
    f = np.fft.fftfreq(n, 1.0 / fs_hz)
    keep = (f >= band_hz[0]) & (f <= band_hz[1])
    analytic = np.fft.ifft(np.where(keep, 2.0 * np.fft.fft(x, axis=-1), 0.0), axis=-1)
    e = analytic.real**2 + analytic.imag**2
    mean = e.mean(axis=-1, keepdims=True)
    w = np.hanning(n)
    freqs = np.fft.rfftfreq(pad * n, 1.0 / fs_hz)
    m = freqs.size if max_hz is None else int(np.searchsorted(freqs, max_hz, side="right"))
    spec = np.fft.rfft(w * (e - mean), n=pad * n, axis=-1)[..., :m]
    ses = (spec.real**2 + spec.imag**2) / np.sum(w * w) / np.maximum(mean, 1e-300) ** 2
    return freqs[:m], ses


def harmonic_comb(freqs: np.ndarray, ratio: np.ndarray, f0_hz: np.ndarray, max_hz: float) -> np.ndarray:
    """Mean of ``ratio`` (..., m) over the first H harmonics k f0 of each candidate fundamental
    ``f0_hz`` (G,), H the most that keep every candidate's within ``max_hz``: a comb resolves a
    fundamental far finer than one line's bin. The same H for all candidates, or the comb would
    favour those that drop a weak top harmonic (a bias of 0.5 % of BPFO, seen on an
    independent case).

    Returns (..., G). Each harmonic reads the nearest frequency bin (``freqs`` evenly spaced).
    """
    df = freqs[1] - freqs[0]
    f0 = np.asarray(f0_hz, dtype=float)
    k = np.arange(1, max(1, int(max_hz // f0.max())) + 1)
    idx = np.clip(np.rint(f0[:, None] * k[None, :] / df).astype(int), 0, freqs.size - 1)  # (G, H)
    return ratio[..., idx].mean(axis=-1)
