"""The FPT story, ``probrul fpt --report``: every bearing's first prediction time under the rule and
under its neighbours (how much the FPT depends on each choice), how its record's end meets its rig's
failure criterion (``Rig.failure_check``: the other end of the life that RUL counts down to), then
``reports/fpt.md``."""

from __future__ import annotations

import os
import sys
from dataclasses import replace
from pathlib import Path

from tqdm.auto import tqdm

from probrul.config.bearing import FailureCheck, dataset_rig
from probrul.data.fpt import FptResult, FptRule, detect_fpt
from probrul.data.readers import DEFAULT_WINDOW, bearing_paths, load_bearing
from probrul.reports._common import check_output_file
from probrul.reports.fpt import write_fpt_report


def sensitivity_rules(rule: FptRule) -> dict[str, FptRule]:
    """Rules one step away from ``rule``, to show how much the FPT depends on each choice."""
    return {
        f"run_length={rule.run_length - 1}": replace(rule, run_length=max(1, rule.run_length - 1)),
        f"run_length={rule.run_length + 2}": replace(rule, run_length=rule.run_length + 2),
        f"k_sigma={rule.k_sigma + 1:g}": replace(rule, k_sigma=rule.k_sigma + 1),
        "channel=v" if rule.channel == "h" else "channel=h": replace(rule, channel="v" if rule.channel == "h" else "h"),
    }


def fpt_report(
    data_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    command: str,
    rule: FptRule = FptRule(),
    plots: bool = True,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    progress: bool = True,
    layout=None,
    geometry=None,
) -> list[FptResult]:
    """FPTs of the bearings under ``data_path`` and the report at ``out``; each bearing is loaded
    once for all rules. Returns the FPT of each bearing under ``rule``.

    ``out`` is checked before any bearing is read (OutputError); ``progress``: a bar on stderr.
    """
    check_output_file(out, "--report")
    variants = sensitivity_rules(rule)
    results: list[FptResult] = []
    variant_fpts: list[dict[str, float | None]] = []
    failures: list[FailureCheck | None] = []
    paths = bearing_paths(data_path, layout=layout, geometry=geometry)
    for _, path in tqdm(paths, desc="fpt: bearings", unit="bearing", disable=not progress, leave=False):
        record = load_bearing(path, rpm=rpm, load_n=load_n, window=window, layout=layout, geometry=geometry)
        results.append(detect_fpt(record, rule))
        variant_fpts.append({label: detect_fpt(record, r).fpt_min for label, r in variants.items()})
        rig = dataset_rig(record.dataset)
        failures.append(None if rig is None else rig.failure_check(record))
        del record
    if progress and plots:
        print(f"fpt: writing {out} and {len(results)} kurtosis plot(s)", file=sys.stderr, flush=True)
    write_fpt_report(results, variant_fpts, Path(out), command=command, rule=rule, plots=plots, failures=failures)
    return results
