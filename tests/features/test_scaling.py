"""Min-max bounds come from the training data only."""

import numpy as np
import pytest

from probrul.errors import DataError
from probrul.features.scaling import MinMax, normalise_minmax


def test_bounds_from_train_applied_to_others():
    train = np.array([[0.0, 10.0, 5.0], [2.0, 20.0, 5.0]])
    test = np.array([[1.0, 30.0, 7.0], [-2.0, 15.0, 5.0]])
    tr, te = normalise_minmax(train, test)
    np.testing.assert_allclose(tr, [[0, 0, 0], [1, 1, 0]])
    np.testing.assert_allclose(te, [[0.5, 2.0, 0], [-1.0, 0.5, 0]])  # not clipped; constant column -> 0
    (te_clipped,) = normalise_minmax(train, test, clip=True)[1:]
    assert te_clipped.min() == 0 and te_clipped.max() == 1


def test_global_bounds_for_images_keep_float32():
    images = np.random.default_rng(0).random((5, 8, 8)).astype(np.float32)
    scaled = MinMax.fit(images, axis=None).apply(images)
    assert scaled.dtype == np.float32 and scaled.min() == 0 and scaled.max() == pytest.approx(1)


def test_bad_train():
    with pytest.raises(DataError, match="non-empty, finite"):
        MinMax.fit(np.array([[np.nan]]))
