"""Cost of a physics-RUL forward run (``probrul.inference.physics_rul.passage_times``) against the
same eq. 14 steps at torch's default thread count, in this process.

    python benchmarks/bench_physics_rul.py [--paths 200] [--steps 400] [--repeat 3] [--write reports/benchmarks.md]

A forward run is many eq. 14 steps (``DamageStateModel.transition``) on a few hundred paths, each
op a few microseconds of work; `probrul predict --method physics|stack` makes thousands of them.
Rows, best of ``--repeat`` (ms per step):

- eq. 14 steps at N threads: ``transition`` alone, torch at the thread count it started with
  (one per core), the baseline;
- eq. 14 steps at 1 thread: the same with ``torch.set_num_threads(1)``;
- passage_times: the whole forward run (steps, the response look-up and the threshold bookkeeping),
  which runs torch on one thread itself, called with torch at N threads.

The ratio baseline / passage_times is what the forward run gains from its one thread even though
it does more per step. A busy machine widens it (other processes take the second core the second
thread waits for), so run it alone.
"""

from __future__ import annotations

import argparse
import platform
import time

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--paths", type=int, default=200)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--write", default=None, help="put the section in this markdown file")
    args = parser.parse_args()

    damage = DamageStateModel(noise_scale=0.1, rate_walk=0.02, jump_rate=1e-3, max_width_um=6000.0, max_depth_um=1750.0)
    state = _state(args.paths)
    threads = torch.get_num_threads()

    def steps_only():
        s = {k: torch.as_tensor(v) for k, v in state.items()}
        for t in range(1, args.steps + 1):
            s = damage.transition(s, 1.0, t)

    def forward():
        passage_times(state, damage, _response(), dt_min=1.0, horizon_min=float(args.steps))

    forward()  # first-call costs (the interpolator, torch's lazy init) out of the timings
    base = _best_ms_per_step(steps_only, args.steps, args.repeat)
    torch.set_num_threads(1)
    single = _best_ms_per_step(steps_only, args.steps, args.repeat)
    torch.set_num_threads(threads)
    run = _best_ms_per_step(forward, args.steps, args.repeat)
    assert torch.get_num_threads() == threads, "passage_times must restore the caller's thread count"

    text = "\n".join([
        f"{args.paths} paths, {args.steps} steps of 1 min, best of {args.repeat}; torch {torch.__version__}, "
        f"{threads} threads by default, {platform.processor() or platform.machine()}",
        "",
        "| run | ms per step |",
        "|---|---|",
        f"| eq. 14 steps at {threads} threads (baseline) | {base:.3f} |",
        "| eq. 14 steps at 1 thread | " + f"{single:.3f} |",
        f"| passage_times (one thread inside), called at {threads} | {run:.3f} |",
        "",
        f"baseline / passage_times: **{base / run:.1f}x**; steps at {threads} threads / at 1: {base / single:.1f}x",
    ])
    publish(text, args.write, "Physics RUL forward run: torch threads", "bench_physics_rul.py")


if __name__ == "__main__":
    main()
