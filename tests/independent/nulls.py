"""The base model on independent null cases: does it pass every check where nothing is hidden?

    python -m tests.independent.nulls --seeds 1 2 3 4 5 --out reports/criticism-nulls.md

Each null of ``tests/independent/generator.py`` (an outer-race defect and nothing else, on real
healthy PRONOSTIA snapshots) is fitted by the base model at ``diagnose``'s defaults; a null is
passed when no check fails, which is when ``diagnose`` answers ``none``.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from probrul.data.readers import load_bearing, resolve_data_path
from probrul.inference.criticism import CriticismConfig, fit_model
from tests.independent.generator import MAGNITUDES, write_case


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    config = CriticismConfig()
    rows = []
    for magnitude in MAGNITUDES:
        for seed in args.seeds:
            with tempfile.TemporaryDirectory() as work:
                case = write_case(work, f"none_{magnitude}_s{seed}", effect="none", magnitude=magnitude, seed=seed,
                                  data_root=resolve_data_path(None))
                start = time.perf_counter()
                fit = fit_model(load_bearing(case.path), "base", config, progress=False)
                rows.append({"magnitude": magnitude, "seed": seed, "source": case.truth["source"],
                             "failing": list(fit.failing), "checks": len(fit.checks),
                             "seconds": time.perf_counter() - start})
            print(json.dumps(rows[-1]), flush=True)
    passed = sum(not r["failing"] for r in rows)
    lines = [
        "# The base model on independent nulls",
        "",
        f"Regenerate: `python -m tests.independent.nulls --seeds {' '.join(map(str, args.seeds))} --out {args.out}` "
        "(about 7 s per null on 2 cores)",
        "",
        f"Base model at `diagnose`'s defaults ({config.calibration.particles} particles, rig "
        f"`{config.calibration.rig}`, response `{config.calibration.response}`, {config.replicates} replicates) on "
        "the nulls of `tests/independent/generator.py`. A null with no failing check is answered `none`.",
        "",
        f"**Every check passed on {passed} of {len(rows)} nulls.**",
        "",
        "| magnitude | seed | source | failing | checks failing | s |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['magnitude']} | {r['seed']} | {r['source']} | {len(r['failing'])}/{r['checks']} | "
                     f"{', '.join(r['failing'])} | {r['seconds']:.0f} |")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
