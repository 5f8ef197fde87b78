"""Cost of a physics-RUL forward run (``probrul.inference.physics_rul.passage_times``) against the
same eq. 14 steps at torch's default thread count, in this process.

    python benchmarks/bench_physics_rul.py [--paths 200] [--steps 400] [--repeat 3] [--busy 1] [--write reports/benchmarks.md]

A forward run is many eq. 14 steps (``DamageStateModel.transition``) on a few hundred paths, each
op a few microseconds of work; `probrul predict --method physics|stack` makes thousands of them.
Rows, best of ``--repeat`` (ms per step):

- eq. 14 steps at N threads: ``transition`` alone, torch at the thread count it started with
  (one per core), the baseline;
- eq. 14 steps at 1 thread: the same with ``torch.set_num_threads(1)``;
- passage_times: the whole forward run (steps, the response look-up and the threshold bookkeeping),
  which runs torch on one thread itself, called with torch at N threads.

The ratio baseline / passage_times weighs the one thread against what passage_times does beyond
the steps (below 1: the look-ups and bookkeeping cost more than the thread saves). Each is timed twice: on a quiet machine, then with ``--busy`` processes
spinning beside it (as when a second job or a Dask worker holds a core): a second thread then waits
for a core that is not free.
"""

from __future__ import annotations

import argparse
import platform
import subprocess
import sys
import time
from contextlib import contextmanager

import numpy as np
import torch

from benchmarks_common import publish
from probrul.inference.physics_rul import FailureResponse, passage_times
from probrul.models.damage import DamageStateModel


def _state(n: int) -> dict[str, np.ndarray]:
    # Slow growth from a small crack, so no path reaches the caps within the steps timed.
    return {"width_um": np.full(n, 50.0), "depth_um": np.full(n, 2.0), "stage": np.zeros(n, dtype=np.int64),
            "width_rate": np.full((n, 2), 0.5), "depth_rate": np.full((n, 2), 0.05)}


def _response() -> FailureResponse:
    lw = np.linspace(np.log(5.0), np.log(6000.0), 20)
    ld = np.linspace(np.log(0.5), np.log(1750.0), 10)
    return FailureResponse(lw, ld, np.broadcast_to(lw[None, :, None] - np.log(100.0), (2, 20, 10)).copy())


def _best_ms_per_step(run, steps: int, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        run()
        best = min(best, time.perf_counter() - t0)
    return 1e3 * best / steps


@contextmanager
def _busy(n: int):
    """``n`` processes spinning on the CPU for the block."""
    spinners = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(n)]
    try:
        time.sleep(0.5)
        yield
    finally:
        for p in spinners:
            p.kill()
            p.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=200)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--busy", type=int, default=1, help="spinning processes of the second timing")
    parser.add_argument("--write", default=None, help="put the section in this markdown file")
    args = parser.parse_args()

    damage = DamageStateModel(noise_scale=0.1, rate_walk=0.02, jump_rate=1e-3, max_width_um=6000.0, max_depth_um=1750.0)
    state = _state(args.paths)
    threads = torch.get_num_threads()

    def steps_only():
        s = {k: torch.as_tensor(v) for k, v in state.items()}
        for t in range(1, args.steps + 1):
            s = damage.transition(s, 1.0, t)

    response = _response()

    def forward():
        passage_times(state, damage, response, dt_min=1.0, horizon_min=float(args.steps))

    forward()  # first-call costs (the interpolator, torch's lazy init) out of the timings

    def timings() -> tuple[float, float, float]:
        base = _best_ms_per_step(steps_only, args.steps, args.repeat)
        torch.set_num_threads(1)
        single = _best_ms_per_step(steps_only, args.steps, args.repeat)
        torch.set_num_threads(threads)
        run = _best_ms_per_step(forward, args.steps, args.repeat)
        assert torch.get_num_threads() == threads, "passage_times must restore the caller's thread count"
        return base, single, run

    quiet = timings()
    with _busy(args.busy):
        loaded = timings()

    rows = []
    for label, (base, single, run) in (("quiet", quiet), (f"{args.busy} busy process(es) beside it", loaded)):
        rows += [f"| {label} | {base:.3f} | {single:.3f} | {run:.3f} | {base / run:.1f}x | {base / single:.1f}x |"]
    text = "\n".join([
        f"{args.paths} paths, {args.steps} steps of 1 min, best of {args.repeat}; torch {torch.__version__}, "
        f"{threads} threads by default, {platform.processor() or platform.machine()}; ms per step",
        "",
        f"| machine | eq. 14 steps at {threads} threads (baseline) | at 1 thread | passage_times (one thread inside) "
        f"| baseline / passage_times | {threads} threads / 1 |",
        "|---|---|---|---|---|---|",
        *rows,
    ])
    publish(text, args.write, "Physics RUL forward run: torch threads", "bench_physics_rul.py")


if __name__ == "__main__":
    main()
