"""Load run-to-failure bearing records: the shared ``.npz`` layout, native PRONOSTIA (Nectoux et
al., IEEE PHM 2012) and native XJTU-SY (Wang, Lei, Li & Li, IEEE Trans. Reliab. 69(1), 2020).

::

    path or bearing id ──resolve_data_path──> path
    paths, ids, folders or globs ──bearing_targets──> [(bearing id, path), ...]   (several at once)
    path ──bearing_paths──> [(reader, bearing path), ...]   (a bearing, or a folder searched 3 deep)
             reader.header(): metadata only  ──> data_info rows (+ check_contents: every
                                                  snapshot file's header and shape, fast)
             reader.load():   + signals      ──> BearingRecord (h, v float32 in g)

Whatever a broken file raises (a truncated or empty .npz, a bad CRC, a short CSV) comes out as
one ``DataError`` naming the file and the fix; a broken file beside the bearing asked for does
not stop that bearing from loading.

The readers, one per file layout, are in ``probrul.data.layouts``.
"""

from __future__ import annotations

import glob
import os
import re
import struct
import zipfile
import zlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import numpy as np

import probrul
from probrul.bearings import BearingGeometry, fault_frequencies
from probrul.data.layouts import (
    BEARING_ID,
    DEFAULT_WINDOW,
    BearingReader,
    GenericLayout,
    GenericReader,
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
    layout: GenericLayout | None = None,
    geometry: BearingGeometry | None = None,
) -> BearingRecord:
    """Load one bearing: a ``.npz``, a PRONOSTIA ``BearingC_N`` folder or an XJTU-SY one.

    Args:
        path: the bearing's file or folder.
        rpm, load_n: override the operating condition told by the file or folder name.
        window: XJTU-SY only, samples kept from the start of each 32768-sample file.
        layout: read a user's own layout (``GenericReader``) instead of the built-in ones.
        geometry: the bearing's rig, replacing the one the data tells (required with ``layout``).

    Returns:
        The record; ``h``, ``v`` are (n_snapshots, n_samples) float32 in g.
    """
    path = Path(path)
    reader = _reader_for(path, _readers(layout, geometry))
    with readable(path):
        return reader.load(path, rpm=rpm, load_n=load_n, window=window, geometry=geometry)


def iter_bearings(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    layout: GenericLayout | None = None,
    geometry: BearingGeometry | None = None,
) -> Iterator[BearingRecord]:
    """Load the bearings under ``path`` one at a time (sorted by id), so only one is in memory."""
    for reader, p in bearing_paths(path, layout=layout, geometry=geometry):
        with readable(p):
            record = reader.load(p, rpm=rpm, load_n=load_n, window=window, geometry=geometry)
        yield record


def load_bearings(
    path: str | os.PathLike,
    *,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    layout: GenericLayout | None = None,
    geometry: BearingGeometry | None = None,
) -> list[BearingRecord]:
    """All bearings of ``path`` (one bearing, or a folder of them searched 3 levels deep), sorted by id."""
    return list(iter_bearings(path, rpm=rpm, load_n=load_n, window=window, layout=layout, geometry=geometry))


def bearing_paths(
    path: str | os.PathLike, *, layout: GenericLayout | None = None, geometry: BearingGeometry | None = None
) -> list[tuple[BearingReader, Path]]:
    """(reader, path) of each bearing at or under ``path``, sorted by bearing id then path; with
    ``layout``, only the bearings in that layout (a ``GenericReader`` with ``geometry`` as its rig).

    Raises DataError if ``path`` is missing or holds no bearing.
    """
    path = _existing(path)
    readers = _readers(layout, geometry)
    if path.is_file():
        return [(_reader_for(path, readers), path)]
    found = _discover(path, _DISCOVERY_DEPTH, readers)
    if not found and layout is not None:
        raise DataError(f"{path}: no bearing in the [data] layout within {_DISCOVERY_DEPTH} levels (no "
                        f"{'file' if layout.snapshots == 'long' else 'folder holding files'} named like "
                        f"{layout.pattern!r})")
    if not found:
        raise DataError(
            f"{path}: no bearing found (no .npz, acc_XXXXX.csv or <minute>.csv within {_DISCOVERY_DEPTH} levels)"
        )
    return sorted(found, key=lambda rp: (_natural_key(_bearing_id(*rp)), str(rp[1])))


