"""File layouts of one bearing, one reader class each, behind ``BearingReader``.

- ``NpzReader``: the shared ``.npz`` layout, ``h``, ``v`` (n, m) in g, ``t_s`` (n,) in s,
  ``meta`` JSON (``shared/data/femto/*.npz``, ``record.write_npz``).
- ``PronostiaReader``: native PRONOSTIA ``BearingC_N/acc_XXXXX.csv``: no header; columns hour,
  minute, second, microsecond, h_acc, v_acc; 2560 rows; ',' or ';' separated; one file every 10 s;
  ``temp_*.csv`` ignored.
- ``XjtuReader``: native XJTU-SY ``<35Hz12kN|37.5Hz11kN|40Hz10kN>/BearingC_N/<minute>.csv``:
  header ``Horizontal_vibration_signals,Vertical_vibration_signals``; 32768 rows at 25.6 kHz;
  one file a minute; the first ``window`` samples are kept.

The user-facing functions (``load_bearing``, ``data_info``, ...) are in ``probrul.data.readers``.
Readers only read: they never write a cache, so no half-written file can be trusted by mistake.
"""

from __future__ import annotations

import json
import re
import warnings
from abc import ABC, abstractmethod
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from probrul.bearings import BEARINGS, get_bearing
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
        self, path: Path, *, rpm: float | None = None, load_n: float | None = None, window: int = DEFAULT_WINDOW
    ) -> BearingRecord:
        head = self.header(path, rpm=rpm, load_n=load_n)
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
    bearing_type: str,
    meta: dict,
) -> BearingRecord:
    """A ``BearingRecord`` without signals: ``h``, ``v`` of shape (len(t_s), 0).

    ``t_s`` (n,) is shifted to start at 0 s; ``bearing_type`` is a ``probrul.bearings`` key.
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
        geometry=get_bearing(bearing_type),
        meta=meta,
    )


# --------------------------------------------------------------------------- shared .npz layout


class NpzReader(BearingReader):
    """The shared ``.npz`` layout: ``shared/data/femto/*.npz`` and ``record.write_npz`` output.

    The geometry comes from meta ``bearing_type`` ("femto" or "xjtu"), else from the dataset
    (PRONOSTIA -> femto, XJTU-SY -> xjtu). The stored float16 of the shared files becomes float32.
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
        if bearing_type is None:
            raise DataError(
                f"{path}: cannot tell the bearing geometry of dataset {meta.get('dataset')!r}; "
                "add meta 'bearing_type' = 'femto' or 'xjtu'"
            )
        if bearing_type not in BEARINGS:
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
