"""Wall time and peak memory of one `probrul fit` of a task, with and without its calibrations cached.

    python benchmarks/bench_fit.py [--task tasks/F1.toml] [--variant full] [--cache out/cache]
                                   [--threads 2] [--once | --clean] [--write reports/benchmarks.md]

Goals (the issues): one task fit with cached calibration in <= 5 min on 2 cores, peak memory
<= 4 GB; with ``--clean``, a fit as on a clean checkout (an empty calibration cache and an empty
numba cache, so every calibration and every compilation is in its time) of F6 in <= 30 min.
Each fit runs in its own process (so each peak RSS, ``resource.getrusage``, is its own): the first
fills the cache where it lacks a calibration (its time then includes them), the second reads it.
Both print the stage timings of metrics.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

GOAL_S = 300.0
GOAL_CLEAN_S = 1800.0
GOAL_GB = 4.0

_CHILD = """
import json, resource, sys, time
import torch
torch.set_num_threads({threads})
from probrul.config import load_task, override_task
from probrul.pipeline.fit import fit_task
t0 = time.perf_counter()
task = override_task(load_task({task!r}), variant={variant!r})
result = fit_task(task, {out!r}, cache_dir={cache!r}, progress=False)
wall = time.perf_counter() - t0
peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20  # KiB on Linux
cached = [c["cached"] for c in result.metrics.get("calibrations", {{}}).values()]
print(json.dumps(dict(wall_s=wall, peak_gb=peak_gb, cached=cached, timings=result.metrics["timings_s"],
                      degenerate=result.metrics["degenerate"])))
"""


def _run(args, out: Path, cache: str, env: dict | None = None) -> dict:
    code = _CHILD.format(threads=args.threads, task=args.task, variant=args.variant, out=str(out), cache=cache)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False,
                          env=None if env is None else {**os.environ, **env})
    if proc.returncode != 0:
        raise SystemExit(f"the fit failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="tasks/F1.toml")
    parser.add_argument("--variant", default="full")
    parser.add_argument("--cache", default="out/cache", help="calibration cache (default out/cache)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads")
    parser.add_argument("--write", default=None, help="replace this benchmark's section of a markdown file")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--once", action="store_true",
                      help="one fit only, for a cache that already holds every calibration of the task")
    mode.add_argument("--clean", action="store_true",
                      help="one fit with an empty calibration cache and an empty numba cache (ignores --cache)")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        if args.clean:
            runs = [_run(args, Path(tmp) / "first", str(Path(tmp) / "cache"), {"NUMBA_CACHE_DIR": str(Path(tmp) / "numba")})]
        else:
            runs = [_run(args, Path(tmp) / "first", args.cache)]
            if not args.once:
                runs.append(_run(args, Path(tmp) / "second", args.cache))
    if args.once and not all(runs[0]["cached"]):
        raise SystemExit("--once needs every calibration of the task in the cache; run without it first")
    if args.clean:
        r = runs[0]
        ok = r["wall_s"] <= GOAL_CLEAN_S and r["peak_gb"] <= GOAL_GB
        title, lines = "probrul fit from a clean checkout", [
            f"- {args.task}, no calibration cached and numba compiling: {r['wall_s'] / 60:.1f} min, peak RSS "
            f"{r['peak_gb']:.2f} GB, {len(r['cached'])} calibrations made; stages (s): {r['timings']}",
            f"- goal: <= {GOAL_CLEAN_S / 60:.0f} min and peak <= {GOAL_GB:g} GB: {'met' if ok else 'NOT met'}"]
    else:
        labels = ["cached calibration"] if args.once else ["first run (fills the cache)", "second run (cached calibration)"]
        title, lines = "probrul fit", []
        for label, r in zip(labels, runs):
            lines.append(f"- {label}: {r['wall_s']:.1f} s, peak RSS {r['peak_gb']:.2f} GB, "
                         f"{sum(r['cached'])}/{len(r['cached'])} calibrations from the cache; stages (s): {r['timings']}")
        ok = runs[-1]["wall_s"] <= GOAL_S and max(r["peak_gb"] for r in runs) <= GOAL_GB
        lines.append(f"- goal: cached fit <= {GOAL_S:.0f} s and peak <= {GOAL_GB:g} GB: {'met' if ok else 'NOT met'}")
    lines[-1] += f" ({args.threads} torch thread(s); load average {os.getloadavg()[0]:.1f} at the end)"
    body = "\n".join(lines)
    print(f"{args.task} variant {args.variant}\n{body}")
    if args.write:
        from benchmarks_common import replace_section

        command = "python benchmarks/bench_fit.py " + " ".join(argv if argv is not None else sys.argv[1:])
        replace_section(args.write, title, command.strip(), body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
