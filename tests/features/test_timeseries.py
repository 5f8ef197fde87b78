"""Table II features against hand computations on sines, constants and white noise."""

import numpy as np
import pytest

from probrul.errors import DataError
from probrul.features.timeseries import FEATURE_NAMES, N_FEATURES, time_series_features

FS = 25600.0
T = np.arange(2560) / FS


def feature(x: np.ndarray, name: str) -> np.ndarray:
    return time_series_features(x)[:, FEATURE_NAMES.index(name)]


@pytest.fixture
def sine():
    """Amplitude 2 g at 100 Hz: 10 whole periods of 256 samples."""
    return 2.0 * np.sin(2 * np.pi * 100.0 * T)[None, :]


def test_names_and_shape():
    x = np.random.default_rng(0).normal(size=(7, 2560))
    assert N_FEATURES == 32 == len(set(FEATURE_NAMES))
    f = time_series_features(x)
    assert f.shape == (7, 32) and f.dtype == np.float64 and np.all(np.isfinite(f))


def test_sine_closed_forms(sine):
    a = 2.0
    # mean sqrt|A sin| = sqrt(A) * 2/pi * int_0^{pi/2} sqrt(sin) = sqrt(A) * 2/pi * 1.1981402347
    sqrt_amp = a * (2 / np.pi * 1.1981402347355922) ** 2
    expected = {
        "max": a, "min": -a, "mean": 0.0, "peak_to_peak": 2 * a, "mean_abs": 2 * a / np.pi,
        "variance": a**2 / 2, "rms": a / np.sqrt(2), "std": a / np.sqrt(2), "skewness": 0.0,
        "kurtosis": 1.5, "shape_factor": np.pi / (2 * np.sqrt(2)), "sqrt_amplitude": sqrt_amp,
        "crest_factor": np.sqrt(2), "impulse_factor": np.pi / 2, "margin_factor": a / sqrt_amp,
    }
    f = time_series_features(sine)[0]
    for name, value in expected.items():
        assert f[FEATURE_NAMES.index(name)] == pytest.approx(value, rel=2e-3, abs=1e-9), name


def test_subband_energies_sum_to_signal_energy():
    x = np.random.default_rng(1).normal(size=(4, 2560))
    bands = time_series_features(x)[:, 15:31]
    np.testing.assert_allclose(bands.sum(axis=1), np.sum(x**2, axis=1), rtol=1e-10)


@pytest.mark.parametrize("band", [0, 5, 10, 15], ids=lambda b: f"band{b}")
def test_tone_energy_in_its_band(band):
    f_hz = (band + 0.5) * FS / 32  # centre of wavelet-packet band `band`
    bands = time_series_features(np.sin(2 * np.pi * f_hz * T)[None, :])[0, 15:31]
    assert np.argmax(bands) == band and bands[band] > 0.6 * bands.sum()  # db4 bands leak ~25 %


def test_arccosh_feature_on_square_wave():
    x = np.where(np.arange(2560) % 2 == 0, 1.0, 0.0)[None, :]  # |x| is 0 or 1 equally often
    assert feature(x, "std_arccosh")[0] == pytest.approx(np.arccosh(2.0) / 2)


def test_flat_snapshot_ratios_are_zero():
    f = time_series_features(np.zeros((1, 64)))[0]
    assert np.all(np.isfinite(f)) and np.all(f == 0)


@pytest.mark.parametrize(
    "x, match",
    [(np.zeros(2560), "n_snapshots"), (np.zeros((2, 8)), "n_samples >= 16"),
     (np.full((1, 64), np.nan), "NaN")],
    ids=["1d", "short", "nan"],
)
def test_bad_input(x, match):
    with pytest.raises(DataError, match=match):
        time_series_features(x)
