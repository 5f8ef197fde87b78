"""File layouts of one bearing, one reader class each, behind ``BearingReader``.

- ``NpzReader``: the shared ``.npz`` layout, ``h``, ``v`` (n, m) in g, ``t_s`` (n,) in s,
  ``meta`` JSON (``shared/data/femto/*.npz``, ``record.write_npz``).
- ``PronostiaReader``: native PRONOSTIA ``BearingC_N/acc_XXXXX.csv``: no header; columns hour,
  minute, second, microsecond, h_acc, v_acc; 2560 rows; ',' or ';' separated; one file every 10 s;
  ``temp_*.csv`` ignored.
- ``XjtuReader``: native XJTU-SY ``<35Hz12kN|37.5Hz11kN|40Hz10kN>/BearingC_N/<minute>.csv``:
  header ``Horizontal_vibration_signals,Vertical_vibration_signals``; 32768 rows at 25.6 kHz;
  one file a minute; the first ``window`` samples are kept.

- ``GenericReader``: a user's own layout, described by a ``GenericLayout`` (the [data] table of
  docs/tasks.md): a folder of CSV or Parquet files, one snapshot per file, or one long file cut
  into snapshots; named columns; snapshot times from a column, from the file names or a fixed
  interval. It is never guessed: a command reads with it only when given a layout.

The user-facing functions (``load_bearing``, ``data_info``, ...) are in ``probrul.data.readers``.
Readers only read: they never write a cache, so no half-written file can be trusted by mistake.
"""

from __future__ import annotations

import datetime
import fnmatch
import json
import math
import re
import warnings
from abc import ABC, abstractmethod
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from probrul.bearings import BEARINGS, BearingGeometry, geometry_from_dict, get_bearing
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError, DataError

DEFAULT_WINDOW = 2560  # samples kept per XJTU-SY file: the paper's 0.1 s, like PRONOSTIA
BEARING_ID = re.compile(r"^Bearing(\d+)_(\d+)$")
_PROGRESS_MIN_FILES = 100


class BearingReader(ABC):
    """One on-disk layout of one bearing -> ``BearingRecord``.

    A subclass says which paths it reads (``claims``), builds the record's metadata without
    reading signals (``header``: ``h`` and ``v`` of shape (n_snapshots, 0), cheap) and reads the
    signals (``signals``). ``load`` joins the two and checks shapes.

    Example, a reader for a folder holding ``h.npy`` and ``v.npy``:

    >>> import tempfile
    >>> class NpyReader(BearingReader):
    ...     def claims(self, path):
    ...         return (path / "h.npy").is_file()
    ...     def header(self, path, *, rpm=None, load_n=None):
    ...         n = np.load(path / "h.npy", mmap_mode="r").shape[0]
    ...         return make_header("simulated", path.name, rpm or 1800.0, load_n or 4000.0,
    ...                            25600.0, 10.0 * np.arange(n), "femto", {})
    ...     def signals(self, path, head, window):
    ...         return np.load(path / "h.npy"), np.load(path / "v.npy")
    >>> folder = Path(tempfile.mkdtemp())
    >>> np.save(folder / "h.npy", np.zeros((3, 4))); np.save(folder / "v.npy", np.ones((3, 4)))
    >>> record = NpyReader().load(folder)
    >>> record.h.shape, record.h.dtype.name, record.life_min
    ((3, 4), 'float32', 0.5)
    """

    @abstractmethod
    def claims(self, path: Path) -> bool:
        """True if ``path`` is one bearing in this layout (a cheap look at names only)."""

    def bearing_id(self, path: Path) -> str:
        """The bearing's id without reading signals; by default the file or folder name."""
        return path.name

    @abstractmethod
    def header(self, path: Path, *, rpm: float | None = None, load_n: float | None = None) -> BearingRecord:
        """The bearing's record with empty signals (n_snapshots, 0); raises DataError."""

    @abstractmethod
    def signals(self, path: Path, head: BearingRecord, window: int) -> tuple[np.ndarray, np.ndarray]:
        """(h, v), each (n_snapshots, n_samples), in g; raises DataError naming the bad file."""

    def load(
        self, path: Path, *, rpm: float | None = None, load_n: float | None = None, window: int = DEFAULT_WINDOW,
        geometry: BearingGeometry | None = None,
    ) -> BearingRecord:
        """The record at ``path``; ``geometry`` (a user's rig) replaces the one the layout tells."""
        head = self.header(path, rpm=rpm, load_n=load_n)
        if geometry is not None:
            head = replace(head, geometry=geometry)
        h, v = self.signals(path, head, window)
        h = np.asarray(h, dtype=np.float32)
        v = np.asarray(v, dtype=np.float32)
        if h.ndim != 2 or h.shape != v.shape or h.shape[0] != head.n_snapshots:
            raise DataError(
                f"{path}: h {h.shape} and v {v.shape} must both be (n_snapshots={head.n_snapshots}, n_samples)"
            )
        _check_finite(h, f"{path}: h")
        _check_finite(v, f"{path}: v")
        return replace(head, h=h, v=v)


