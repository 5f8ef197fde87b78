"""The calibrate story: one bearing's damage posterior over its whole life, written or cached.

::

    record + CalibrationConfig + priors ──run_calibration──> OUT.nc (ArviZ netCDF, atomic)
        (checkpoint OUT.nc.ckpt after every snapshot; an interrupted run resumes from it)
    the same, keyed ──cached_calibration──> <cache>/calibration/<bearing>-<key>.nc
        (present: read it; missing: run_calibration into it)

    several bearings ──calibrate_bearings──> OUT_DIR/<bearing>.nc each   } units of
    every bearing of tasks ──calibrate_tasks──> the cache that fit reads  } probrul.pipeline.executor

``probrul calibrate`` and ``probrul fit`` (through ``cached_calibration``) run the same
``run_calibration``; several calibrations at once are independent units of the executor, so they
run on a local or a site's Dask cluster, and ``calibrate_tasks`` warms a grid's cache before it
trains. The cache key (:func:`calibration_key`) changes whenever the result could:

- the settings (every ``CalibrationConfig`` field) and the priors;
- the data: a file's bytes, a folder's file names, sizes and modification times;
- the code: the bytes of every probrul module that ``probrul.inference.calibrate`` imports,
  directly or through others (:func:`source_fingerprint`; lazy imports inside functions count).
  A change to the likelihood, the filter or the simulator therefore recalibrates; a change to
  training or to a report does not.
"""

from __future__ import annotations

import ast
import hashlib
import json
import os
import sys
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import arviz as az
import numpy as np

from probrul.config import BearingRef, load_task, require_task_data
from probrul.config.calibration import CalibrationConfig
from probrul.data.fpt import FptRule
from probrul.data.readers import DEFAULT_WINDOW, find_bearing, load_bearing
from probrul.data.record import BearingRecord
from probrul.errors import CalibrationError, ConfigError
from probrul.inference.calibrate import calibrate, calibration_inference_data, select_snapshots
from probrul.inference.calibration_fit import CalibrationFit, calibration_fit
from probrul.inference.posterior import describe_flags, load_netcdf, save_netcdf
from probrul.pipeline.executor import JobSummary, Unit, run_units
from probrul.pipeline.locks import lock_path, release, try_lock
from probrul.pipeline.paths import default_cache_dir, shipped_path
from probrul.pipeline.simulate import check_memory
from probrul.reports._common import check_output_dir, check_output_file
from probrul.reports.calibration import write_calibration_report

_CHUNK = 1 << 20  # bytes per read when hashing a data file
CALIBRATION_ENTRY = "probrul.inference.calibrate"  # the module whose import closure makes a calibration
PACKAGE_ROOT = Path(__file__).resolve().parents[1]  # probrul/


@dataclass(frozen=True)
class CalibrationRun:
    """A calibration as written: its InferenceData, its path, and whether it was read from a cache."""

    idata: az.InferenceData
    path: Path
    cached: bool

    def row(self) -> dict:
        """What ``probrul calibrate`` prints: bearing, snapshots, log evidence, ESS, seconds per
        update, and the snapshots flagged collapsed or at a bound (``describe_flags``)."""
        attrs = self.idata.posterior.attrs
        return {
            "bearing": str(attrs["bearing"]),
            "snapshots": int(self.idata.posterior.sizes["time_min"]),
            "log_evidence": float(attrs["log_evidence"]),
            "min_ess": float(self.idata.sample_stats["ess"].values[0, 0].min()),
            "seconds_per_update": float(attrs["seconds_per_update"]),
            "flags": describe_flags(self.idata),
            "out": str(self.path),
        }


def run_calibration(
    record: BearingRecord,
    config: CalibrationConfig,
    out: str | os.PathLike,
    *,
    priors=None,
    progress: bool = True,
) -> CalibrationRun:
    """Calibrate ``record`` (Algorithm 1) and write the netCDF to ``out``; resumes from ``out.ckpt``.

    Raises:
        DataError: too few snapshots for the noise baseline.
        CalibrationError: every weight collapsed (the message names the snapshot).
        SimulationError: one update's simulations (particles x ensemble) would not fit in memory.
    """
    check_memory(config.particles * config.ensemble, record.h.shape[1],
                 f"one update of --particles {config.particles} x --ensemble {config.ensemble}",
                 "use fewer --particles or --ensemble members")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    checkpoint = out.with_name(out.name + ".ckpt")
    cal = calibrate(record, config, priors=dict(priors) if priors else None, checkpoint_path=checkpoint,
                    progress=progress)
    idata = calibration_inference_data(cal)
    save_netcdf(idata, out)
    checkpoint.unlink(missing_ok=True)
    return CalibrationRun(idata, out, False)


