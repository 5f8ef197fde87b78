"""CWT time-frequency images of vibration snapshots, the 80 x 80 inputs of the CNN (Section IV-A).

::

    x (n, m) ──complex Morlet CWT, `size` log-spaced frequencies f_max..f_min──> (size, n, m)
             ──modulus, mean over `size` equal time blocks───────────────────> (n, size, size)

The paper says only "continuous wavelet transform ... resized into a 2-D image with a size of
80x80". probrul's choices: the complex Morlet ``cmor1.5-1.0`` (bandwidth 1.5, centre 1 Hz at
scale 1), whose modulus is a smooth envelope where the real ``morl``'s oscillates at the carrier;
the frequency axis is sampled directly at ``size`` log-spaced frequencies from 12.8 kHz (Nyquist
of 25.6 kHz) down to 100 Hz, so only the time axis is resized, by averaging the modulus over
``size`` equal blocks (32 samples for a 2560-sample snapshot). Row 0 is the highest frequency.
pywt's FFT method (about 10 ms an image on one core) replaces its direct convolution (about 100 ms).
"""

from __future__ import annotations

import numpy as np
import pywt

from probrul.errors import ConfigError, DataError

WAVELET = "cmor1.5-1.0"
IMAGE_SIZE = 80
F_MIN_HZ = 100.0
F_MAX_HZ = 12800.0
_CHUNK = 32  # snapshots per pywt call: bounds the complex (size, chunk, m) output to ~50 MB


def cwt_frequencies(size: int = IMAGE_SIZE, f_min_hz: float = F_MIN_HZ, f_max_hz: float = F_MAX_HZ) -> np.ndarray:
    """(size,) centre frequency (Hz) of each image row, log-spaced from f_max_hz down to f_min_hz."""
    return np.geomspace(f_max_hz, f_min_hz, size)


def cwt_images(
    x: np.ndarray,
    fs_hz: float,
    *,
    size: int = IMAGE_SIZE,
    f_min_hz: float = F_MIN_HZ,
    f_max_hz: float = F_MAX_HZ,
) -> np.ndarray:
    """CWT modulus image of each snapshot.

    Args:
        x: (n_snapshots, n_samples) acceleration in g, n_samples >= size.
        fs_hz: sampling rate (Hz); f_max_hz must not exceed fs_hz / 2.
        size: image height (frequencies) and width (time blocks).
        f_min_hz, f_max_hz: frequency range of the rows (Hz).

    Returns:
        (n_snapshots, size, size) float32 modulus in g; [i, r, c] is snapshot i at frequency
        ``cwt_frequencies(size, f_min_hz, f_max_hz)[r]`` over time block c.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] < size:
        raise DataError(f"CWT images need snapshots of shape (n_snapshots, n_samples >= {size}), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise DataError("CWT images: the snapshots hold NaN or inf")
    if not (isinstance(size, (int, np.integer)) and size >= 2):
        raise ConfigError(f"size must be an integer >= 2 pixels, was {size!r}")
    if not 0 < f_min_hz < f_max_hz <= fs_hz / 2:
        raise ConfigError(
            f"need 0 < f_min_hz < f_max_hz <= fs_hz / 2 = {fs_hz / 2:g} Hz, "
            f"was f_min_hz={f_min_hz!r}, f_max_hz={f_max_hz!r}"
        )
    scales = pywt.central_frequency(WAVELET) * fs_hz / cwt_frequencies(size, f_min_hz, f_max_hz)
    # block edges: equal blocks when size divides n_samples, else blocks differ by one sample
    edges = np.linspace(0, x.shape[1], size + 1).round().astype(int)
    widths = np.diff(edges).astype(np.float64)
    out = np.empty((x.shape[0], size, size), dtype=np.float32)
    for start in range(0, x.shape[0], _CHUNK):
        coef, _ = pywt.cwt(x[start : start + _CHUNK], scales, WAVELET, method="fft", axis=-1)
        modulus = np.abs(coef)  # (size, chunk, n_samples)
        blocks = np.add.reduceat(modulus, edges[:-1], axis=-1) / widths
        out[start : start + _CHUNK] = blocks.transpose(1, 0, 2)
    return out
