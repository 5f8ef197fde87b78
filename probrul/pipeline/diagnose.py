"""The diagnose story, ``probrul diagnose``: model criticism of one bearing's record.

::

    record ──learn the rig (healthy start)──> fit_model(base) ──checks──any misfit──>
        forward selection: fit_model(kept + each extension) ──gain──> keep the best that qualifies
        ──probrul.reports.criticism──> DIR/<bearing>.md, DIR/<bearing>/*.png, the JSON

    several bearings ──diagnose_bearings──> DIR/<bearing>.json each, units of probrul.pipeline.executor

The checks, the gains and the decision rule are ``probrul.inference.criticism``'s.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from probrul.data.readers import DEFAULT_WINDOW, load_bearing
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError
from probrul.inference.criticism import CriticismConfig, Diagnosis, ModelFit, best_step, decide, fit_model, gain, rivals
from probrul.models.extensions import get_variant
from probrul.pipeline.executor import JobSummary, Unit, run_units
from probrul.reports._common import check_output_dir, check_output_file
from probrul.reports.criticism import write_diagnosis, write_json


def diagnose(record: BearingRecord, config: CriticismConfig = CriticismConfig(), *, progress: bool = True) -> Diagnosis:
    """Learn the rig, calibrate the base model on it, check it, and select extensions forward.

    Round k fits every remaining extension on top of the steps kept so far and keeps the best
    that qualifies (``probrul.inference.criticism.qualifies``), listing beside it the ``rivals``
    the data cannot tell from it; selection stops when no misfit is left, no trial qualifies,
    or ``max_steps`` steps are kept.

    Raises:
        DataError, CalibrationError: from ``calibrate`` (a record with no healthy start among them).
    """
    base = fit_model(record, "base", config, progress=progress)
    current, kept, steps = base, [], []
    candidates: dict[str, ModelFit] = {}
    gains: dict[str, dict] = {}
    search = base.failing or config.always_fit_extensions
    for round_ in range(1, config.max_steps + 1):
        if not search or not (current.failing or round_ == 1):
            break
        remaining = [e for e in config.extensions if e not in kept and _combinable(kept, e)]
        trials = {e: fit_model(record, "+".join([*kept, e]), config, progress=progress) for e in remaining}
        round_gains = {e: gain(current, fit) for e, fit in trials.items()}
        if round_ == 1:
            candidates, gains = trials, round_gains
        chosen = best_step(round_gains, gain_se=config.gain_se) if base.failing else None
        tied = rivals(trials, round_gains, chosen, gain_se=config.gain_se) if chosen else []
        steps += [
            {"round": round_, "extension": e, "model": trials[e].model, "gain": round_gains[e],
             "estimate": trials[e].estimate, "kept": e == chosen, **({"rivals": tied} if e == chosen else {})}
            for e in remaining
        ]
        if chosen is None:
            break
        kept.append(chosen)
        current = trials[chosen]
    cause = decide(base.failing, kept, selected_failing=current.failing, n_checks=len(current.checks),
                   adequacy=config.adequacy)
    return Diagnosis(record.bearing, cause, base, candidates, gains, config, tuple(steps), tuple(kept),
                     current if kept else None)


def _combinable(kept: list[str], extension: str) -> bool:
    try:
        get_variant("+".join([*kept, extension]))
    except ConfigError:
        return False
    return True


def diagnose_bearing(
    path: str | os.PathLike,
    config: CriticismConfig,
    out_dir: str | os.PathLike,
    *,
    command: str,
    json_path: str | os.PathLike | None = None,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    progress: bool = True,
    layout=None,
    geometry=None,
) -> tuple[Diagnosis, Path, Path]:
    """Load the bearing at ``path`` (``layout``, ``geometry``: a user's file layout and rig), :func:`diagnose`
    it, and write the report and the JSON (default ``out_dir/<bearing>.json``). Returns (diagnosis,
    report path, JSON path). ``out_dir`` and ``json_path`` are checked before any work (OutputError)."""
    check_output_dir(out_dir)
    if json_path is not None:
        check_output_file(json_path, "--json")
    record = load_bearing(path, rpm=rpm, load_n=load_n, window=window, layout=layout, geometry=geometry)
    result = diagnose(record, config, progress=progress)
    out_dir = Path(out_dir)
    report = write_diagnosis(result, record, out_dir, command=command)
    json_out = write_json(result, json_path or out_dir / f"{result.bearing}.json")
    return result, report, json_out


def diagnose_bearings(
    targets: list[tuple[str, os.PathLike]], config: CriticismConfig, out_dir: str | os.PathLike, *, command: str,
    read: dict | None = None, **job,
) -> tuple[JobSummary, list[dict]]:
    """``probrul diagnose`` of several bearings: ``(bearing id, path)`` each, its report into
    ``out_dir`` and its JSON, written last, into ``out_dir/<bearing>.json``: a unit of
    :func:`probrul.pipeline.executor.run_units` (``job``: its options). A bearing whose JSON exists
    is skipped, so a rerun finishes an interrupted job.

    ``read``: ``load_bearing``'s keywords (rpm, load_n, window, layout, geometry).
    Returns the job's summary and :func:`diagnosis_row` of every JSON there at the end.
    """
    out_dir = check_output_dir(out_dir)
    units = [Unit(name, diagnose_unit, (Path(path), config, command, dict(read or {})), out_dir / f"{name}.json")
             for name, path in targets]
    summary = run_units(units, desc="diagnose", **job)
    results = [(json.loads(u.out.read_text()), u.out) for u in units if u.out.is_file()]
    rows = [diagnosis_row(r, out_dir / f"{r['bearing']}.md", path) for r, path in results]
    return summary, rows


def diagnose_unit(path: Path, config: CriticismConfig, command: str, read: dict, out: Path) -> None:
    """One bearing of :func:`diagnose_bearings` (an executor unit, run where a worker is)."""
    diagnose_bearing(path, config, out.parent, command=command, json_path=out, progress=False, **read)


def diagnosis_row(result: dict, report: Path, json_path: Path) -> dict:
    """The line ``probrul diagnose`` prints for one bearing, from its JSON (``Diagnosis.to_json``)."""
    gain = result["gain"] or {}
    return {"bearing": result["bearing"], "cause": result["cause"], "misfits": len(result["misfits"]),
            "delta_elpd": gain.get("delta_elpd"), "se": gain.get("se"), "report": str(report),
            "json": str(json_path)}