def calibrate_bearing(
    path: str | os.PathLike,
    config: CalibrationConfig,
    out: str | os.PathLike,
    *,
    priors=None,
    progress: bool = True,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    layout=None,
    geometry=None,
) -> CalibrationRun:
    """``probrul calibrate``: load the bearing at ``path`` and :func:`run_calibration` it into ``out``.
    ``layout``, ``geometry``: a user's file layout and rig (``probrul.data.readers.load_bearing``).

    ``out`` (and its checkpoint beside it) is checked before the bearing is read (OutputError).
    """
    check_output_file(out)
    record = load_bearing(path, rpm=rpm, load_n=load_n, window=window, layout=layout, geometry=geometry)
    return run_calibration(record, config, out, priors=priors, progress=progress)


def calibrate_bearings(
    targets: list[tuple[str, os.PathLike]], config: CalibrationConfig, out_dir: str | os.PathLike, *,
    read: dict | None = None, **job,
) -> tuple[JobSummary, list[dict]]:
    """``probrul calibrate`` of several bearings: ``(bearing id, path)`` each into
    ``out_dir/<bearing>.nc``, as units of :func:`probrul.pipeline.executor.run_units` (``job``:
    its options). A bearing whose netCDF exists is skipped, so a rerun finishes an interrupted job.

    ``read``: ``load_bearing``'s keywords (rpm, load_n, window, layout, geometry).
    Returns the job's summary and the :meth:`CalibrationRun.row` of each netCDF there at the end.
    """
    out_dir = check_output_dir(out_dir)
    units = [Unit(name, calibrate_unit, (Path(path), config, dict(read or {})), out_dir / f"{name}.nc")
             for name, path in targets]
    summary = run_units(units, desc="calibrate", **job)
    return summary, _rows(units)


def calibrate_unit(path: Path, config: CalibrationConfig, read: dict, out: Path) -> None:
    """One bearing of :func:`calibrate_bearings` (an executor unit, run where a worker is)."""
    calibrate_bearing(path, config, out, progress=False, **read)


def calibrate_tasks(
    task_files: list[str | os.PathLike], *, cache_dir: str | os.PathLike | None = None, **job,
) -> tuple[JobSummary, list[dict]]:
    """``probrul calibrate --task``: every bearing of each task, calibrated with its [calibration] and
    priors into the cache ``probrul fit`` reads (``cache_dir``, default ``$PROBRUL_CACHE``), as
    executor units (``job``: the options of ``run_units``); a bearing cached already is skipped.

    Each bearing is read here once, for its cache key (which the record's rig and failure criterion
    enter), and again by the worker that calibrates it.

    Raises:
        ConfigError, DataError: a task file or its data (before any calibration runs).
        OutputError: the cache folder cannot be written.
    """
    cache_dir = default_cache_dir() if cache_dir is None else Path(cache_dir)
    tasks = [load_task(shipped_path(f)) for f in task_files]  # every file checked before the first bearing is read
    check_output_dir(cache_dir / "calibration", option="$PROBRUL_CACHE")
    units: dict[Path, Unit] = {}
    for task in tasks:
        for ref, path in require_task_data(task).items():
            out = _task_calibration_path(task, ref, path, cache_dir)
            # tasks sharing a bearing and its settings share its calibration
            units.setdefault(out, Unit(out.stem, task_calibration_unit, (task.path, ref, path), out))
    summary = run_units(list(units.values()), desc="calibrate", **job)
    return summary, _rows(list(units.values()))


def task_calibration_unit(task_file: Path, ref: BearingRef, path: Path, out: Path) -> None:
    """One bearing of :func:`calibrate_tasks` (an executor unit, run where a worker is).

    Raises:
        ConfigError: the key the worker computes is not the one planned: the task file, the data or
            probrul's code differ between the worker and the command that planned the job.
    """
    task = load_task(task_file)
    record = task.load_record(path)
    if (mine := _task_calibration_path(task, ref, path, out.parent.parent, record)) != out:
        raise ConfigError(f"this worker would write {mine.name}, the job planned {out.name}: the task file, the data "
                          "or probrul's code differ here from where the command ran; install the same probrul on "
                          "every worker (and leave the files alone while it runs), then run it again")
    run_calibration(record, task.calibration_of(ref), out, priors=task.priors, progress=False)


