"""CWT images: shape, dtype, frequency rows, and a tone's energy at its row."""

import numpy as np
import pytest

from probrul.errors import ConfigError, DataError
from probrul.features.cwt import cwt_frequencies, cwt_images

FS = 25600.0
T = np.arange(2560) / FS


def test_shape_dtype_and_frequency_axis():
    x = np.random.default_rng(0).normal(size=(3, 2560))
    images = cwt_images(x, FS)
    assert images.shape == (3, 80, 80) and images.dtype == np.float32 and np.all(images >= 0)
    f = cwt_frequencies()
    assert f.shape == (80,) and f[0] == pytest.approx(12800) and f[-1] == pytest.approx(100)
    assert np.all(np.diff(f) < 0)


@pytest.mark.parametrize("f_hz", [300.0, 2000.0, 6000.0], ids=["300Hz", "2kHz", "6kHz"])
def test_tone_peaks_at_its_row(f_hz):
    image = cwt_images(np.sin(2 * np.pi * f_hz * T)[None, :], FS)[0]
    f = cwt_frequencies()
    peak_row = int(np.argmax(image[:, 20:60].mean(axis=1)))  # middle columns: no edge effects
    assert abs(np.log(f[peak_row] / f_hz)) < 0.1  # within 10 %, about two rows


def test_uneven_length_and_batching_agree():
    x = np.random.default_rng(1).normal(size=(40, 1000))  # 40 > one chunk; 1000 not a multiple of 80
    images = cwt_images(x, FS, size=16)
    assert images.shape == (40, 16, 16)
    np.testing.assert_allclose(images[35], cwt_images(x[35:36], FS, size=16)[0], rtol=1e-6)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"x": np.zeros((1, 50))}, DataError, "n_samples >= 80"),
        ({"f_max_hz": 20000.0}, ConfigError, "fs_hz / 2"),
        ({"f_min_hz": 0.0}, ConfigError, "0 < f_min_hz"),
    ],
    ids=["short", "above-nyquist", "zero-fmin"],
)
def test_bad_input(kwargs, error, match):
    x = kwargs.pop("x", np.zeros((1, 2560)))
    with pytest.raises(error, match=match):
        cwt_images(x, FS, **kwargs)
