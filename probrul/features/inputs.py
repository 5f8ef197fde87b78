"""Network inputs of the BDDN (Section IV-A): Table II features and CWT images per snapshot,
ranked and min-max scaled on the training bearings, as windows of L consecutive snapshots.

::

    x (n, m) in g ──time_series_features──> (n, 32) ┐
                  ──cwt_images────────────> (n, S, S)┴─ snapshot_inputs
    source trajectories ──select_top (k)──> columns; ──MinMax (per column / global)──> InputScaler
    scaled (n, k) ──windows(L)──> (n, L, k): row i holds snapshots i-L+1 .. i, the first repeated
                                             where i < L-1, so every snapshot gets a row

The scaler is fit on the training (source) bearings only and applied unchanged to the adaptation
and test bearings (the paper's "boundary values ... predefined based on the minimum and maximum
of the historical training dataset"); nothing is clipped (``probrul.features.scaling``). The
ranking is scale-free (signs, ratios and correlations), so it runs on the raw features.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probrul.errors import ConfigError, DataError
from probrul.features.cwt import IMAGE_SIZE, cwt_images
from probrul.features.ranking import select_top
from probrul.features.scaling import MinMax
from probrul.features.timeseries import FEATURE_NAMES, time_series_features


def snapshot_inputs(x: np.ndarray, fs_hz: float, *, image_size: int = IMAGE_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """All 32 Table II features (n, 32) float64 and CWT images (n, S, S) float32 of snapshots x (n, m)."""
    x = np.asarray(x)
    if x.ndim != 2 or x.shape[0] == 0:
        raise DataError(f"snapshot inputs need (n_snapshots >= 1, n_samples) signals, got shape {x.shape}")
    return time_series_features(x), cwt_images(x, fs_hz, size=image_size)


@dataclass(frozen=True)
class InputScaler:
    """Feature columns kept (best first) and the min-max bounds of features and images.

    Attributes:
        columns: (k,) indices into ``FEATURE_NAMES``.
        features: per-column bounds of the kept columns.
        images: one global bound over every pixel of the training images.
    """

    columns: np.ndarray
    features: MinMax
    images: MinMax

    @classmethod
    def fit(
        cls,
        features: Sequence[np.ndarray],
        images: Sequence[np.ndarray],
        k: int,
        *,
        columns: np.ndarray | None = None,
    ) -> InputScaler:
        """Rank and bound on training bearings: one (n_u, 32) feature and (n_u, S, S) image array each.

        ``columns`` reuses a ranking (e.g. the measured one for simulated inputs) instead of
        ranking ``features`` again.
        """
        if len(features) == 0 or len(features) != len(images):
            raise DataError(f"InputScaler.fit needs one image array per feature array, got {len(features)} and {len(images)}")
        if columns is None:
            columns = select_top(list(features), k)
        columns = np.asarray(columns, dtype=np.int64)
        if columns.ndim != 1 or columns.size == 0 or columns.min() < 0 or columns.max() >= len(FEATURE_NAMES):
            raise ConfigError(f"columns must be indices into the {len(FEATURE_NAMES)} Table II features, was {columns!r}")
        stacked = np.concatenate([np.asarray(f)[:, columns] for f in features])
        return cls(columns, MinMax.fit(stacked, axis=0), MinMax.fit(np.concatenate(list(images)), axis=None))

    @property
    def names(self) -> list[str]:
        """Names of the kept features, best first."""
        return [FEATURE_NAMES[i] for i in self.columns]

    def apply(self, features: np.ndarray, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scaled (n, k) float32 features and (n, S, S) float32 images of one bearing."""
        f = self.features.apply(np.asarray(features, dtype=np.float64)[:, self.columns])
        return f.astype(np.float32), self.images.apply(np.asarray(images, dtype=np.float32))


def windows(features: np.ndarray, seq_len: int) -> np.ndarray:
    """(n, seq_len, k) windows of (n, k) rows: row i is rows i-seq_len+1 .. i, the first repeated before 0."""
    features = np.asarray(features)
    if not (isinstance(seq_len, (int, np.integer)) and seq_len >= 1):
        raise ConfigError(f"seq_len must be a positive integer, was {seq_len!r}")
    if features.ndim != 2 or features.shape[0] == 0:
        raise DataError(f"windows need (n >= 1, k) features, got shape {features.shape}")
    idx = np.arange(features.shape[0])[:, None] + np.arange(1 - seq_len, 1)[None, :]
    return features[np.maximum(idx, 0)]