def make_header(
    dataset: str,
    bearing: str,
    rpm: float,
    load_n: float,
    fs_hz: float,
    t_s: np.ndarray,
    bearing_type: str | BearingGeometry,
    meta: dict,
) -> BearingRecord:
    """A ``BearingRecord`` without signals: ``h``, ``v`` of shape (len(t_s), 0).

    ``t_s`` (n,) is shifted to start at 0 s; ``bearing_type`` is a ``probrul.bearings`` key or
    the geometry itself (a user's rig).
    """
    t_s = np.asarray(t_s, dtype=np.float64)
    empty = np.empty((t_s.shape[0], 0), dtype=np.float32)
    return BearingRecord(
        dataset=dataset,
        bearing=bearing,
        rpm=float(rpm),
        load_n=float(load_n),
        fs_hz=float(fs_hz),
        t_s=t_s - t_s[0] if t_s.size else t_s,
        h=empty,
        v=empty,
        geometry=bearing_type if isinstance(bearing_type, BearingGeometry) else get_bearing(bearing_type),
        meta=meta,
    )


# --------------------------------------------------------------------------- shared .npz layout


class NpzReader(BearingReader):
    """The shared ``.npz`` layout: ``shared/data/femto/*.npz`` and ``record.write_npz`` output.

    The geometry comes from meta ``geometry`` (every ``BearingGeometry`` field in SI: a rig that
    is not catalogued, as ``probrul simulate --bearing rig.toml`` writes), else from meta
    ``bearing_type`` ("femto" or "xjtu"), else from the dataset (PRONOSTIA -> femto, XJTU-SY ->
    xjtu). The stored float16 of the shared files becomes float32.
    """

    _DEFAULT_TYPE = {"PRONOSTIA": "femto", "XJTU-SY": "xjtu"}

    def claims(self, path: Path) -> bool:
        return path.suffix == ".npz" and path.is_file()

    def bearing_id(self, path: Path) -> str:
        return str(_npz_meta(path)[0].get("bearing", path.stem))

    def header(self, path: Path, *, rpm: float | None = None, load_n: float | None = None) -> BearingRecord:
        meta, t_s = _npz_meta(path)
        dataset = _canonical_dataset(str(meta.get("dataset", "")))
        bearing_type = meta.get("bearing_type", self._DEFAULT_TYPE.get(dataset))
        if isinstance(meta.get("geometry"), dict):
            try:
                bearing_type = geometry_from_dict(meta["geometry"], "meta 'geometry'")
            except ConfigError as exc:
                raise DataError(f"{path}: {exc}") from None
        elif bearing_type is None:
            raise DataError(
                f"{path}: cannot tell the bearing geometry of dataset {meta.get('dataset')!r}; "
                "add meta 'bearing_type' = 'femto' or 'xjtu'"
            )
        elif bearing_type not in BEARINGS:
            raise DataError(f"{path}: meta 'bearing_type' is {bearing_type!r}; choose one of {', '.join(sorted(BEARINGS))}")
        if t_s.ndim != 1 or t_s.size == 0 or not np.all(np.isfinite(t_s)) or np.any(np.diff(t_s) <= 0):
            raise DataError(f"{path}: t_s must be a non-empty, finite, strictly increasing (n,) array")
        return make_header(
            dataset,
            str(meta.get("bearing", path.stem)),
            _condition_value(rpm, meta.get("rpm"), "rpm", path),
            _condition_value(load_n, meta.get("load_N"), "load_N", path),
            _condition_value(None, meta.get("fs_hz"), "fs_hz", path),
            t_s,
            bearing_type,
            {**meta, "source": str(path)},
        )

    def signals(self, path: Path, head: BearingRecord, window: int) -> tuple[np.ndarray, np.ndarray]:
        with _open_npz(path) as z:
            return np.asarray(z["h"], dtype=np.float32), np.asarray(z["v"], dtype=np.float32)


