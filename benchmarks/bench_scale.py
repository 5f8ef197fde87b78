"""Short calibrations run serially in this process against `--scheduler local` with 2 workers.

    python benchmarks/bench_scale.py [--units 8] [--workers 2] [--minutes 12] [--particles 8] [--ensemble 2]
        [--updates 12] [--samples 1280] [--preset criticism] [--write reports/benchmarks.md]

The baseline, in the same process, is ``--scheduler serial`` (today's in-process path, numba on
every core), after one warm-up calibration so that neither side pays for imports or JIT loads
inside its timing. Prints the speed-up over the baseline of a cold ``local`` job (cluster start,
workers importing probrul, shutdown: what one `probrul calibrate` pays) and of a job on a warm
cluster; the overhead per unit (worker-seconds of the warm job not spent inside a unit, per unit);
the bytes each unit ships (its pickled task); and the peak resident memory of each worker.
``--preset criticism`` calibrates as a task's ``[calibration] preset = "criticism"`` does (diagnose's
settings: the learned rig, the linear response), whose time goes to single-threaded summaries
rather than to numba's threaded kernel.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path


def main(argv=None) -> int:
    # imported here: the cluster's workers start by importing this script, and should not pay for probrul twice
    import dataclasses
    import uuid

    import cloudpickle
    import numba
    from distributed import Client

    from probrul.config import CalibrationConfig
    from probrul.config.calibration import PRESETS
    from probrul.data.readers import bearing_targets
    from probrul.data.record import write_npz
    from probrul.pipeline import calibrate as story
    from probrul.pipeline.executor import Unit, local_cluster, run_unit, run_units
    from probrul.pipeline.simulate import simulate_life

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--units", type=int, default=8, help="calibrations (default 8)")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--minutes", type=float, default=12.0, help="length of each simulated life (min)")
    parser.add_argument("--particles", type=int, default=8)
    parser.add_argument("--ensemble", type=int, default=2, help="reference models per particle")
    parser.add_argument("--updates", type=int, default=12, help="snapshots calibrated per life")
    parser.add_argument("--samples", type=int, default=1280, help="samples per snapshot")
    parser.add_argument("--preset", choices=("default", "criticism"), default="default",
                        help="the calibration settings: CalibrationConfig's defaults, or diagnose's")
    parser.add_argument("--write", default=None)
    args = parser.parse_args(argv)

    root = Path(tempfile.mkdtemp(prefix="bench_scale-"))
    for k in range(args.units + 1):  # one more for the warm-up
        # a learned rig is learned from a healthy start: there, each defect initiates at half its life
        effects = [f"dormant_onset={args.minutes / 2:g}"] if args.preset == "criticism" else None
        life = simulate_life(minutes=args.minutes, n_samples=args.samples, seed=k, effects=effects, progress=False)
        write_npz(dataclasses.replace(life, bearing=f"Bearing1_{k + 1}"), root / "data" / f"Bearing1_{k + 1}.npz")
    targets = bearing_targets([root / "data"])
    warm, targets = targets[:1], targets[1:]
    settings = dict(particles=args.particles, ensemble=args.ensemble, max_snapshots=args.updates)
    config = PRESETS["criticism"](**settings) if args.preset == "criticism" else CalibrationConfig(**settings)

    def job(name: str, scheduler: str, **options):
        # the units `probrul calibrate` runs, timed without its table of the netCDFs read back at the end
        units = [Unit(bearing, story.calibrate_unit, (Path(path), config, {}), root / name / f"{bearing}.nc")
                 for bearing, path in targets]
        start = time.perf_counter()
        summary = run_units(units, scheduler=scheduler, progress=False, **options)
        wall = time.perf_counter() - start
        if summary.failed or len(summary.done) != args.units:
            raise SystemExit(f"{name}: {summary.line()}: {summary.failed}")
        return wall, summary

    warmed, _ = story.calibrate_bearings(warm, config, root / "warm", scheduler="serial", progress=False)
    if warmed.failed:
        raise SystemExit(f"warm-up: {warmed.failed}")
    serial, serial_summary = job("serial", "serial")
    threads, cpus = numba.get_num_threads(), os.sched_getaffinity(0)
    numba.set_num_threads(1)
    os.sched_setaffinity(0, {min(cpus)})  # every thread of this process (BLAS, torch too) on one core
    one_core, one_core_summary = job("serial-1", "serial")
    os.sched_setaffinity(0, cpus)
    numba.set_num_threads(threads)
    cold, _ = job("cold", "local", workers=args.workers)
    with local_cluster(args.workers) as cluster, Client(cluster) as client:
        # as the serial baseline was: imports done and the kernels loaded by one calibration per worker
        client.run(_warm_up, warm, config, root)
        warm_wall, summary = job("warm", cluster.scheduler_address)
        workers = len(client.scheduler_info()["workers"])

    unit = Unit(targets[0][0], story.calibrate_unit, (targets[0][1], config, {}), root / "x.nc")
    shipped = len(cloudpickle.dumps((run_unit, unit, uuid.uuid4().hex, None)))
    computing = sum(summary.seconds.values())
    overhead = (workers * warm_wall - computing) / args.units
    unit_s = statistics.mean(summary.seconds.values())
    serial_unit_s = statistics.mean(serial_summary.seconds.values())
    one_core_unit_s = statistics.mean(one_core_summary.seconds.values())
    rss = ", ".join(f"{mb:.0f}" for mb in sorted(summary.peak_rss_mb.values()))
    lines = [
        f"| path | {args.units} calibrations ({args.minutes:g}-min lives, {config.particles} particles x "
        f"{config.ensemble} members, {config.max_snapshots} updates of {args.samples} samples"
        f"{', diagnose settings' if args.preset == 'criticism' else ''}) | speed-up |",
        "|---|---|---|",
        f"| `--scheduler serial` (this process, numba on {threads} threads) | {serial:.1f} s | 1x |",
        f"| `--scheduler serial`, on one core (numba on 1 thread, the process pinned to one CPU) | {one_core:.1f} s | "
        f"{serial / one_core:.2f}x |",
        f"| `--scheduler local --workers {args.workers}`, cold (start, imports, shutdown) | {cold:.1f} s | "
        f"{serial / cold:.2f}x |",
        f"| the same on a warm cluster | {warm_wall:.1f} s | {serial / warm_wall:.2f}x |",
        "",
        f"One unit: {serial_unit_s:.2f} s in this process, {unit_s:.2f} s on a worker (one thread, "
        f"{workers} workers sharing the cores); overhead per unit on the warm cluster {overhead:.2f} s "
        f"(worker-seconds not spent inside a unit); each unit ships {shipped} bytes (its pickled task); peak "
        f"resident memory per worker {rss} MB.",
        f"Two workers computing at once run a unit each at {one_core_unit_s / unit_s:.2f} of the speed of one "
        f"process alone on one core ({one_core_unit_s:.2f} s there): what this machine's {workers} cores give "
        "together. "
        f"Against one core per unit the warm cluster runs {one_core / warm_wall:.2f}x faster: the executor's "
        f"scaling over {workers} workers. Against the threaded serial path it gains {serial / warm_wall:.2f}x: "
        f"numba's threads already give that path {one_core / serial:.2f}x over one core, and the cluster wins "
        "only on the unit's single-threaded part.",
        f"Load average {os.getloadavg()[0]:.1f} when measured (the machine is shared; timings may be disturbed).",
    ]
    from benchmarks_common import publish

    title = "Many bearings on a Dask cluster" + (", diagnose's calibrations" if args.preset == "criticism" else "")
    publish("\n".join(lines), args.write, title, "bench_scale.py")
    return 0


def _warm_up(warm, config, root: Path, dask_worker=None) -> None:
    """One calibration in this worker (its own folder), so imports and kernel loads are paid."""
    from probrul.pipeline import calibrate as story
    from probrul.pipeline.executor import _pin_threads

    _pin_threads()
    story.calibrate_bearings(warm, config, root / f"warm-{os.getpid()}", scheduler="serial", progress=False)


if __name__ == "__main__":
    sys.exit(main())
