"""The 32 time-series features of Table II (Section IV-A), one row per vibration snapshot.

::

    x (n, m) in g ──15 time-domain statistics──────────────> F1..F15
                  ──wavelet packet, db4, level 4 (16 bands)─> F16..F31 band energies
                  ──std of arccosh(1 + |x|)─────────────────> F32

Table II names the features but gives no formulas; where a name admits several readings, the
one used is written here and in the feature's entry of ``FEATURE_NAMES``:

- F12 "mean absolute square" is read as the square-root amplitude ``(mean sqrt|x|)^2``, the
  denominator of the margin factor F15 (Table II lists the two together, and "mean absolute
  square" is not otherwise distinct from the variance F6 or the mean square RMS^2 of F7).
- F16..F31 "energies of sub-bands": sums of squared coefficients of the 16 terminal nodes of a
  level-4 wavelet packet (Daubechies db4, periodised), in frequency order, so F16 covers roughly
  0..fs/32 and F31 roughly 15 fs/32..fs/2. db4 is orthogonal and periodisation keeps the
  transform orthonormal: for ``m`` a multiple of 16 the 16 energies sum to ``sum(x**2)`` exactly.
  The units are g^2 (a sum over samples, not a mean).
- F32 "standard deviation of inverse hyperbolic cosine": ``std(arccosh(1 + |x|))``; arccosh is
  defined on [1, inf), and ``1 + |x|`` maps every sample there, 0 g to 0.

A flat snapshot (all samples equal) has no shape: the ratio features F9..F15 are 0 where their
denominator is 0, as ``probrul.signal.kurtosis`` returns for zero variance.
"""

from __future__ import annotations

import numpy as np
import pywt

from probrul.errors import DataError
from probrul.signal import kurtosis, rms

WAVELET = "db4"
PACKET_LEVEL = 4  # 2**4 = 16 sub-bands, F16..F31

FEATURE_NAMES: tuple[str, ...] = (
    "max",  # F1
    "min",  # F2
    "mean",  # F3
    "peak_to_peak",  # F4: max - min
    "mean_abs",  # F5: mean |x|
    "variance",  # F6: population variance (ddof 0)
    "rms",  # F7
    "std",  # F8: sqrt(F6)
    "skewness",  # F9: E[(x - mean)^3] / std^3
    "kurtosis",  # F10: non-excess, 3 for a Gaussian
    "shape_factor",  # F11: rms / mean |x|
    "sqrt_amplitude",  # F12: (mean sqrt|x|)^2, Table II's "mean absolute square"
    "crest_factor",  # F13: max |x| / rms
    "impulse_factor",  # F14: max |x| / mean |x|
    "margin_factor",  # F15: max |x| / F12
    *(f"wp_energy_{k:02d}" for k in range(2**PACKET_LEVEL)),  # F16..F31, low to high band
    "std_arccosh",  # F32: std(arccosh(1 + |x|))
)
N_FEATURES = len(FEATURE_NAMES)  # 32


def time_series_features(x: np.ndarray) -> np.ndarray:
    """Table II features of each snapshot.

    Args:
        x: (n_snapshots, n_samples) acceleration in g; n_samples >= 16 for the wavelet packet.

    Returns:
        (n_snapshots, 32) float64, columns in the order of ``FEATURE_NAMES``. F1..F5, F7, F8 and
        F12 are in g, F6 in g^2, F16..F31 in g^2 (summed over samples); the rest are unitless.

    Raises:
        DataError: x is not 2-D, too short, or holds NaN or inf.
    """
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] < 2**PACKET_LEVEL:
        raise DataError(
            f"features need snapshots of shape (n_snapshots, n_samples >= {2**PACKET_LEVEL}), got {x.shape}; "
            "pass record.h or record.v"
        )
    if not np.all(np.isfinite(x)):
        raise DataError("features: the snapshots hold NaN or inf; check the reader or the simulation")
    ax = np.abs(x)
    mean = x.mean(axis=-1)
    d = x - mean[:, None]
    var = np.mean(d * d, axis=-1)
    std = np.sqrt(var)
    x_rms = rms(x)
    mean_abs = ax.mean(axis=-1)
    peak = ax.max(axis=-1)
    sqrt_amp = np.mean(np.sqrt(ax), axis=-1) ** 2
    time_domain = [
        x.max(axis=-1),
        x.min(axis=-1),
        mean,
        np.ptp(x, axis=-1),
        mean_abs,
        var,
        x_rms,
        std,
        _ratio(np.mean(d**3, axis=-1), std**3),
        kurtosis(x),
        _ratio(x_rms, mean_abs),
        sqrt_amp,
        _ratio(peak, x_rms),
        _ratio(peak, mean_abs),
        _ratio(peak, sqrt_amp),
    ]
    trig = np.std(np.arccosh(1.0 + ax), axis=-1)
    return np.column_stack([*time_domain, subband_energies(x), trig])


def subband_energies(x: np.ndarray) -> np.ndarray:
    """F16..F31: energy of each level-4 db4 wavelet-packet node, lowest band first.

    Args:
        x: (n_snapshots, n_samples) in g.

    Returns:
        (n_snapshots, 16) sums of squared packet coefficients (g^2); band k spans roughly
        [k, k + 1] * fs / 32 (the db4 filters are not ideal, so neighbouring bands leak).
    """
    packet = pywt.WaveletPacket(np.asarray(x, dtype=np.float64), WAVELET, mode="periodization",
                                maxlevel=PACKET_LEVEL, axis=-1)
    nodes = packet.get_level(PACKET_LEVEL, order="freq")
    return np.stack([np.sum(node.data**2, axis=-1) for node in nodes], axis=-1)


def _ratio(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """num / den, 0 where den is 0 (a flat snapshot)."""
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)