def calibration_name(ref: BearingRef) -> str:
    """A task bearing's name in the cache: ``<dataset>-<bearing>``."""
    return f"{ref.dataset}-{ref.bearing}"


def _task_calibration_path(task, ref: BearingRef, path: Path, cache_dir: Path,
                           record: BearingRecord | None = None) -> Path:
    """Where ``probrul fit`` of ``task`` finds the calibration of ``ref`` (its ``cached_calibration``)."""
    record = task.load_record(path) if record is None else record
    return calibration_path(cache_dir, calibration_name(ref),
                            calibration_key(task.calibration_of(ref), task.priors, path, record=record))


def _rows(units: list[Unit]) -> list[dict]:
    """The row of each unit's calibration that exists (made now or before)."""
    return [CalibrationRun(load_netcdf(u.out), u.out, False).row() for u in units if u.out.is_file()]


def cached_calibration(
    record: BearingRecord,
    data_path: str | os.PathLike,
    config: CalibrationConfig,
    *,
    cache_dir: str | os.PathLike,
    name: str | None = None,
    priors=None,
    progress: bool = True,
) -> CalibrationRun:
    """The calibration of ``record`` over its whole life, read from ``cache_dir`` or made into it.

    A calibration missing from the cache is made under the lock of its file (as the executor's
    units are), so a ``probrul fit`` beside a ``probrul calibrate --task`` of the same bearings, or
    two fits, never compute one calibration twice: whoever finds it locked waits for it and reads it.

    Raises:
        CalibrationError: a cached file whose snapshots are not those of ``record`` at the cadence.
    """
    path = calibration_path(cache_dir, name or record.bearing, calibration_key(config, priors, data_path, record=record))
    if not path.is_file():
        made = _calibrate_under_lock(record, config, path, priors=priors, progress=progress)
        if made is not None:
            return made
    idata = load_netcdf(path)
    got = np.asarray(idata.constant_data["snapshot_index"].values)
    expected = select_snapshots(record, config.cadence_s, config.max_snapshots)
    if not np.array_equal(got, expected):
        raise CalibrationError(
            f"{path}: cached calibration has {got.size} snapshots, {record.bearing} at {config.cadence_s:g} s has "
            f"{expected.size}; delete the file to recalibrate"
        )
    return CalibrationRun(idata, path, True)


LOCK_POLL_S = 2.0


def _calibrate_under_lock(record: BearingRecord, config: CalibrationConfig, path: Path, *, priors,
                          progress: bool) -> CalibrationRun | None:
    """Calibrate into ``path`` holding its lock; None when another process made it meanwhile.

    A live holder is waited for (one line says who, and which lock file to remove if that process
    is gone on another host); a stale lock is broken (``probrul.pipeline.locks``).
    """
    job = f"fit-{uuid.uuid4().hex[:12]}"
    path.parent.mkdir(parents=True, exist_ok=True)
    told = False
    while True:
        holder = try_lock(path, job)
        if holder is None:
            try:
                if path.is_file():
                    return None
                return run_calibration(record, config, path, priors=priors, progress=progress)
            finally:
                release(path, job)
        if path.is_file():
            return None
        if not told:
            print(f"{record.bearing}: waiting for its calibration, which {holder.describe()} is making "
                  f"(if that process is gone, remove {lock_path(path)})", file=sys.stderr)
            told = True
        time.sleep(LOCK_POLL_S)


def calibration_fits(
    nc_paths: list[str | os.PathLike], data_root: str | os.PathLike, *, rule: FptRule = FptRule()
) -> list[CalibrationFit]:
    """Each calibration netCDF scored against its bearing, looked up in ``data_root`` (a folder of
    bearings, or the bearing's own file) by the netCDF's ``bearing`` attribute."""
    fits = []
    root = Path(data_root)
    for path in nc_paths:
        idata = load_netcdf(path)
        bearing = str(idata.posterior.attrs["bearing"])
        record = load_bearing(root if root.is_file() else find_bearing(root, bearing))
        fits.append(calibration_fit(idata, record, rule=rule))
    return fits