def _open_npz(path: Path):
    try:
        return np.load(path, allow_pickle=False)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: not a readable .npz ({exc})") from None


def _npz_meta(path: Path) -> tuple[dict, np.ndarray]:
    """(meta dict, t_s (n,)) of a shared-layout .npz, without reading h and v."""
    with _open_npz(path) as z:
        missing = sorted({"h", "v", "t_s", "meta"} - set(z.files))
        if missing:
            raise DataError(f"{path}: missing arrays {missing}; expected h, v, t_s and meta (see record.write_npz)")
        try:
            meta = json.loads(str(z["meta"]))
            t_s = np.asarray(z["t_s"], dtype=np.float64)
        except (ValueError, TypeError) as exc:
            raise DataError(f"{path}: unreadable meta or t_s ({exc})") from None
    if not isinstance(meta, dict):
        raise DataError(f"{path}: meta must be a JSON object, was {type(meta).__name__}")
    return meta, t_s


def _canonical_dataset(name: str) -> str:
    """"PRONOSTIA (FEMTO-ST, ...)" -> "PRONOSTIA", "XJTU-SY ..." -> "XJTU-SY"; others unchanged."""
    upper = name.upper()
    if upper.startswith(("PRONOSTIA", "FEMTO")):
        return "PRONOSTIA"
    if upper.startswith("XJTU"):
        return "XJTU-SY"
    return name


# --------------------------------------------------------------------------- native CSV folders


class _CsvFolderReader(BearingReader):
    """A folder of one CSV per snapshot, ordered by the number in the file name.

    Subclasses give the file-name pattern, snapshot interval, dataset, geometry, how to read the
    operating condition from the path, and how to parse one file.
    """

    dataset: str
    bearing_type: str
    fs_hz: float
    interval_s: float
    file_pattern: re.Pattern

    def claims(self, path: Path) -> bool:
        return path.is_dir() and any(self.file_pattern.match(p.name) for p in path.iterdir())

    def _files(self, path: Path) -> tuple[list[Path], np.ndarray]:
        numbered = sorted(
            (int(m.group(1)), p) for p in path.iterdir() if p.is_file() and (m := self.file_pattern.match(p.name))
        )
        if not numbered:
            raise DataError(f"{path}: no snapshots (no file named like {self.file_pattern.pattern})")
        numbers = np.array([n for n, _ in numbered], dtype=np.int64)
        return [p for _, p in numbered], numbers

    @abstractmethod
    def _condition(self, path: Path) -> tuple[float, float, int | str] | None:
        """(rpm, load N, label) told by the path's name, or None if the name does not tell."""

    @abstractmethod
    def _read_file(self, path: Path, window: int) -> tuple[np.ndarray, np.ndarray]:
        """(h, v) of one snapshot file, each (n_samples,), in g."""

    def header(self, path: Path, *, rpm: float | None = None, load_n: float | None = None) -> BearingRecord:
        _, numbers = self._files(path)
        told = self._condition(path)
        if told is None and (rpm is None or load_n is None):
            raise DataError(f"{path}: the folder names do not tell the operating condition; pass rpm and load_n")
        rpm_told, load_told, label = told if told is not None else (None, None, None)
        meta = {
            "source": str(path),
            "condition": label,
            "first_snapshot": int(numbers[0]),
            "snapshot_interval_s": self.interval_s,
        }
        t_s = (numbers - numbers[0]) * self.interval_s
        return make_header(
            self.dataset,
            path.name,
            _condition_value(rpm, rpm_told, "rpm", path),
            _condition_value(load_n, load_told, "load_n", path),
            self.fs_hz,
            t_s,
            self.bearing_type,
            meta,
        )

    def signals(self, path: Path, head: BearingRecord, window: int) -> tuple[np.ndarray, np.ndarray]:
        files, _ = self._files(path)
        h = v = None
        progress = tqdm(
            files, desc=f"reading {path.name}", unit="file", leave=False,
            disable=None if len(files) >= _PROGRESS_MIN_FILES else True,  # None: only on a terminal
        )
        for i, file in enumerate(progress):
            try:
                hi, vi = self._read_file(file, window)
            except (OSError, UnicodeDecodeError) as exc:  # unreadable or binary, not a CSV
                raise DataError(f"{file}: cannot read it as text ({exc})") from None
            if h is None:  # preallocate once the first file tells the snapshot length
                h = np.empty((len(files), hi.size), dtype=np.float32)
                v = np.empty_like(h)
            h[i], v[i] = hi, vi
            _check_finite(h[i], f"{file}: h_acc")
            _check_finite(v[i], f"{file}: v_acc")
        return h, v