def bearing_targets(
    specs: Sequence[str | os.PathLike | None], *, layout: GenericLayout | None = None,
    geometry: BearingGeometry | None = None,
) -> list[tuple[str, Path]]:
    """(id, path) of every bearing that ``specs`` name, in their order and without repeats: each
    spec a bearing, a folder of bearings, a bearing id of the data root, a glob pattern
    (``data/femto/Bearing1_*.npz``) or None (the data root, :func:`resolve_data_path`).

    Raises:
        DataError: a spec names nothing, or two bearings have one id (their outputs would collide).
    """
    found: dict[Path, str] = {}
    for spec in specs or [None]:
        matches = [spec]
        if spec is not None and any(ch in str(spec) for ch in "*?["):
            matches = sorted(glob.glob(str(spec)))
            if not matches:
                raise DataError(f"{spec}: no file or folder matches the pattern; check it (`probrul data info` "
                                "lists the bearings of a folder)")
        for match in matches:
            for reader, p in bearing_paths(resolve_data_path(match), layout=layout, geometry=geometry):
                found.setdefault(p, _bearing_id(reader, p))
    paths: dict[str, list[Path]] = {}
    for p, name in found.items():
        paths.setdefault(name, []).append(p)
    for name, where in paths.items():
        if len(where) > 1:
            raise DataError(f"bearing {name} is named twice ({', '.join(map(str, where))}); their outputs would "
                            "collide: calibrate them in separate runs, each with its own --out")
    return [(name, p) for p, name in found.items()]


def find_bearing(root: str | os.PathLike, bearing: str) -> Path:
    """The path of the bearing with id ``bearing`` (e.g. "Bearing1_1") under ``root``."""
    root = Path(root)
    matches = [p for reader, p in bearing_paths(root) if _bearing_id(reader, p) == bearing]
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
        if _bearing_id(reader, p) == bearing and _header(reader, p).dataset == DATASET_NAMES[dataset]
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
    check: bool = True,
    layout: GenericLayout | None = None,
    geometry: BearingGeometry | None = None,
) -> list[dict]:
    """One flat, JSON-able row per bearing: bearing, dataset, rpm, load_n, snapshots, life_min, fs_hz,
    and the fault frequencies (Hz) at its rpm: ftf_hz, bpfo_hz, bpfi_hz, bsf_hz, of ``geometry``
    if given, else of the bearing's own. ``layout``, ``geometry``: as for :func:`load_bearing`.

    Reads metadata and, with ``check`` (the default), checks that every snapshot file parses
    (:func:`check_contents`: a .npz's CRCs and array shapes, each CSV's first and last rows),
    without loading the signals, so it stays quick on a 3 GB CSV tree. ``window`` does not
    change any of these columns; it is accepted so all data commands share one signature.

    Raises:
        DataError: a bearing's metadata or a snapshot file does not parse (naming the file).
    """
    rows = []
    for reader, p in bearing_paths(path, layout=layout, geometry=geometry):
        head = _header(reader, p, rpm=rpm, load_n=load_n)
        if check:
            check_contents(reader, p, head)
        ff = fault_frequencies(geometry or head.geometry, head.rpm)
        rows.append(
            {
                "bearing": head.bearing,
                "dataset": head.dataset,
                "rpm": head.rpm,
                "load_n": head.load_n,
                "snapshots": head.n_snapshots,
                "life_min": head.life_min,
                "fs_hz": head.fs_hz,
                "ftf_hz": ff.ftf,
                "bpfo_hz": ff.bpfo,
                "bpfi_hz": ff.bpfi,
                "bsf_hz": ff.bsf,
            }
        )
    return rows


# What reading a broken file raises below DataError: a truncated or empty zip (BadZipFile,
# EOFError), a bad CRC (BadZipFile), a corrupt deflate stream (zlib.error), a short read.
_UNREADABLE = (zipfile.BadZipFile, EOFError, zlib.error, struct.error, OSError, ValueError, KeyError)


