"""Network inputs: windows pad with the first snapshot; bounds come from the training bearings only."""

import numpy as np
import pytest

from probrul.errors import ConfigError, DataError
from probrul.features.inputs import InputScaler, snapshot_inputs, windows
from probrul.features.timeseries import FEATURE_NAMES


def test_windows_repeat_the_first_snapshot():
    rows = np.arange(5.0)[:, None] * np.ones((1, 2))
    w = windows(rows, 3)
    assert w.shape == (5, 3, 2)
    np.testing.assert_array_equal(w[:, :, 0], [[0, 0, 0], [0, 0, 1], [0, 1, 2], [1, 2, 3], [2, 3, 4]])
    np.testing.assert_array_equal(windows(rows, 1)[:, 0], rows)


@pytest.mark.parametrize("seq_len, rows, match", [(0, np.ones((3, 2)), "seq_len must be a positive integer"),
                                                  (2, np.ones((0, 2)), r"windows need \(n >= 1, k\)")],
                         ids=["zero-length", "no-rows"])
def test_windows_reject_bad_input(seq_len, rows, match):
    with pytest.raises((ConfigError, DataError), match=match):
        windows(rows, seq_len)


def test_scaler_bounds_come_from_training_only():
    rng = np.random.default_rng(0)
    train = [rng.uniform(0, 1, (20, 32)) + np.linspace(0, 5, 20)[:, None] * (np.arange(32) == 3) for _ in range(2)]
    images = [rng.uniform(0, 2, (20, 8, 8)) for _ in range(2)]
    scaler = InputScaler.fit(train, images, 4)
    assert scaler.columns[0] == 3 and scaler.names[0] == FEATURE_NAMES[3]  # the one trending feature ranks first
    f, v = scaler.apply(train[0], images[0])
    assert f.shape == (20, 4) and f.dtype == np.float32 and v.dtype == np.float32
    both = np.concatenate([scaler.apply(t, i)[0] for t, i in zip(train, images)])
    np.testing.assert_allclose(both.min(axis=0), 0.0, atol=1e-6)
    np.testing.assert_allclose(both.max(axis=0), 1.0, atol=1e-6)
    far, _ = scaler.apply(train[0] + 10.0, images[0])  # a target beyond the training range is not clipped
    assert far.max() > 1.0
    same = InputScaler.fit(images=[i * 2 for i in images], features=[t * 3 for t in train], k=4,
                           columns=scaler.columns)
    np.testing.assert_array_equal(same.columns, scaler.columns)


def test_snapshot_inputs_shapes():
    x = np.random.default_rng(1).standard_normal((3, 1024))
    f, v = snapshot_inputs(x, 25600.0, image_size=40)
    assert f.shape == (3, 32) and v.shape == (3, 40, 40)