def calibration_report(
    nc_paths: list[str | os.PathLike], data_root: str | os.PathLike, out: str | os.PathLike, *, command: str
) -> list[CalibrationFit]:
    """``probrul calibration-report``: :func:`calibration_fits`, written to ``out`` with a PNG each."""
    check_output_file(out)
    fits = calibration_fits(nc_paths, data_root)
    write_calibration_report(fits, [Path(p).stem for p in nc_paths], out, command=command)
    return fits


def calibration_key(
    config: CalibrationConfig, priors, data_path: str | os.PathLike, *, source_root: str | os.PathLike = PACKAGE_ROOT,
    record: BearingRecord | None = None,
) -> str:
    """16 hex digits identifying a calibration: its settings, priors, data and code (module docstring);
    with ``record``, also what the data path alone does not tell: the rig's geometry (a task's
    [bearing]), the snapshots kept (its failure criterion) and the [data] layout that read it."""
    read = None if record is None else {"geometry": asdict(record.geometry), "snapshots": record.n_snapshots,
                                        "layout": record.meta.get("layout")}
    blob = json.dumps(
        {
            "config": asdict(config),
            "priors": {k: dict(v) for k, v in sorted((priors or {}).items())},
            "code": source_fingerprint(CALIBRATION_ENTRY, source_root),
            "data": data_fingerprint(data_path),
            **({} if read is None else {"record": read}),
        },
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def calibration_path(cache_dir: str | os.PathLike, name: str, key: str) -> Path:
    """``<cache_dir>/calibration/<name>-<key>.nc``."""
    return Path(cache_dir) / "calibration" / f"{name}-{key}.nc"


def data_fingerprint(path: str | os.PathLike) -> str:
    """sha256 of a data file's bytes, or of a folder's (relative name, size, mtime_ns) listing."""
    path = Path(path)
    digest = hashlib.sha256()
    if path.is_file():
        with open(path, "rb") as fh:
            while block := fh.read(_CHUNK):
                digest.update(block)
    else:
        for p in sorted(q for q in path.rglob("*") if q.is_file()):
            st = p.stat()
            digest.update(f"{p.relative_to(path)}\0{st.st_size}\0{st.st_mtime_ns}\n".encode())
    return digest.hexdigest()


def source_fingerprint(entry: str, root: str | os.PathLike = PACKAGE_ROOT) -> str:
    """sha256 over the bytes of module ``entry`` and every probrul module it imports, transitively.

    ``root`` is the folder of the ``probrul`` package whose sources are read (the installed one by
    default; a test passes an edited copy). Imports are read from the source (every ``import``
    statement, at module level or inside a function), so the answer does not depend on what the
    running process happens to have imported; packages' ``__init__.py`` files count too.
    """
    root = Path(root)
    files = sorted(_import_closure(entry, root), key=lambda p: p.relative_to(root).as_posix())
    digest = hashlib.sha256()
    for path in files:
        digest.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return digest.hexdigest()


def _module_file(module: str, root: Path) -> Path | None:
    """The source file of ``probrul.a.b`` under ``root`` (a module or a package), or None."""
    parts = module.split(".")[1:]
    base = root.joinpath(*parts)
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate
    return None


def _import_closure(entry: str, root: Path) -> set[Path]:
    seen: set[Path] = set()
    todo = [entry]
    while todo:
        module = todo.pop()
        # importing a.b.c runs a/__init__, a/b/__init__ first
        chain = [".".join(module.split(".")[:k]) for k in range(1, module.count(".") + 2)]
        for name in chain:
            path = _module_file(name, root)
            if path is None or path in seen:
                continue
            seen.add(path)
            todo.extend(_imported_modules(path, name, root))
    return seen


def _imported_modules(path: Path, module: str, root: Path) -> list[str]:
    """probrul modules that the source at ``path`` imports (``from pkg import sub`` counts ``pkg.sub``)."""
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    found = []
    for node in ast.walk(ast.parse(path.read_bytes(), filename=str(path))):
        if isinstance(node, ast.Import):
            found.extend(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                target = ".".join(base + ([node.module] if node.module else []))
            else:
                target = node.module or ""
            found.append(target)
            found.extend(f"{target}.{alias.name}" for alias in node.names
                         if _module_file(f"{target}.{alias.name}", root) is not None)
    return [m for m in found if m == "probrul" or m.startswith("probrul.")]
