"""Wall time of one calibration update (N particles x T ensemble members) on real data.

    python benchmarks/bench_calibration.py [--particles 100] [--ensemble 5] [--write reports/benchmarks.md]

One update = simulate N x T snapshots of 0.1 s, add measurement noise, summarise, weigh: the
work between two PRONOSTIA snapshots (10 s apart). The baseline, in the same process, runs the
same N x T simulations one call each on one thread, as a straightforward loop would. The same
update on the rig learned from the record's first 9 min (``rig = "learned"``: the defect response
through the learned path, over measured healthy snapshots) is timed beside it.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numba
import numpy as np
import torch

from probrul.data.readers import find_bearing, load_bearing, resolve_data_path
from probrul.inference.calibrate import CalibrationConfig, SimulatorLikelihood, select_snapshots
from probrul.inference.rig import learn_rig
from probrul.models.dynamics import simulate_batch
from probrul.models.likelihood import snapshot_summaries


def _update_seconds(likelihood, state, obs) -> float:
    """Best of five timed updates, after one that compiles or loads the numba cache."""
    likelihood(state, obs, 0)
    times = []
    for t in range(5):
        t0 = time.perf_counter()
        likelihood(state, obs, t)
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--particles", type=int, default=100)
    parser.add_argument("--ensemble", type=int, default=5)
    parser.add_argument("--bearing", default="Bearing1_1")
    parser.add_argument("--write", default=None)
    args = parser.parse_args(argv)

    record = load_bearing(find_bearing(resolve_data_path(None), args.bearing))
    cfg = CalibrationConfig(particles=args.particles, ensemble=args.ensemble)
    idx = select_snapshots(record, cfg.cadence_s)
    k = idx[len(idx) // 2]
    obs = snapshot_summaries(record.h[k], record.v[k], fs_hz=record.fs_hz, rpm=record.rpm, geometry=record.geometry)
    like = SimulatorLikelihood(record, cfg, noise_g=(0.4, 0.4), summary_sd=np.full(obs.shape, 0.1))
    rng = np.random.default_rng(0)
    n = args.particles
    state = {
        "width_um": torch.as_tensor(rng.uniform(100, 1500, n)),
        "depth_um": torch.as_tensor(rng.uniform(5, 40, n)),
        "stage": torch.as_tensor(rng.integers(0, 2, n)),
    }
    update = _update_seconds(like, state, obs)
    learned_cfg = CalibrationConfig(particles=args.particles, ensemble=args.ensemble, rig="learned")
    learned = SimulatorLikelihood(record, learned_cfg, noise_g=(0.4, 0.4), summary_sd=np.full(obs.shape, 0.1),
                                  rig=learn_rig(record, 9 * 60.0))
    learned_state = {**state, "channel_gain_h": torch.as_tensor(rng.uniform(0.5, 2.0, n))}
    update_learned = _update_seconds(learned, learned_state, obs)

    # Baseline: the same simulations, one call per particle and member, one thread.
    members = like.members
    t0 = time.perf_counter()
    for i in range(n):
        for j in range(args.ensemble):
            simulate_batch(
                record.geometry, rpm=record.rpm, load_n=record.load_n, location=cfg.location,
                stage=bool(state["stage"][i] == 1), width_m=float(state["width_um"][i]) * 1e-6,
                depth_m=float(state["depth_um"][i]) * 1e-6, n_samples=record.h.shape[1],
                mech_overrides={key: v[j] for key, v in members.items()}, n_threads=1,
            )
    serial = time.perf_counter() - t0

    lines = [
        f"| path | one update ({n} particles x {args.ensemble} members) | ratio |",
        "|---|---|---|",
        f"| one simulate call per particle and member, 1 thread | {serial:.2f} s | 1x |",
        f"| batched update, {numba.get_num_threads()} threads (SimulatorLikelihood) | {update:.2f} s | {serial / update:.1f}x |",
        f"| batched update on the learned rig (path + measured background) | {update_learned:.2f} s | {serial / update_learned:.1f}x |",
        "",
        f"Load average {os.getloadavg()[0]:.1f} when measured. Goal: one update <= 2 s on 2 cores (PRONOSTIA snapshots are 10 s apart): "
        f"{'met' if update <= 2 else 'missed'} on the paper's rig, {'met' if update_learned <= 2 else 'missed'} on the learned one "
        f"(the learned path costs {update_learned / update:.2f}x the paper's update). Kernel goal: one update <= 0.3 s: "
        f"{'met' if update <= 0.3 else 'missed'} ({update:.2f} s).",
    ]
    from benchmarks_common import publish

    publish("\n".join(lines), args.write, "Calibration update", "bench_calibration.py")
    return 0


if __name__ == "__main__":
    sys.exit(main())