class PronostiaReader(_CsvFolderReader):
    """Native PRONOSTIA ``BearingC_N/acc_XXXXX.csv``; condition C from the folder name."""

    dataset = "PRONOSTIA"
    bearing_type = "femto"
    fs_hz = 25600.0
    interval_s = 10.0
    file_pattern = re.compile(r"^acc_(\d+)\.csv$")
    rows = 2560
    # Operating conditions of the challenge (shared/phm2012-protocol.md): C -> (rpm, load N).
    conditions = {1: (1800.0, 4000.0), 2: (1650.0, 4200.0), 3: (1500.0, 5000.0)}

    def _condition(self, path: Path) -> tuple[float, float, int | str] | None:
        m = BEARING_ID.match(path.name)
        if m is None or int(m.group(1)) not in self.conditions:
            return None
        rpm, load = self.conditions[int(m.group(1))]
        return rpm, load, int(m.group(1))

    def _read_file(self, path: Path, window: int) -> tuple[np.ndarray, np.ndarray]:
        with open(path) as f:
            # Full_Test_Set/Bearing1_4 uses ';', every other folder ','.
            delimiter = ";" if ";" in f.readline() else ","
            f.seek(0)
            table = _loadtxt(f, path, delimiter)
        if table.shape != (self.rows, 6):
            raise DataError(
                f"{path}: {table.shape[0]} rows x {table.shape[1]} columns, expected {self.rows} x 6 "
                "(hour, minute, second, microsecond, h_acc, v_acc)"
            )
        return table[:, 4], table[:, 5]


class XjtuReader(_CsvFolderReader):
    """Native XJTU-SY ``<35Hz12kN|37.5Hz11kN|40Hz10kN>/BearingC_N/<minute>.csv``.

    The condition comes from the parent folder name: ``<f>Hz<F>kN`` -> rpm = 60 f, load = 1000 F.
    """

    dataset = "XJTU-SY"
    bearing_type = "xjtu"
    fs_hz = 25600.0
    interval_s = 60.0
    file_pattern = re.compile(r"^(\d+)\.csv$")
    rows = 32768
    header_line = "Horizontal_vibration_signals,Vertical_vibration_signals"
    _condition_name = re.compile(r"^(\d+(?:\.\d+)?)Hz(\d+(?:\.\d+)?)kN$")

    def _condition(self, path: Path) -> tuple[float, float, int | str] | None:
        m = self._condition_name.match(path.parent.name)
        if m is None:
            return None
        return 60.0 * float(m.group(1)), 1000.0 * float(m.group(2)), path.parent.name

    def signals(self, path: Path, head: BearingRecord, window: int) -> tuple[np.ndarray, np.ndarray]:
        if not (isinstance(window, (int, np.integer)) and 1 <= window <= self.rows):
            raise ConfigError(f"window must be an integer in 1..{self.rows} samples, was {window!r}")
        return super().signals(path, head, window)

    def _read_file(self, path: Path, window: int) -> tuple[np.ndarray, np.ndarray]:
        with open(path, encoding="utf-8-sig") as f:
            first = f.readline().strip()
            if first != self.header_line:
                raise DataError(f"{path}: header {first[:80]!r}, expected {self.header_line!r}")
            table = _loadtxt(f, path, ",")
        if table.shape != (self.rows, 2):
            raise DataError(
                f"{path}: {table.shape[0]} rows x {table.shape[1]} columns, expected {self.rows} x 2 "
                "(horizontal, vertical)"
            )
        return table[:window, 0], table[:window, 1]