@contextmanager
def readable(path: str | os.PathLike) -> Iterator[None]:
    """Turn whatever reading ``path`` raises into one ``DataError`` naming it and the fix."""
    path = Path(path)
    if path.suffix == ".npz" and path.is_file() and not zipfile.is_zipfile(path):  # cheap: the zip's end record
        raise DataError(unreadable_message(path, zipfile.BadZipFile("not a zip archive")))
    try:
        yield
    except _UNREADABLE as exc:
        raise DataError(unreadable_message(path, exc)) from None


def unreadable_message(path: Path, exc: BaseException) -> str:
    """``<path>: not a readable .npz (<why>) ...; <fix>`` for a file that fails to read."""
    why = str(exc) or type(exc).__name__
    if isinstance(exc, EOFError) or (path.is_file() and path.stat().st_size == 0):
        why = "the file is empty" if path.is_file() and path.stat().st_size == 0 else f"it ends early ({why})"
    kind = "a readable .npz" if path.suffix == ".npz" else "readable"
    return (f"{path}: not {kind} ({why}): truncated or corrupt; copy it again or rerun the command that "
            "wrote it (or move it out of the data folder)")


def _bearing_id(reader: BearingReader, path: Path) -> str:
    """The reader's id of ``path``; for a file it cannot read, the name on disk (its stem), so
    one broken file neither hides nor breaks the other bearings of a folder."""
    try:
        return reader.bearing_id(path)
    except (DataError, *_UNREADABLE):
        return path.stem if path.is_file() else path.name


def _header(reader: BearingReader, path: Path, **kwargs):
    with readable(path):
        return reader.header(path, **kwargs)


def check_contents(reader: BearingReader, path: str | os.PathLike, head=None) -> None:
    """Check that every snapshot file of the bearing at ``path`` parses, without loading signals.

    - ``.npz``: every member's CRC (a pass over the compressed bytes, about 0.1 s per 25 MB) and
      the headers of ``h`` and ``v``: 2-d, equal shapes, one row per ``t_s`` entry.
    - CSV folders: each file is non-empty and its first and last rows parse with the layout's
      columns; the first file is parsed whole (its row count). A file cut at a row boundary in
      the middle passes here and fails on load.
    - Another reader: its own ``check_contents(path, head)`` method if it has one, else nothing.

    Raises:
        DataError: the first bad file, how many are bad, and the fix.
    """
    path = Path(path)
    head = head if head is not None else _header(reader, path)
    if isinstance(reader, NpzReader):
        _check_npz(path, head.n_snapshots)
    elif isinstance(reader, (PronostiaReader, XjtuReader)):
        _check_csv_folder(reader, path)
    elif hasattr(reader, "check_contents"):
        with readable(path):
            reader.check_contents(path, head)


def _check_npz(path: Path, n_snapshots: int) -> None:
    with readable(path), zipfile.ZipFile(path) as z:
        bad = z.testzip()
        if bad is not None:
            raise zipfile.BadZipFile(f"bad CRC-32 for {bad}")
        shapes = {}
        for name in ("h", "v"):
            with z.open(f"{name}.npy") as f:
                version = np.lib.format.read_magic(f)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                shapes[name] = read(f)[0]
    h, v = shapes["h"], shapes["v"]
    if len(h) != 2 or h != v or h[0] != n_snapshots:
        raise DataError(f"{path}: h {h} and v {v} must both be (n_snapshots={n_snapshots}, n_samples) "
                        "(see record.write_npz); rewrite the file")


_CSV_COLUMNS = {PronostiaReader: 6, XjtuReader: 2}
_PEEK = 4096  # bytes read at each end of a CSV snapshot


def _check_csv_folder(reader, path: Path) -> None:
    files = sorted(
        (int(m.group(1)), p) for p in path.iterdir() if p.is_file() and (m := reader.file_pattern.match(p.name))
    )
    columns = _CSV_COLUMNS[type(reader)] if type(reader) in _CSV_COLUMNS else None
    header = getattr(reader, "header_line", None)
    bad = [(p, why) for _, p in files if (why := _csv_problem(p, columns, header))]
    if not bad and files:
        try:
            with readable(files[0][1]):
                reader._read_file(files[0][1], DEFAULT_WINDOW)
        except DataError as exc:
            raise DataError(f"{exc}; copy the file again or remove it") from None
    if bad:
        first, why = bad[0]
        more = f"; {len(bad)} of {len(files)} snapshot files in {path} are bad" if len(bad) > 1 else ""
        raise DataError(f"{first}: {why}{more}; copy them again, or remove the bad ones")


