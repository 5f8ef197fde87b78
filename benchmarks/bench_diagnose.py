"""Wall time of ``probrul diagnose`` at its defaults (learned rig, every extension, two steps).

    python benchmarks/bench_diagnose.py [--write reports/benchmarks.md]

Two records: a 100-minute independent case (``tests/independent/generator.py``: an outer-race
defect on real healthy PRONOSTIA snapshots, one snapshot a minute) and the real Bearing3_1 at a
cadence that gives 40 calibrated snapshots. The baseline, in the same process, is the base model's
calibration and checks alone (``--extensions ""``), which every diagnosis pays first; the ratio
says what the search over extensions costs on top.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from probrul.data.readers import find_bearing, load_bearing, resolve_data_path  # noqa: E402
from probrul.inference.criticism import CriticismConfig, criticism_calibration  # noqa: E402
from probrul.pipeline.diagnose import diagnose  # noqa: E402
from tests.independent.generator import write_case  # noqa: E402


def _seconds(record, config) -> tuple[float, str]:
    start = time.perf_counter()
    d = diagnose(record, config, progress=False)
    return time.perf_counter() - start, d.cause


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", default=None)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        case = write_case(tmp, "bench", effect="none", seed=7, n_snapshots=100, spacing_s=60.0)
        independent = load_bearing(case.path)
    real = load_bearing(find_bearing(resolve_data_path(None), "Bearing3_1"))
    records = {
        "100-min independent case, 100 snapshots": (independent, 60.0),
        "Bearing3_1 (86 min), 40 snapshots": (real, float(round(real.t_s[-1] / 40 / 10) * 10)),
    }
    lines = ["| record | base model alone | diagnose (defaults) | ratio | cause | goal |", "|---|---|---|---|---|---|"]
    goals = {"100-min independent case, 100 snapshots": 120.0, "Bearing3_1 (86 min), 40 snapshots": 600.0}
    for label, (record, cadence) in records.items():
        config = CriticismConfig(calibration=criticism_calibration(cadence_s=cadence))
        base, _ = _seconds(record, replace(config, extensions=()))
        full, cause = _seconds(record, config)
        goal = goals[label]
        lines.append(f"| {label} | {base:.0f} s | {full:.0f} s | {full / base:.1f}x | {cause} | <= {goal:.0f} s: "
                     f"{'met' if full <= goal else 'missed'} |")
    cal = config.calibration
    lines += ["", f"Load average {os.getloadavg()[0]:.1f} when measured; 2 cores, {cal.particles} particles, "
              f"{cal.ensemble} members (diagnose's defaults)."]
    from benchmarks_common import publish

    publish("\n".join(lines), args.write, "Diagnose", "bench_diagnose.py")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