def _loadtxt(f, path: Path, delimiter: str) -> np.ndarray:
    """A numeric table (rows, cols); numpy's C parser reads a 2560 x 6 file in about 1 ms."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # an empty file: reported below as 0 rows
            return np.loadtxt(f, delimiter=delimiter, dtype=np.float64, ndmin=2)
    except ValueError as exc:
        # numpy's advice after ';' (use `usecols`) would hide a broken file
        raise DataError(f"{path}: {str(exc).split(';')[0].rstrip('.')}") from None


def _condition_value(override: float | None, told, name: str, path: Path) -> float:
    """The override if given, else the value the data told; each must be a positive number."""
    value = override if override is not None else told
    if value is None:
        raise DataError(f"{path}: no {name} in the data; pass it explicitly")
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise DataError(f"{path}: {name} must be a number, was {value!r}") from None
    if not (np.isfinite(value) and value > 0):
        raise (ConfigError if override is not None else DataError)(
            f"{path}: {name} must be a positive number, was {value!r}"
        )
    return value


def _check_finite(x: np.ndarray, where: str) -> None:
    bad = ~np.isfinite(x)
    if bad.any():
        index = np.unravel_index(int(np.argmax(bad)), x.shape)
        raise DataError(f"{where} holds NaN or inf (first at index {tuple(int(i) for i in index)})")


# --------------------------------------------------------------------------- a user's own layout

#: [data] unit -> factor to g
UNITS = {"g": 1.0, "mg": 1e-3, "m/s2": 1.0 / 9.80665}
SNAPSHOT_MODES = ("per_file", "long")
FORMATS = ("csv", "parquet")


@dataclass(frozen=True)
class GenericLayout:
    """How a user's files hold one bearing: the [data] table of a task or layout file (docs/tasks.md).

    A bearing is a folder of files matching ``files`` (``snapshots = "per_file"``: one snapshot per
    file), or one file matching ``files`` (``snapshots = "long"``: consecutive runs of
    ``snapshot_samples`` rows are the snapshots). A folder of such bearings is searched like any
    other data root.

    Attributes:
        fs_hz: sampling rate (Hz).
        h_column, v_column: the columns of the horizontal and vertical acceleration.
        files: glob of the data files' names (default ``*.csv``, or ``*.parquet`` for that format).
        format: "csv" or "parquet"; default from the files' suffix.
        snapshots: "per_file" or "long".
        snapshot_samples: "long": rows per snapshot (required; a remainder is dropped);
            "per_file": keep the first this many rows of each file (default: all, equal lengths).
        time_column: snapshot time = this column's value at the snapshot's first row.
        time_regex: snapshot time from the file name: the first group of this regex (``re.search``),
            a number, or a date-time read with ``time_format`` (``datetime.strptime``).
        time_format: the strptime format of ``time_regex``'s group, e.g. "%Y%m%d-%H%M%S".
        time_unit_s: seconds per unit of the number in ``time_column`` or ``time_regex`` (60: minutes).
        interval_s: else the snapshots are this far apart, in file-name order ("long": default
            ``snapshot_samples / fs_hz``, a continuous recording).
        columns: the names of a header-less CSV's columns, in order; empty: the first row names them.
        delimiter: CSV field separator.
        unit: unit of the acceleration columns: "g", "mg" or "m/s2".
        rpm, load_n: the operating condition (``--rpm`` / ``--load-n`` override it).
        dataset: the records' dataset name.
        bearing: the record's id; default the folder's ("per_file") or file's ("long") name.
    """

    fs_hz: float
    h_column: str
    v_column: str
    files: str | None = None
    format: str | None = None
    snapshots: str = "per_file"
    snapshot_samples: int | None = None
    time_column: str | None = None
    time_regex: str | None = None
    time_format: str | None = None
    time_unit_s: float = 1.0
    interval_s: float | None = None
    columns: tuple[str, ...] = ()
    delimiter: str = ","
    unit: str = "g"
    rpm: float | None = None
    load_n: float | None = None
    dataset: str = "user"
    bearing: str | None = None

    def __post_init__(self) -> None:
        for key in ("fs_hz", "time_unit_s", "interval_s", "rpm", "load_n"):
            value = getattr(self, key)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{key} must be a positive number, was {value!r}")
        if self.snapshots not in SNAPSHOT_MODES:
            raise ConfigError(f"snapshots must be one of {', '.join(map(repr, SNAPSHOT_MODES))}, was {self.snapshots!r}")
        if self.format is not None and self.format not in FORMATS:
            raise ConfigError(f"format must be one of {', '.join(map(repr, FORMATS))}, was {self.format!r}")
        if self.unit not in UNITS:
            raise ConfigError(f"unit must be one of {', '.join(map(repr, UNITS))}, was {self.unit!r}")
        if self.snapshot_samples is not None and self.snapshot_samples < 1:
            raise ConfigError(f"snapshot_samples must be a positive integer, was {self.snapshot_samples!r}")
        if self.snapshots == "long":
            if self.snapshot_samples is None:
                raise ConfigError('snapshots = "long" needs snapshot_samples (rows per snapshot)')
            if self.time_regex is not None:
                raise ConfigError('time_regex reads times from file names, one per file; with snapshots = "long" '
                                  "use time_column or interval_s")
        sources = [k for k in ("time_column", "time_regex", "interval_s") if getattr(self, k) is not None]
        if len(sources) > 1:
            raise ConfigError(f"give one source of snapshot times, not {' and '.join(sources)}")
        if not sources and self.snapshots == "per_file":
            raise ConfigError("say when each snapshot was taken: time_column (a column), time_regex (the file "
                              "names) or interval_s (a fixed interval, in file-name order)")
        if self.time_format is not None and self.time_regex is None:
            raise ConfigError("time_format reads the date-time that time_regex takes from a file name; set time_regex")
        if self.time_regex is not None:
            try:
                groups = re.compile(self.time_regex).groups
            except re.error as exc:
                raise ConfigError(f"time_regex {self.time_regex!r} is not a valid regex ({exc})") from None
            if groups < 1:
                raise ConfigError(f"time_regex {self.time_regex!r} needs a group holding the time, e.g. '(\\d+)'")
        if self.h_column == self.v_column:
            raise ConfigError(f"h_column and v_column must differ, both are {self.h_column!r}")
        if self.columns:
            if len(set(self.columns)) != len(self.columns):
                raise ConfigError(f"columns must be distinct names, were {list(self.columns)}")
            for key in ("h_column", "v_column", "time_column"):
                name = getattr(self, key)
                if name is not None and name not in self.columns:
                    raise ConfigError(f"{key} {name!r} is not one of columns {list(self.columns)}")
        if len(self.delimiter) != 1:
            raise ConfigError(f"delimiter must be one character, was {self.delimiter!r}")
        if self.files is not None and (not self.files or "/" in self.files or "\\" in self.files):
            raise ConfigError(f"files must be a file-name glob such as '*.csv' (no folders), was {self.files!r}")

    @property
    def pattern(self) -> str:
        """The glob of the data files."""
        return self.files or f"*.{self.format or 'csv'}"

    def file_format(self, path: Path) -> str:
        """"csv" or "parquet": ``format``, else told by the suffix of ``path``."""
        if self.format is not None:
            return self.format
        return "parquet" if path.suffix.lower() in (".parquet", ".pq") else "csv"


class GenericReader(BearingReader):
    """A bearing in a user's own layout (``GenericLayout``); ``geometry`` is its rig.

    The rig must be given (a catalogue name or a [bearing] table: ``probrul.config.bearing``),
    since nothing in the files tells it.
    """

    def __init__(self, layout: GenericLayout, geometry: BearingGeometry | None = None) -> None:
        self.layout = layout
        self.geometry = geometry

    def claims(self, path: Path) -> bool:
        if self.layout.snapshots == "long":
            return path.is_file() and fnmatch.fnmatch(path.name, self.layout.pattern)
        return path.is_dir() and any(q.is_file() for q in path.glob(self.layout.pattern))

    def bearing_id(self, path: Path) -> str:
        if self.layout.bearing is not None:
            return self.layout.bearing
        return path.stem if self.layout.snapshots == "long" else path.name

    def header(self, path: Path, *, rpm: float | None = None, load_n: float | None = None) -> BearingRecord:
        lay = self.layout
        if self.geometry is None:
            raise DataError(f"{path}: a user's layout does not tell the bearing; give one (--bearing femto|xjtu|"
                            "RIG.toml, or a [bearing] table beside [data])")
        meta = {"source": str(path), "layout": _layout_meta(lay)}
        if lay.snapshots == "long":
            n_rows = _n_rows(path, lay)
            n = n_rows // lay.snapshot_samples
            if n == 0:
                raise DataError(f"{path}: {n_rows} rows, fewer than one snapshot of snapshot_samples = "
                                f"{lay.snapshot_samples}")
            if lay.time_column is not None:
                t = _read_columns(path, lay, [lay.time_column])[0]
                t_s = t[: n * lay.snapshot_samples : lay.snapshot_samples] * lay.time_unit_s
            else:
                t_s = np.arange(n) * (lay.interval_s or lay.snapshot_samples / lay.fs_hz)
            meta["dropped_rows"] = int(n_rows - n * lay.snapshot_samples)
        else:
            files, t_s = self._files(path)
            meta["files"] = [f.name for f in files[:3]] + (["..."] if len(files) > 3 else [])
        if not (np.all(np.isfinite(t_s)) and np.all(np.diff(t_s) > 0)):
            raise DataError(f"{path}: snapshot times must be finite and strictly increasing, were "
                            f"{np.array2string(np.asarray(t_s)[:6], precision=3)}...")
        meta["snapshot_interval_s"] = float(np.median(np.diff(t_s))) if len(t_s) > 1 else None
        return make_header(
            lay.dataset,
            self.bearing_id(path),
            _condition_value(rpm, lay.rpm, "rpm", path),
            _condition_value(load_n, lay.load_n, "load_n", path),
            lay.fs_hz,
            t_s,
            self.geometry,
            meta,
        )

    def _files(self, path: Path) -> tuple[list[Path], np.ndarray]:
        """The snapshot files in time order and their times (s, not yet shifted to 0)."""
        lay = self.layout
        files = sorted((q for q in path.glob(lay.pattern) if q.is_file()), key=lambda q: _natural_key(q.name))
        if not files:
            raise DataError(f"{path}: no snapshot files named like {lay.pattern!r}")
        if lay.time_regex is not None:
            times = np.array([_time_from_name(f, lay) for f in files])
        elif lay.time_column is not None:
            times = np.array([_read_columns(f, lay, [lay.time_column], max_rows=1)[0][0] for f in files])
            times = times * lay.time_unit_s
        else:
            times = np.arange(len(files)) * lay.interval_s
        order = np.argsort(times, kind="stable")
        times = times[order]
        same = np.flatnonzero(np.diff(times) == 0)
        if same.size:
            a, b = files[order[same[0]]], files[order[same[0] + 1]]
            raise DataError(f"{path}: {a.name} and {b.name} have the same snapshot time {times[same[0]]:g} s")
        return [files[i] for i in order], times

    def signals(self, path: Path, head: BearingRecord, window: int) -> tuple[np.ndarray, np.ndarray]:
        lay = self.layout
        scale = UNITS[lay.unit]
        if lay.snapshots == "long":
            h, v = _read_columns(path, lay, [lay.h_column, lay.v_column])
            m, n = lay.snapshot_samples, head.n_snapshots
            return (scale * h[: n * m].reshape(n, m), scale * v[: n * m].reshape(n, m))
        files, _ = self._files(path)
        h = v = None
        progress = tqdm(files, desc=f"reading {path.name}", unit="file", leave=False,
                        disable=None if len(files) >= _PROGRESS_MIN_FILES else True)
        for i, file in enumerate(progress):
            hi, vi = _read_columns(file, lay, [lay.h_column, lay.v_column])
            if lay.snapshot_samples is not None:
                if hi.size < lay.snapshot_samples:
                    raise DataError(f"{file}: {hi.size} rows, fewer than snapshot_samples = {lay.snapshot_samples}")
                hi, vi = hi[: lay.snapshot_samples], vi[: lay.snapshot_samples]
            if h is None:
                h = np.empty((len(files), hi.size), dtype=np.float32)
                v = np.empty_like(h)
            elif hi.size != h.shape[1]:
                raise DataError(f"{file}: {hi.size} rows, but {files[0].name} has {h.shape[1]}; every snapshot "
                                "must have as many (set snapshot_samples to keep the first N rows of each file)")
            h[i], v[i] = scale * hi, scale * vi
        return h, v


def _layout_meta(lay: GenericLayout) -> dict:
    return {k: (list(v) if isinstance(v, tuple) else v) for k, v in lay.__dict__.items() if v is not None}


def _time_from_name(file: Path, lay: GenericLayout) -> float:
    m = re.search(lay.time_regex, file.name)
    if m is None:
        raise DataError(f"{file}: the file name does not match time_regex {lay.time_regex!r}")
    text = m.group(1)
    if lay.time_format is not None:
        try:
            stamp = datetime.datetime.strptime(text, lay.time_format)
        except ValueError as exc:
            raise DataError(f"{file}: {text!r} from the file name does not match time_format ({exc})") from None
        if stamp.tzinfo is None:
            stamp = stamp.replace(tzinfo=datetime.timezone.utc)
        return stamp.timestamp()
    try:
        return float(text) * lay.time_unit_s
    except ValueError:
        raise DataError(f"{file}: {text!r} from the file name is not a number (set time_format for a "
                        "date-time)") from None


def _natural_key(name: str) -> tuple:
    return tuple((0, int(tok), "") if tok.isdigit() else (1, 0, tok) for tok in re.split(r"(\d+)", name) if tok)


def _n_rows(path: Path, lay: GenericLayout) -> int:
    """Data rows of one file, without parsing numbers where the format allows."""
    if lay.file_format(path) == "parquet":
        return int(_parquet_file(path).metadata.num_rows)
    with open(path, encoding="utf-8-sig") as f:
        n = sum(1 for line in f if line.strip())
    return n - (0 if lay.columns else 1)


def _read_columns(path: Path, lay: GenericLayout, names: list[str], max_rows: int | None = None) -> list[np.ndarray]:
    """The columns ``names`` of one file as float64 arrays; DataError naming the file and column."""
    if lay.file_format(path) == "parquet":
        pf = _parquet_file(path)
        have = list(pf.schema_arrow.names)
        _check_columns(path, names, have)
        table = pf.read(columns=names)
        out = []
        for name in names:
            try:
                col = np.asarray(table.column(name).to_numpy(zero_copy_only=False), dtype=np.float64)
            except (TypeError, ValueError) as exc:
                raise DataError(f"{path}: column {name!r} is not numeric ({exc})") from None
            out.append(col[:max_rows] if max_rows else col)
        return out
    try:
        with open(path, encoding="utf-8-sig") as f:
            if lay.columns:
                have = list(lay.columns)
                first = f.readline()
                n_fields = len(first.split(lay.delimiter)) if first.strip() else 0
                if n_fields != len(have):
                    raise DataError(f"{path}: {n_fields} columns, but [data] columns names {len(have)}")
                f.seek(0)
            else:
                have = [c.strip().strip('"').strip("'") for c in f.readline().rstrip("\r\n").split(lay.delimiter)]
            _check_columns(path, names, have)
            usecols = [have.index(n) for n in names]
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                try:
                    table = np.loadtxt(f, delimiter=lay.delimiter, dtype=np.float64, ndmin=2, usecols=usecols,
                                       max_rows=max_rows)
                except ValueError as exc:
                    raise DataError(f"{path}: {str(exc).split(';')[0].rstrip('.')}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise DataError(f"{path}: cannot read it as text ({exc})") from None
    if table.shape[0] == 0:
        raise DataError(f"{path}: no data rows")
    return [table[:, i] for i in range(len(names))]


def _check_columns(path: Path, names: list[str], have: list[str]) -> None:
    missing = [n for n in names if n not in have]
    if missing:
        shown = ", ".join(map(repr, have[:12])) + (", ..." if len(have) > 12 else "")
        raise DataError(f"{path}: no column {missing[0]!r}; the file has {shown}")


def _parquet_file(path: Path):
    try:
        import pyarrow.parquet as pq
    except ImportError:
        raise DataError(f"{path}: reading Parquet needs pyarrow: pip install pyarrow (or pip install "
                        "'probrul[parquet]')") from None
    try:
        return pq.ParquetFile(path)
    except (OSError, ValueError) as exc:  # pyarrow.ArrowInvalid is a ValueError
        raise DataError(f"{path}: not a readable Parquet file ({exc})") from None
