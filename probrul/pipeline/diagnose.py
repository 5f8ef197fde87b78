"""The diagnose story, ``probrul diagnose``: model criticism of one bearing's record.

::

    record ──fit_model(base)──> checks ──any misfit──> fit_model(each extension) ──gain──> decide
        ──probrul.reports.criticism──> DIR/<bearing>.md, DIR/<bearing>/*.png, the JSON

The checks, the gains and the decision rule are ``probrul.inference.criticism``'s.
"""

from __future__ import annotations

import os
from pathlib import Path

from probrul.data.readers import DEFAULT_WINDOW, load_bearing
from probrul.data.record import BearingRecord
from probrul.inference.criticism import CriticismConfig, Diagnosis, ModelFit, decide, fit_model, gain
from probrul.reports._common import check_output_dir, check_output_file
from probrul.reports.criticism import write_diagnosis, write_json


def diagnose(record: BearingRecord, config: CriticismConfig = CriticismConfig(), *, progress: bool = True) -> Diagnosis:
    """Calibrate the base model and the extensions on ``record``, check them, pick the cause.

    Raises:
        DataError, CalibrationError: from ``calibrate``.
    """
    base = fit_model(record, "base", config, progress=progress)
    candidates: dict[str, ModelFit] = {}
    if base.failing or config.always_fit_extensions:
        for name in config.extensions:
            candidates[name] = fit_model(record, name, config, progress=progress)
    gains = {name: gain(base, fit) for name, fit in candidates.items()}
    cause = decide(base, candidates, gains, gain_se=config.gain_se)
    return Diagnosis(record.bearing, cause, base, candidates, gains, config)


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
