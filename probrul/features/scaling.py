"""Min-max normalisation with bounds from the training data only (Section IV-A).

The paper: "the normalization boundary values for the testing dataset are predefined based on
the minimum and maximum of the historical training dataset". ``MinMax.fit`` takes those bounds
from the training array and ``MinMax.apply`` maps any array with them.

Not clipped by default: a target bearing more degraded than any source leaves [0, 1], and
clipping would flatten exactly the late-life trend the RUL regressor needs; pass ``clip=True``
to saturate at the training range instead. A feature constant over the training data maps to 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probrul.errors import DataError


@dataclass(frozen=True)
class MinMax:
    """Per-feature bounds; ``low``, ``high`` have the feature shape (e.g. (F,), or () for global)."""

    low: np.ndarray
    high: np.ndarray

    @classmethod
    def fit(cls, train: np.ndarray, *, axis: int | tuple[int, ...] | None = 0) -> MinMax:
        """Bounds of ``train`` reduced over ``axis``: 0 gives one bound per feature column of an
        (n, F) array; None gives one global bound (e.g. for (n, 80, 80) CWT images)."""
        train = np.asarray(train, dtype=np.float64)
        if train.size == 0 or not np.all(np.isfinite(train)):
            raise DataError(f"min-max bounds need a non-empty, finite training array, got shape {train.shape}")
        return cls(np.min(train, axis=axis), np.max(train, axis=axis))

    def apply(self, x: np.ndarray, *, clip: bool = False) -> np.ndarray:
        """(x - low) / (high - low) in x's dtype if floating (else float64); [0, 1] on the training data."""
        x = np.asarray(x)
        dtype = x.dtype if np.issubdtype(x.dtype, np.floating) else np.float64
        span = self.high - self.low
        scaled = np.divide(x - self.low, span, out=np.zeros(np.broadcast_shapes(x.shape, span.shape)),
                           where=span > 0)
        if clip:
            scaled = np.clip(scaled, 0.0, 1.0)
        return scaled.astype(dtype, copy=False)


def normalise_minmax(
    train: np.ndarray, *others: np.ndarray, axis: int | tuple[int, ...] | None = 0, clip: bool = False
) -> tuple[np.ndarray, ...]:
    """(train, *others) scaled with the bounds of ``train`` (see ``MinMax``).

    Args:
        train: (n, F) training features (source bearings, plus simulations if augmented).
        others: arrays of the same feature shape (adaptation, test).
        axis: axes reduced for the bounds; 0 is per feature.
        clip: saturate others to [0, 1] (default False: see the module docstring).
    """
    scaler = MinMax.fit(train, axis=axis)
    return tuple(scaler.apply(a, clip=clip) for a in (train, *others))
