"""One bearing's run-to-failure record, and the shared ``.npz`` layout every reader and writer uses.

The ``.npz`` layout is that of ``shared/data/femto/*.npz`` (its README): ``h``, ``v`` (n, m)
acceleration in g; ``snapshot`` int32 file numbers; ``t_s`` float64 snapshot times in s from the
first; ``meta`` a JSON string with at least dataset, bearing, rpm, load_N and fs_hz.
``probrul simulate`` writes the same layout, so simulated and measured bearings are
interchangeable.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from probrul.atomic import atomic_path
from probrul.bearings import BearingGeometry
from probrul.errors import DataError


@dataclass(frozen=True)
class BearingRecord:
    """A bearing's vibration snapshots with its operating condition and geometry.

    Attributes:
        dataset: "PRONOSTIA", "XJTU-SY" or "simulated".
        bearing: bearing id, e.g. "Bearing1_1".
        rpm: shaft speed (rev/min).
        load_n: radial load on the tested bearing (N).
        fs_hz: sampling rate (Hz).
        t_s: (n_snapshots,) start time of each snapshot in s from the first snapshot.
        h, v: (n_snapshots, n_samples) horizontal and vertical acceleration in g, float32.
        geometry: the catalogued bearing (``probrul.bearings``).
        meta: everything else the source said (provenance, truncation point, ...).
    """

    dataset: str
    bearing: str
    rpm: float
    load_n: float
    fs_hz: float
    t_s: np.ndarray
    h: np.ndarray
    v: np.ndarray
    geometry: BearingGeometry
    meta: dict = field(default_factory=dict)

    @property
    def n_snapshots(self) -> int:
        return int(self.h.shape[0])

    @property
    def snapshot_interval_s(self) -> float:
        """Median spacing of snapshots (s); 0 for a single snapshot."""
        if self.n_snapshots < 2:
            return 0.0
        return float(np.median(np.diff(self.t_s)))

    def head(self, n: int) -> BearingRecord:
        """The first ``n`` snapshots (a record truncated as the PHM 2012 test set is)."""
        if not 1 <= n <= self.n_snapshots:
            raise DataError(f"{self.bearing}: cannot keep {n} of {self.n_snapshots} snapshots")
        return replace(self, t_s=self.t_s[:n], h=self.h[:n], v=self.v[:n], meta={**self.meta, "truncated_to": int(n)})

    @property
    def life_min(self) -> float:
        """Observed life in minutes: last snapshot time plus one snapshot interval.

        For PRONOSTIA this is n_snapshots x 10 s, the convention of the data README
        (Bearing1_1: 2803 snapshots, 467.2 min).
        """
        # A single snapshot (a simulation) lasts as long as its signal.
        last = self.snapshot_interval_s or float(self.meta.get("snapshot_duration_s", self.h.shape[1] / self.fs_hz))
        return (float(self.t_s[-1]) + last) / 60.0


def write_npz(record: BearingRecord, path: str | os.PathLike, *, snapshot: np.ndarray | None = None) -> Path:
    """Write ``record`` in the shared ``.npz`` layout, atomically (temp file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    n = record.n_snapshots
    meta = {
        **record.meta,
        "dataset": record.dataset,
        "bearing": record.bearing,
        "rpm": record.rpm,
        "load_N": record.load_n,
        "fs_hz": record.fs_hz,
        "n_snapshots": n,
        "samples_per_snapshot": int(record.h.shape[1]),
        "snapshot_interval_s": record.snapshot_interval_s,
    }
    if snapshot is None:
        snapshot = np.arange(1, n + 1, dtype=np.int32)
    # np.savez appends ".npz" to names without it, so write through an open file object.
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(
            fh,
            h=np.asarray(record.h, dtype=np.float32),
            v=np.asarray(record.v, dtype=np.float32),
            snapshot=np.asarray(snapshot, dtype=np.int32),
            t_s=np.asarray(record.t_s, dtype=np.float64),
            meta=np.array(json.dumps(meta)),
        )
    return path
