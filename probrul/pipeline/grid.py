"""The results story, ``probrul results``: RUL-transfer tasks over variants and seeds.

::

    for each task x variant x seed: <runs>/<task>/<variant>/seed<k>/metrics.json
        (kept when it exists with the same variant, seed and iterations; else ``fit_task``, a unit
        of probrul.pipeline.executor whose output is that metrics.json, written last)
    every cell ──probrul.reports.results──> reports/results.md

The fits run on the executor's scheduler (``--scheduler local``: one worker a core), sharing the
calibration cache under its locks. A fit that fails (bad data, a bug) is named and the others
finish, but the table is not written: one with silently missing cells would read as a complete one.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from probrul.config import load_task, override_task
from probrul.errors import ProbrulError
from probrul.pipeline.executor import Unit, run_units
from probrul.pipeline.fit import fit_task
from probrul.pipeline.paths import shipped_path
from probrul.reports._common import check_output_dir, check_output_file
from probrul.reports.results import write_results


@dataclass(frozen=True)
class Cell:
    """One fit of the grid: where it lives and, once run, its metrics.json."""

    task: str
    variant: str
    seed: int
    path: Path
    metrics: dict | None = None


def run_dir(runs: Path, task: str, variant: str, seed: int) -> Path:
    return Path(runs) / task / variant / f"seed{seed}"


def _reusable(
    metrics_path: Path, variant: str, seed: int, iterations: int | None, interval: str | None,
    elapsed_input: bool | None = None,
) -> dict | None:
    if not metrics_path.is_file():
        return None
    m = json.loads(metrics_path.read_text())
    if m.get("variant") != variant or m.get("seed") != seed:
        return None
    if iterations is not None and "network" in m and m["network"]["iterations"] != iterations:
        return None
    if interval is not None and (m.get("interval") or {}).get("method", "posterior") != interval:
        return None
    if elapsed_input is not None and "network" in m and m["network"].get("elapsed_input", False) != elapsed_input:
        return None
    return m


def run_grid(
    task_files: Sequence[str | Path],
    variants: Sequence[str],
    seeds: Sequence[int],
    runs: str | Path,
    *,
    iterations: int | None = None,
    interval: str | None = None,
    elapsed_input: bool | None = None,
    fit: bool = True,
    progress: bool = True,
    **job,
) -> list[Cell]:
    """Fit every (task, variant, seed) whose metrics.json is missing or stale (``fit=False``:
    skip it), as executor units (``job``: the options of ``run_units``, default a local cluster);
    return the cells that have metrics.

    Raises:
        ConfigError, DataError: from ``load_task``, naming the task file (before any fit).
        ProbrulError: some fits failed (each named on stderr as it failed); the others are kept.
    """
    files = [shipped_path(f) for f in task_files]
    tasks = [load_task(f) for f in files]  # every file validated before the first fit
    cells, units = [], []
    for file, task in zip(files, tasks):
        for variant in variants:
            for seed in seeds:
                out = run_dir(Path(runs), task.name, variant, seed)
                metrics = _reusable(out / "metrics.json", variant, seed, iterations, interval, elapsed_input)
                if metrics is None and not fit:
                    continue
                cells.append(Cell(task.name, variant, seed, out, metrics))
                if metrics is None:
                    # A stale cell is fitted again: its metrics.json goes first, so the unit is not done.
                    (out / "metrics.json").unlink(missing_ok=True)
                    overrides = dict(seed=seed, variant=variant, iterations=iterations, interval=interval,
                                     elapsed_input=elapsed_input)
                    units.append(Unit(f"{task.name} {variant} seed {seed}", fit_cell, (str(file), overrides),
                                      out / "metrics.json"))
    if units:
        summary = run_units(units, desc="results", progress=progress, **job)
        if summary.failed:
            raise ProbrulError(f"{len(summary.failed)} of {len(units)} fit(s) failed ({', '.join(summary.failed)}); "
                               "the others are kept, the table is not written: mend the cause and run it again")
    return [c if c.metrics is not None else Cell(c.task, c.variant, c.seed, c.path,
                                                 json.loads((c.path / "metrics.json").read_text()))
            for c in cells]


def fit_cell(task_file: str, overrides: dict, out: Path) -> None:
    """One cell of :func:`run_grid` (an executor unit, run where a worker is): the task file loaded
    there (a Task holds its readers, which do not travel), overridden and fitted into ``out``'s folder."""
    fit_task(override_task(load_task(Path(task_file)), **overrides), out.parent, progress=False)



def results(
    task_files: Sequence[str | Path],
    variants: Sequence[str],
    seeds: Sequence[int],
    runs: str | Path,
    out: str | Path,
    *,
    command: str,
    iterations: int | None = None,
    interval: str | None = None,
    elapsed_input: bool | None = None,
    fit: bool = True,
    progress: bool = True,
    **job,
) -> tuple[list[Cell], Path]:
    """:func:`run_grid` (``job``: the executor's options), then the markdown table at ``out``
    (``probrul.reports.results``); ``out`` and ``runs`` are checked before any fit (OutputError)."""
    check_output_file(out)
    if fit:
        check_output_dir(runs, "--runs")
    cells = run_grid(task_files, variants, seeds, runs, iterations=iterations, interval=interval,
                     elapsed_input=elapsed_input, fit=fit, progress=progress, **job)
    return cells, write_results(cells, out, variants=variants, seeds=seeds, command=command)
