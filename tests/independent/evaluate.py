"""``probrul diagnose`` and the blind envelope baseline on independent cases: the score table.

    python -m tests.independent.evaluate --seeds 0 --out reports/criticism-independent.md

Each case of ``standard_cases`` is diagnosed as a user would (``diagnose_bearing`` on the
native folder, rpm and load from the layout), with the settings given here, and by
``envelope_diagnosis``. A diagnosis is right when it names the case's ``effect`` ("none" for
nulls, "unexplained" for a defect outside the vocabulary, the first of a combination's effects
or any of them). The report lists every case, the two answers, the named estimate beside the
truth, and the seconds each took.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from probrul.inference.criticism import CriticismConfig, criticism_calibration
from probrul.pipeline.diagnose import diagnose_bearing
from tests.independent.envelope_baseline import envelope_diagnosis
from tests.independent.generator import standard_cases

# The effect each case hides, in diagnose's vocabulary; "ball" has no model extension yet.
ESTIMATES = {"slip": ("slip_ratio", "slip_ratio"), "extra_resonance": ("resonance_hz", "resonance_hz"),
             "growth_change": ("growth_factor", "growth_factor"), "dormant_onset": ("onset_time_min", "onset_time_min"),
             # the generator's shaft_1x_g is the line's amplitude at the last snapshot
             "shaft_modulation": ("shaft_1x_final_g", "shaft_1x_g")}


def right(effect: str, cause: str) -> bool:
    if effect == "outside":
        return cause == "unexplained"
    return cause in effect.split("+")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[0])
    p.add_argument("--magnitudes", nargs="+", default=["clear", "hard"])
    p.add_argument("--effects", nargs="+", default=None, help="only these cases' effects")
    p.add_argument("--particles", type=int, default=30)
    p.add_argument("--replicates", type=int, default=1000)
    p.add_argument("--max-steps", type=int, default=1)
    p.add_argument("--restarts", type=int, default=1)
    p.add_argument("--work", default="out/independent")
    p.add_argument("--out", required=True)
    p.add_argument("--from-json", default=None, metavar="FILE", help="only re-render the report of an earlier run's JSON")
    args = p.parse_args(argv)
    config = CriticismConfig(calibration=criticism_calibration(particles=args.particles), replicates=args.replicates,
                             max_steps=args.max_steps, restarts=args.restarts)
    command = " ".join(sys.argv[1:] if argv is None else argv)
    if args.from_json:
        rows = json.loads(Path(args.from_json).read_text())
        write_report(rows, Path(args.out), command=" ".join(command.replace(f"--from-json {args.from_json}", "").split()),
                     config=config)
        return 0
    cases = standard_cases(args.work, seeds=tuple(args.seeds), magnitudes=tuple(args.magnitudes))
    if args.effects:
        cases = [c for c in cases if c.effect in args.effects]
    rows = []
    for case in cases:
        start = time.perf_counter()
        d, _, _ = diagnose_bearing(case.path, config, Path(args.work) / "diagnose" / case.name, command="evaluate",
                                   progress=False)
        seconds = time.perf_counter() - start
        start = time.perf_counter()
        baseline = envelope_diagnosis(case.path, case.rpm)["cause"]
        rows.append({
            "case": case.name, "effect": case.effect, "cause": d.cause, "baseline": baseline,
            "right": right(case.effect, d.cause), "baseline_right": right(case.effect, baseline),
            "base_failing": len(d.misfits), "selected_failing": len(d.selected.failing), "checks": len(d.base.checks),
            "estimate": d.to_json()["estimate"], "misfits": [c.name for c in d.misfits], "steps": d.to_json()["steps"], "truth": case.truth, "seconds": seconds,
            "baseline_seconds": time.perf_counter() - start,
        })
        print(json.dumps({k: rows[-1][k] for k in ("case", "cause", "baseline", "base_failing", "selected_failing", "seconds")}), flush=True)
    write_report(rows, Path(args.out), command=command, config=config)
    return 0


def write_report(rows: list[dict], out: Path, *, command: str, config) -> None:
    n = len(rows)
    lines = [
        "# diagnose on independent cases",
        "",
        f"Regenerate: `python -m tests.independent.evaluate {command}` (on 2 cores 60-100 s a case at 300 particles and one filter per model)",
        "",
        f"Cases: `tests/independent/generator.py` (impulse trains through modes probrul is not told, on real healthy "
        f"PRONOSTIA snapshots; not probrul's simulator). diagnose: rig `{config.calibration.rig}`, "
        f"{config.calibration.particles} particles, {config.replicates} replicates, forward selection of at most "
        f"{config.max_steps} step(s), {config.restarts} filter(s) per model. Baseline: `tests/independent/envelope_baseline.py` (fixed thresholds).",
        "",
        f"**Right: diagnose {sum(r['right'] for r in rows)} of {n}, baseline {sum(r['baseline_right'] for r in rows)} of {n}.** "
        f"Nulls answered none: diagnose {sum(r['cause'] == 'none' for r in rows if r['effect'] == 'none')} of "
        f"{sum(r['effect'] == 'none' for r in rows)}.",
        "",
        "| case | hidden | diagnose | baseline | base checks failing | selected failing | estimate (truth) | s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        key = ESTIMATES.get(r["cause"])
        est = ""
        if key and key[0] in r["estimate"]:
            truth = r["truth"].get(key[1])
            est = f"{r['estimate'][key[0]]:.4g} ({truth:.4g})" if isinstance(truth, (int, float)) else f"{r['estimate'][key[0]]:.4g}"
        lines.append(f"| {r['case']} | {r['effect']} | {r['cause']}{' ✓' if r['right'] else ''} | {r['baseline']}"
                     f"{' ✓' if r['baseline_right'] else ''} | {r['base_failing']}/{r['checks']} | {r['selected_failing']} "
                     f"| {est} | {r['seconds']:.0f} |")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    out.with_suffix(".json").write_text(json.dumps(rows, indent=1, default=float) + "\n")


if __name__ == "__main__":
    raise SystemExit(main())
