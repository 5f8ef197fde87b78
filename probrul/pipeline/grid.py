"""The results story, ``probrul results``: RUL-transfer tasks over variants and seeds.

::

    for each task x variant x seed: <runs>/<task>/<variant>/seed<k>/metrics.json
        (kept when it exists with the same variant, seed and iterations; else ``fit_task``)
    every cell ──probrul.reports.results──> reports/results.md

A run that fails (bad data, a bug) stops the command: a table with silently missing cells would
read as a complete one.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from probrul.config import load_task, override_task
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
) -> list[Cell]:
    """Fit every (task, variant, seed) whose metrics.json is missing or stale (``fit=False``:
    skip it); return the cells that have metrics.

    Raises:
        ConfigError, DataError: from ``load_task`` / ``fit_task``, naming the task file.
    """
    tasks = [load_task(shipped_path(f)) for f in task_files]  # every file validated before the first fit
    cells = []
    for task in tasks:
        for variant in variants:
            for seed in seeds:
                out = run_dir(Path(runs), task.name, variant, seed)
                metrics = _reusable(out / "metrics.json", variant, seed, iterations, interval, elapsed_input)
                if metrics is None and not fit:
                    continue
                if metrics is None:
                    t = override_task(task, seed=seed, variant=variant, iterations=iterations, interval=interval,
                                      elapsed_input=elapsed_input)
                    if progress:
                        print(f"fit {task.name} {variant} seed {seed} -> {out}", file=sys.stderr, flush=True)
                    metrics = fit_task(t, out, progress=progress).metrics
                cells.append(Cell(task.name, variant, seed, out, metrics))
    return cells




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
) -> tuple[list[Cell], Path]:
    """:func:`run_grid`, then the markdown table at ``out`` (``probrul.reports.results``); ``out``
    and ``runs`` are checked before any fit (OutputError)."""
    check_output_file(out)
    if fit:
        check_output_dir(runs, "--runs")
    cells = run_grid(task_files, variants, seeds, runs, iterations=iterations, interval=interval,
                     elapsed_input=elapsed_input, fit=fit, progress=progress)
    return cells, write_results(cells, out, variants=variants, seeds=seeds, command=command)
