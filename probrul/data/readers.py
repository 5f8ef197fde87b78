"""Load run-to-failure bearing records: the shared ``.npz`` layout, native PRONOSTIA (Nectoux et
al., IEEE PHM 2012) and native XJTU-SY (Wang, Lei, Li & Li, IEEE Trans. Reliab. 69(1), 2020).

::

    path or bearing id ──resolve_data_path──> path
    path ──bearing_paths──> [(reader, bearing path), ...]   (a bearing, or a folder searched 3 deep)
             reader.header(): metadata only  ──> data_info rows
             reader.load():   + signals      ──> BearingRecord (h, v float32 in g)

The readers, one per file layout, are in ``probrul.data.layouts``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator
from pathlib import Path

import probrul
from probrul.data.layouts import (
    BEARING_ID,
    DEFAULT_WINDOW,
    BearingReader,
    NpzReader,
    PronostiaReader,
    XjtuReader,
)
from probrul.data.record import BearingRecord
from probrul.errors import DataError

_DISCOVERY_DEPTH = 3  # root / Learning_set / Bearing1_1, or root / 35Hz12kN / Bearing1_1

_READERS: tuple[BearingReader, ...] = (NpzReader(), PronostiaReader(), XjtuReader())

# Where each dataset lies under a data root, and the record.dataset its bearings must carry; the
# two name bearings alike (Bearing1_1), so a bearing is looked up only in its dataset's folders.
DATASET_FOLDERS: dict[str, tuple[str, ...]] = {"pronostia": ("femto", "pronostia"), "xjtu": ("xjtu",)}
DATASET_NAMES: dict[str, str] = {"pronostia": "PRONOSTIA", "xjtu": "XJTU-SY"}


def resolve_data_path(path: str | os.PathLike | None = None) -> Path:
    """Where to read data from: ``path`` if given, else ``$PROBRUL_DATA``, else ``../shared/data``
    beside the repository root (``<repo>/../shared/data``).

    A bare bearing id such as ``"Bearing1_1"`` that is not a path on disk is looked up in the
    default data root (``find_bearing``). Existence is checked by the readers, not here.
    """
    if path is not None and str(path) != "":
        explicit = Path(path)
        if not explicit.exists() and BEARING_ID.match(str(path)):
            return find_bearing(resolve_data_path(None), str(path))
        return explicit
    env = os.environ.get("PROBRUL_DATA")
    if env:
        return Path(env)
    # probrul/__init__.py -> parents[0] probrul/, parents[1] the repository root, parents[2] beside it
    return Path(probrul.__file__).resolve().parents[2] / "shared" / "data"


def load_bearing(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
) -> BearingRecord:
    """Load one bearing: a ``.npz``, a PRONOSTIA ``BearingC_N`` folder or an XJTU-SY one.

    Args:
        path: the bearing's file or folder.
        rpm, load_n: override the operating condition told by the file or folder name.
        window: XJTU-SY only, samples kept from the start of each 32768-sample file.

    Returns:
        The record; ``h``, ``v`` are (n_snapshots, n_samples) float32 in g.
    """
    path = Path(path)
    return _reader_for(path).load(path, rpm=rpm, load_n=load_n, window=window)


def iter_bearings(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
) -> Iterator[BearingRecord]:
    """Load the bearings under ``path`` one at a time (sorted by id), so only one is in memory."""
    for reader, p in bearing_paths(path):
        yield reader.load(p, rpm=rpm, load_n=load_n, window=window)


def load_bearings(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
) -> list[BearingRecord]:
    """All bearings of ``path`` (one bearing, or a folder of them searched 3 levels deep), sorted by id."""
    return list(iter_bearings(path, rpm=rpm, load_n=load_n, window=window))


def bearing_paths(path: str | os.PathLike) -> list[tuple[BearingReader, Path]]:
    """(reader, path) of each bearing at or under ``path``, sorted by bearing id then path.

    Raises DataError if ``path`` is missing or holds no bearing.
    """
    path = _existing(path)
    if path.is_file():
        return [(_reader_for(path), path)]
    found = _discover(path, _DISCOVERY_DEPTH)
    if not found:
        raise DataError(
            f"{path}: no bearing found (no .npz, acc_XXXXX.csv or <minute>.csv within {_DISCOVERY_DEPTH} levels)"
        )
    return sorted(found, key=lambda rp: (_natural_key(rp[0].bearing_id(rp[1])), str(rp[1])))


def find_bearing(root: str | os.PathLike, bearing: str) -> Path:
    """The path of the bearing with id ``bearing`` (e.g. "Bearing1_1") under ``root``."""
    root = Path(root)
    matches = [p for reader, p in bearing_paths(root) if reader.bearing_id(p) == bearing]
    if not matches:
        raise DataError(f"{root}: no bearing {bearing!r} in it; `probrul data info {root}` lists them")
    if len(matches) > 1:
        raise DataError(f"{root}: bearing {bearing!r} is ambiguous ({', '.join(map(str, matches))}); pass its path")
    return matches[0]


def locate_bearing(root: str | os.PathLike, dataset: str, bearing: str) -> Path | None:
    """The path of ``bearing`` of ``dataset`` ("pronostia" or "xjtu") under ``root``, or None.

    Searches ``root/femto`` and ``root/pronostia`` for PRONOSTIA, ``root/xjtu`` for XJTU-SY (each
    3 levels deep, so ``root/xjtu/XJTU-SY_Bearing_Datasets/35Hz12kN/Bearing1_1`` is found), and
    keeps only bearings whose record names that dataset. Raises DataError if it is ambiguous.
    """
    if dataset not in DATASET_FOLDERS:
        raise DataError(f"unknown dataset {dataset!r}; choose one of {', '.join(DATASET_FOLDERS)}")
    matches = [
        p
        for folder in DATASET_FOLDERS[dataset]
        if (Path(root) / folder).is_dir()
        for reader, p in _discover(Path(root) / folder, _DISCOVERY_DEPTH)
        if reader.bearing_id(p) == bearing and reader.header(p).dataset == DATASET_NAMES[dataset]
    ]
    if len(matches) > 1:
        raise DataError(f"{root}: {dataset} bearing {bearing!r} is ambiguous ({', '.join(map(str, matches))})")
    return matches[0] if matches else None


def data_info(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
) -> list[dict]:
    """One flat, JSON-able row per bearing: bearing, dataset, rpm, load_n, snapshots, life_min, fs_hz.

    Reads metadata and file names only, not the signals, so it is quick on a 3 GB CSV tree.
    ``window`` does not change any of these columns; it is accepted so all data commands share
    one signature.
    """
    rows = []
    for reader, p in bearing_paths(path):
        head = reader.header(p, rpm=rpm, load_n=load_n)
        rows.append(
            {
                "bearing": head.bearing,
                "dataset": head.dataset,
                "rpm": head.rpm,
                "load_n": head.load_n,
                "snapshots": head.n_snapshots,
                "life_min": head.life_min,
                "fs_hz": head.fs_hz,
            }
        )
    return rows


def _existing(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise DataError(
            f"{path}: no such file or folder; pass a .npz, a bearing folder or a folder of bearings "
            "(default: $PROBRUL_DATA, else ../shared/data beside the repository)"
        )
    return path


def _reader_for(path: Path) -> BearingReader:
    path = _existing(path)
    for reader in _READERS:
        if reader.claims(path):
            return reader
    if path.is_dir():
        raise DataError(
            f"{path}: no snapshots in this folder (no acc_XXXXX.csv for PRONOSTIA, no <minute>.csv for "
            "XJTU-SY); for a folder of bearings use load_bearings"
        )
    raise DataError(
        f"{path}: not a bearing file; expected a .npz in the shared layout (for one CSV snapshot, pass its folder)"
    )


def _discover(path: Path, depth: int) -> list[tuple[BearingReader, Path]]:
    for reader in _READERS:
        if reader.claims(path):
            return [(reader, path)]
    if depth == 0 or not path.is_dir():
        return []
    children = sorted(p for p in path.iterdir() if not p.name.startswith("."))
    return [found for child in children for found in _discover(child, depth - 1)]


def _natural_key(name: str) -> tuple:
    """"Bearing1_10" after "Bearing1_9": digit runs compare as numbers."""
    return tuple(int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name))