def _csv_problem(path: Path, columns: int | None, header: str | None) -> str | None:
    """Why the CSV snapshot at ``path`` cannot be right (empty, binary, no header, a first or last
    row that does not parse or has the wrong columns), judged from its first and last bytes;
    None if it looks fine."""
    try:
        size = path.stat().st_size
        if size == 0:
            return "empty (0 bytes)"
        with open(path, "rb") as f:
            start = f.read(_PEEK)
            f.seek(max(0, size - _PEEK))
            end = f.read(_PEEK)
    except OSError as exc:
        return f"cannot read it ({exc.strerror or exc})"
    if b"\0" in start or b"\0" in end:
        return "binary, not a CSV"
    # errors="replace": the seek may cut a multi-byte character; the numbers are ASCII
    lines = start.decode("utf-8-sig", errors="replace").splitlines()
    tail = end.decode("utf-8", errors="replace").splitlines()
    if header is not None:
        if not lines or lines[0].strip() != header:
            return f"header {lines[0][:60]!r}, expected {header!r}" if lines else "no header"
        lines = lines[1:]
        if size <= _PEEK:
            tail = lines
    first = next((line for line in lines if line.strip()), None)
    last = next((line for line in reversed(tail) if line.strip()), None)
    if first is None or last is None:
        return "no data rows"
    for which, row in (("first", first), ("last", last)):
        cells = row.replace(";", ",").split(",")
        try:
            [float(c) for c in cells]
        except ValueError:
            return f"the {which} row {row.strip()[:60]!r} does not parse as numbers"
        if columns is not None and len(cells) != columns:
            return f"the {which} row has {len(cells)} columns, expected {columns} (truncated?)"
    return None


def _existing(path: str | os.PathLike) -> Path:
    path = Path(path)
    if not path.exists():
        raise DataError(
            f"{path}: no such file or folder; pass a .npz, a bearing folder or a folder of bearings "
            "(default: $PROBRUL_DATA, else ../shared/data beside the repository)"
        )
    return path


def _readers(layout: GenericLayout | None, geometry: BearingGeometry | None) -> tuple[BearingReader, ...]:
    """The built-in readers, or with ``layout`` only the reader of that layout."""
    return _READERS if layout is None else (GenericReader(layout, geometry),)


def _reader_for(path: Path, readers: tuple[BearingReader, ...] = _READERS) -> BearingReader:
    path = _existing(path)
    for reader in readers:
        if reader.claims(path):
            return reader
    if readers is not _READERS:
        layout = readers[0].layout
        raise DataError(f"{path}: not a bearing in the [data] layout (snapshots = {layout.snapshots!r}: "
                        f"{'a file' if layout.snapshots == 'long' else 'a folder of files'} named like {layout.pattern!r})")
    if path.is_dir():
        raise DataError(
            f"{path}: no snapshots in this folder (no acc_XXXXX.csv for PRONOSTIA, no <minute>.csv for "
            "XJTU-SY); for a folder of bearings use load_bearings"
        )
    raise DataError(
        f"{path}: not a bearing file; expected a .npz in the shared layout (for one CSV snapshot, pass its folder)"
    )


def _discover(path: Path, depth: int, readers: tuple[BearingReader, ...] = _READERS) -> list[tuple[BearingReader, Path]]:
    for reader in readers:
        if reader.claims(path):
            return [(reader, path)]
    if depth == 0 or not path.is_dir():
        return []
    children = sorted(p for p in path.iterdir() if not p.name.startswith("."))
    return [found for child in children for found in _discover(child, depth - 1, readers)]


def _natural_key(name: str) -> tuple:
    """"Bearing1_10" after "Bearing1_9": digit runs compare as numbers."""
    return tuple(int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name))
