"""Speed of the numba 5-DOF simulator against scipy's solve_ivp at matched accuracy.

    python benchmarks/bench_simulator.py [--write reports/benchmarks.md]

Case: PRONOSTIA bearing, 1800 rpm, 4000 N, outer-race spall 1 mm x 20 um, one 0.1 s snapshot
(2560 samples at 25.6 kHz). Every number is a ratio or a time measured in this process.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time

import numba
import numpy as np
from scipy.integrate import solve_ivp

from probrul.bearings import get_bearing
from probrul.models import dynamics

FS = 25600.0
CASE = dict(rpm=1800.0, load_n=4000.0, location="outer", stage="spall", width_m=1e-3, depth_m=20e-6)
N_SAMPLES = 2560
BATCH = 100
UPDATE_BATCH = 500  # one calibration update: 100 particles x 5 ensemble members


def best_of(fn, repeat=5):
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def rel_error(x, ref):
    return float(np.max(np.linalg.norm(x - ref, axis=-1) / np.linalg.norm(ref, axis=-1)))


def solve_ivp_signal(geometry, rtol):
    prep = dynamics._prepare(geometry, mech_overrides=None, load_share=1.0, defect_angle_rad=None, **CASE)
    f = dynamics.rhs_single(prep)
    t = np.arange(N_SAMPLES) / FS
    sol = solve_ivp(f, (0, t[-1]), prep.y0[:, 0], method="RK45", t_eval=t, rtol=rtol, atol=rtol * 1e-6)
    acc = np.array([f(ti, yi) for ti, yi in zip(t, sol.y.T)])
    return np.stack([acc[:, 7], acc[:, 9]]) / dynamics.GRAVITY


def flops_per_particle_step(n_balls: int) -> int:
    """Floating-point operations of one RK4 step for one particle, counted from the kernel.

    Per right-hand side: per ball 20 (sin(span - psi) 3, eta 3, delta 5, sqrt and K delta^1.5 3,
    force components 4, and the shared ball rotation 8 amortised over the batch, counted as 2),
    plus 45 for eq. 6 itself. Four right-hand sides and 10 x 10 for the RK4 combinations.
    """
    rhs = 20 * n_balls + 45
    return 4 * rhs + 100


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", default=None, help="also write the table to this markdown file")
    parser.add_argument("--peak-gflops", type=float, default=None, help="machine peak (GFLOP/s) for the floor")
    args = parser.parse_args(argv)

    geometry = get_bearing("femto")
    sim = lambda **kw: dynamics.simulate_batch(geometry, n_samples=N_SAMPLES, settle_s=0.0, **CASE, **kw)  # noqa: E731
    sim(n_threads=1)  # compile (or load the cache) outside the timings

    ref = dynamics.simulate_batch(geometry, n_samples=N_SAMPLES, settle_s=0.0, substeps=40, **CASE)[0]
    ours = sim()[0]
    err_ours = rel_error(ours, ref)
    # The batch path takes another loop (ball-major, see dynamics._contact_forces_shared).
    err_batch = rel_error(dynamics.simulate_batch(
        geometry, n_samples=N_SAMPLES, settle_s=0.0, **{**CASE, "width_m": np.full(BATCH, CASE["width_m"])}
    )[0], ref)

    # Loosest solve_ivp tolerance whose error is no worse than ours.
    matched = None
    for rtol in (1e-5, 1e-6, 1e-7, 1e-8, 1e-9):
        x = solve_ivp_signal(geometry, rtol)
        if rel_error(x, ref) <= err_ours:
            matched = (rtol, rel_error(x, ref))
            break
    if matched is None:
        print("solve_ivp did not reach our accuracy at rtol 1e-9", file=sys.stderr)
        return 1
    t_ivp = best_of(lambda: solve_ivp_signal(geometry, matched[0]), repeat=1)

    t_one = best_of(lambda: sim(n_threads=1))
    widths = np.linspace(0.2e-3, 2e-3, BATCH)
    batch = lambda n_threads: dynamics.simulate_batch(  # noqa: E731
        geometry, n_samples=N_SAMPLES, settle_s=0.0, **{**CASE, "width_m": widths}, n_threads=n_threads
    )
    batch(1)
    t_batch1 = best_of(lambda: batch(1)) / BATCH
    t_batch = best_of(lambda: batch(None)) / BATCH
    update_widths = np.linspace(0.2e-3, 2e-3, UPDATE_BATCH)
    t_update = best_of(lambda: dynamics.simulate_batch(
        geometry, n_samples=N_SAMPLES, settle_s=0.0, **{**CASE, "width_m": update_widths}
    )) / UPDATE_BATCH
    threads = numba.get_num_threads()

    steps = N_SAMPLES * dynamics.DEFAULT_SUBSTEPS
    flops = flops_per_particle_step(geometry.n_balls) * steps
    # 2 AVX2 FMA units x 4 doubles x 2 flops per core-cycle at an assumed 3 GHz unless given.
    peak = args.peak_gflops or threads * 3.0 * 16
    floor_s = flops / (peak * 1e9)

    rows = [
        ("solve_ivp RK45, 1 particle", t_ivp, f"rtol {matched[0]:g}, error {matched[1]:.2e}"),
        ("numba RK4, 1 particle, 1 thread", t_one, f"error {err_ours:.2e}"),
        (f"numba RK4, batch {BATCH}, 1 thread (per particle)", t_batch1, ""),
        (f"numba RK4, batch {BATCH}, {threads} threads (per particle)", t_batch, f"error {err_batch:.2e}"),
        (f"numba RK4, batch {UPDATE_BATCH} (one calibration update), {threads} threads (per particle)", t_update, ""),
        ("arithmetic floor (per particle)", floor_s, f"{flops / 1e6:.1f} Mflop at {peak:.0f} GFLOP/s"),
    ]
    lines = [
        "| path | time per 0.1 s snapshot | vs solve_ivp | note |",
        "|---|---|---|---|",
    ]
    for name, t, note in rows:
        lines.append(f"| {name} | {t * 1e3:.3f} ms | {t_ivp / t:.0f}x | {note} |")
    summary = [
        f"Load average {os.getloadavg()[0]:.1f} when measured (other work on the machine slows every row). Machine: {platform.processor() or platform.machine()}, {threads} numba threads, "
        f"numba {numba.__version__}, Python {platform.python_version()}.",
        f"Internal step 1/{int(FS * dynamics.DEFAULT_SUBSTEPS)} s; error = relative L2 against 1/{int(FS * 40)} s.",
        f"The batch path runs at {t_ivp / t_batch:.0f}x solve_ivp per particle and at "
        f"{floor_s / t_batch * 100:.0f}% of the floor (batch {BATCH}), {floor_s / t_update * 100:.0f}% (batch {UPDATE_BATCH}); "
        "goal >= 35%. The floor counts every ball's contact; the kernel skips the balls outside the load zone.",
    ]
    text = "\n".join(lines + [""] + summary)
    print(text)
    if args.write:
        from benchmarks_common import replace_section

        replace_section(args.write, "Simulator", f"python benchmarks/bench_simulator.py --write {args.write}", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
