"""The executor: skips, locks, failures and timeouts in this process; then on a LocalCluster of 2
workers, calibrations equal to serial ones, also when a worker is killed mid-job."""

import dataclasses
import json
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time

import arviz as az
import cloudpickle
import numpy as np
import pytest

from probrul.atomic import atomic_path
from probrul.cli import main
from probrul.config import CalibrationConfig, load_task
from probrul.data.readers import bearing_targets
from probrul.data.record import write_npz
from probrul.errors import ConfigError, DataError
from probrul.pipeline import calibrate as story
from probrul.pipeline import executor
from probrul.pipeline.executor import Unit, local_cluster, run_units
from probrul.pipeline.locks import lock_path
from probrul.pipeline.simulate import simulate_life

# the cluster's workers cannot import this test module: its functions travel by value
cloudpickle.register_pickle_by_value(sys.modules[__name__])

TINY = CalibrationConfig(particles=6, ensemble=2, max_snapshots=12)
BEARINGS = ("Bearing1_1", "Bearing1_2", "Bearing1_3")  # the task's; the cluster runs the first 2
ON_CLUSTER = BEARINGS[:2]


def write_text(value: str, out) -> str:
    """A unit: ``value`` into ``out``, atomically."""
    with atomic_path(out) as tmp:
        tmp.write_text(value)
    return value


def fails(message: str, out) -> None:
    raise DataError(message)


def never(out) -> None:
    raise AssertionError("a unit whose output exists, or that another process finished, was computed")


def text_units(tmp_path, n: int = 3):
    return [Unit(f"u{k}", write_text, (f"value {k}",), tmp_path / f"u{k}.txt") for k in range(n)]


def test_a_failing_unit_is_named_and_the_others_complete(tmp_path, capsys):
    units = text_units(tmp_path)
    units[1] = Unit("broken", fails, ("no such bearing; pass another",), tmp_path / "broken.txt")
    summary = run_units(units, scheduler="serial", progress=False)
    assert summary.done == ["u0", "u2"] and summary.results["u2"] == "value 2"
    assert summary.failed == {"broken": "no such bearing; pass another"}
    assert "probrul: broken: no such bearing; pass another" in capsys.readouterr().err
    assert not lock_path(units[1].out).exists() and not any(tmp_path.glob("*.lock"))


def test_a_rerun_skips_what_exists(tmp_path):
    run_units(text_units(tmp_path), scheduler="serial", progress=False)
    again = [dataclasses.replace(u, fn=never, args=()) for u in text_units(tmp_path)]
    summary = run_units(again, scheduler="serial", progress=False)
    assert summary.skipped == ["u0", "u1", "u2"] and not summary.done and not summary.failed


def _lock(out, pid: int, job: str = "another job", host: str | None = None) -> None:
    lock_path(out).write_text(json.dumps({"pid": pid, "host": host or socket.gethostname(), "time": time.time(),
                                          "job": job}))


def test_a_live_lock_makes_the_run_wait_and_skip_what_its_holder_finished(tmp_path, capsys, monkeypatch):
    """Another process (here: this pid, another job) holds u1: the others run, then u1 waits until
    its holder writes the output and drops the lock, and is skipped, never computed twice."""
    units = text_units(tmp_path)
    held = units[1]
    _lock(held.out, os.getpid())
    units[1] = dataclasses.replace(held, fn=never, args=())
    seen_held, real_try_lock = threading.Event(), executor.try_lock

    def try_lock_and_tell(out, job):
        holder = real_try_lock(out, job)
        if holder is not None and out == held.out:
            seen_held.set()
        return holder

    monkeypatch.setattr(executor, "try_lock", try_lock_and_tell)

    def holder_finishes():
        # only once the run has found u1 locked: before, it could find the output and never wait
        assert seen_held.wait(timeout=120)
        time.sleep(0.2)
        write_text("theirs", held.out)
        lock_path(held.out).unlink()

    threading.Thread(target=holder_finishes).start()
    summary = run_units(units, scheduler="serial", poll_s=0.05, progress=False)
    assert summary.done == ["u0", "u2"] and summary.skipped == ["u1"] and held.out.read_text() == "theirs"
    err = capsys.readouterr().err
    assert err.count("u1: locked by pid") == 1 and str(lock_path(held.out)) in err  # said once, with the fix


def test_a_stale_lock_of_a_dead_process_is_broken(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    units = text_units(tmp_path, 1)
    _lock(units[0].out, dead.pid)
    summary = run_units(units, scheduler="serial", progress=False)
    assert summary.done == ["u0"] and not lock_path(units[0].out).exists()


def test_two_commands_on_one_folder_compute_each_unit_once(tmp_path):
    """Two processes run the same 6 slow units at once: each unit is computed by one of them."""
    script = textwrap.dedent(f"""
        import os, sys, time
        from pathlib import Path
        from probrul.pipeline.executor import Unit, run_units

        def unit(name, out):
            with open({str(tmp_path / "log")!r}, "a") as log:
                log.write(f"{{name}} {{os.getpid()}}\\n")
            time.sleep(0.3)
            out.write_text(name)

        root = Path({str(tmp_path)!r})
        summary = run_units([Unit(f"u{{k}}", unit, (f"u{{k}}",), root / f"u{{k}}.txt") for k in range(6)],
                            scheduler="serial", poll_s=0.05, progress=False)
        sys.exit(1 if summary.failed else 0)
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script]) for _ in range(2)]
    assert [p.wait(timeout=60) for p in procs] == [0, 0]
    computed = [line.split()[0] for line in (tmp_path / "log").read_text().splitlines()]
    assert sorted(computed) == [f"u{k}" for k in range(6)]  # each once
    assert all((tmp_path / f"u{k}.txt").read_text() == f"u{k}" for k in range(6))
    assert not any(tmp_path.glob("*.lock"))


def test_a_unit_past_its_timeout_is_reported_and_the_others_run(tmp_path):
    release = threading.Event()

    def hangs(out):
        release.wait(30)

    units = [Unit("hangs", hangs, (), tmp_path / "hangs.txt"), *text_units(tmp_path, 2)]
    try:
        summary = run_units(units, scheduler="serial", timeout_s=0.3, progress=False)
    finally:
        release.set()
    assert summary.failed == {"hangs": "timed out after 0.3 s"} and summary.done == ["u0", "u1"]


@pytest.mark.parametrize("options, says", [
    ({"scheduler": "everywhere"}, "--scheduler 'everywhere'"),
    ({"scheduler": "serial", "workers": 2}, "--workers 2"),
    ({"scheduler": "local", "workers": 0}, "--workers 0"),
    ({"scheduler": "serial", "timeout_s": 0}, "--timeout-s 0"),
])
def test_bad_options_name_the_fix(options, says, tmp_path):
    with pytest.raises(ConfigError, match=says):
        run_units(text_units(tmp_path), progress=False, **options)


def test_two_bearings_with_one_id_are_refused(tmp_path, bearings):
    other = tmp_path / "other" / "Bearing1_1.npz"
    other.parent.mkdir()
    other.write_bytes((bearings / "femto" / "Bearing1_1.npz").read_bytes())
    with pytest.raises(DataError, match="Bearing1_1 is named twice"):
        bearing_targets([str(bearings / "femto" / "Bearing1_1.npz"), str(other)])
    assert [name for name, _ in bearing_targets([str(bearings / "femto" / "Bearing1_[23].npz")])] == [
        "Bearing1_2", "Bearing1_3"]


# --------------------------------------------------------------------------- calibrations


@pytest.fixture(scope="module")
def bearings(tmp_path_factory):
    """Three PRONOSTIA-named lives of 12 minutes, snapshots of 50 ms: calibrations of 1-2 s."""
    root = tmp_path_factory.mktemp("data")
    for k, name in enumerate(BEARINGS):
        life = simulate_life(minutes=12, n_samples=1280, seed=k, progress=False)
        write_npz(dataclasses.replace(life, dataset="PRONOSTIA", bearing=name), root / "femto" / f"{name}.npz")
    return root


@pytest.fixture(scope="module")
def serial(bearings, tmp_path_factory):
    out = tmp_path_factory.mktemp("serial")
    summary, rows = story.calibrate_bearings(cluster_targets(bearings), TINY, out, scheduler="serial", progress=False)
    assert summary.done == list(ON_CLUSTER) and [r["bearing"] for r in rows] == list(ON_CLUSTER)
    return out


def cluster_targets(bearings):
    return bearing_targets([bearings / "femto" / "Bearing1_[12].npz"])


def assert_same_calibrations(got_dir, expected_dir) -> None:
    """Every group and variable equal; attributes too, but the clock's."""
    for name in ON_CLUSTER:
        got, expected = az.from_netcdf(got_dir / f"{name}.nc"), az.from_netcdf(expected_dir / f"{name}.nc")
        assert got.groups() == expected.groups()
        for group in expected.groups():
            a, b = got[group], expected[group]
            assert set(a.data_vars) == set(b.data_vars), (name, group)
            for var in b.data_vars:
                np.testing.assert_allclose(a[var].values, b[var].values, rtol=1e-12, err_msg=f"{name} {group} {var}")
        clock = {"created_at", "seconds_per_update"}
        assert {k: str(v) for k, v in got.posterior.attrs.items() if k not in clock} == {
            k: str(v) for k, v in expected.posterior.attrs.items() if k not in clock}


def test_a_failed_bearing_exits_2_naming_it_while_the_others_are_written(bearings, tmp_path, capsys):
    data = tmp_path / "data"
    data.mkdir()
    (data / "Bearing1_1.npz").write_bytes((bearings / "femto" / "Bearing1_1.npz").read_bytes())
    (data / "Bearing1_9.npz").write_bytes(b"not a zip")
    code = main(["calibrate", str(data), "--particles", "6", "--ensemble", "2", "--max-snapshots", "12",
                 "--scheduler", "serial", "--out", str(tmp_path / "out")])
    out, err = capsys.readouterr()
    assert code == 2
    assert "probrul: Bearing1_9: " in err and "not a readable .npz" in err
    assert "1 done, 0 skipped (output there), 1 failed: Bearing1_9" in err
    assert "Bearing1_1" in out and sorted(p.name for p in (tmp_path / "out").iterdir()) == ["Bearing1_1.nc"]


# --------------------------------------------------------------------------- on a cluster


@pytest.fixture(scope="module")
def cluster():
    """A LocalCluster of 2 workers as `--scheduler local` makes it, used through its address."""
    with local_cluster(2) as c:
        yield c.scheduler_address


def dies_once(marker, path, config, read, out) -> None:
    """A unit that kills its own worker process the first time it runs (``marker`` says it did)."""
    if not marker.exists():
        marker.touch()
        os.kill(os.getpid(), signal.SIGKILL)
    story.calibrate_unit(path, config, read, out)


def sleeps(seconds: float, out) -> None:
    time.sleep(seconds)


@pytest.mark.slow
def test_the_cluster_gives_the_serial_numbers(bearings, serial, cluster, tmp_path):
    summary, _ = story.calibrate_bearings(cluster_targets(bearings), TINY, tmp_path, scheduler=cluster, progress=False)
    assert sorted(summary.done) == list(ON_CLUSTER) and len(summary.peak_rss_mb) == 2  # both workers took units
    assert_same_calibrations(tmp_path, serial)


def three_bearing_task(tmp_path, bearings, extra=""):
    """A task file over Bearing1_1..1_3 of the fixture data with a 6-particle, 1-member calibration;
    ``extra`` goes on in its [calibration] table."""
    task_file = tmp_path / "T.toml"
    task_file.write_text(textwrap.dedent(f"""
        [task]
        name = "T"
        dataset = "pronostia"
        data = "{bearings}"
        source = ["Bearing1_1"]
        adaptation = ["Bearing1_2"]
        test = ["Bearing1_3"]
        [calibration]
        particles = 6
        ensemble = 1
    """) + extra)
    return task_file


@pytest.mark.slow
def test_calibrate_task_on_the_cluster_warms_the_cache_that_fit_reads(bearings, cluster, tmp_path, monkeypatch,
                                                                     capsys):
    task_file = three_bearing_task(tmp_path, bearings)
    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "cache"))
    assert main(["calibrate", "--task", str(task_file), "--scheduler", cluster]) == 0
    assert "3 done" in capsys.readouterr().err

    def no_calibration(*args, **kwargs):
        raise AssertionError("calibrate() ran although `probrul calibrate --task` had cached it")

    monkeypatch.setattr(story, "calibrate", no_calibration)
    task = load_task(task_file)
    for ref in task.bearings:  # as probrul.pipeline.fit.prepare_task reads them
        path = bearings / "femto" / f"{ref.bearing}.npz"
        run = story.cached_calibration(task.load_record(path), path, task.calibration, cache_dir=tmp_path / "cache",
                                       name=story.calibration_name(ref), priors=task.priors)
        assert run.cached
    assert main(["calibrate", "--task", str(task_file), "--scheduler", "serial"]) == 0
    assert "0 done, 3 skipped" in capsys.readouterr().err
    assert main(["calibrate", "--task", str(task_file), "--particles", "9"]) == 2
    assert "drop --particles" in capsys.readouterr().err


@pytest.mark.slow
def test_a_killed_worker_reruns_its_unit_elsewhere(bearings, serial, cluster, tmp_path):
    units = [Unit(name, story.calibrate_unit, (path, TINY, {}), tmp_path / f"{name}.nc")
             for name, path in cluster_targets(bearings)]
    marker = tmp_path / "killed"
    units[0] = Unit(units[0].name, dies_once, (marker, *units[0].args), units[0].out)
    summary = run_units(units, scheduler=cluster, progress=False)
    assert marker.exists() and not summary.failed and sorted(summary.done) == list(ON_CLUSTER)
    assert not any(tmp_path.glob("*.lock")) and not any(tmp_path.glob(".*.tmp"))
    assert_same_calibrations(tmp_path, serial)


def hangs_once(marker, out) -> None:
    """A unit that hangs the first time it runs (``marker`` says it did), then writes ``out``."""
    if not marker.exists():
        marker.touch()
        time.sleep(60.0)
    out.write_text("done")


@pytest.mark.slow
def test_a_unit_past_its_timeout_on_the_cluster_is_tried_again_on_a_restarted_worker(cluster, tmp_path, capsys):
    units = [Unit("hangs", hangs_once, (tmp_path / "hung",), tmp_path / "hangs.txt"), *text_units(tmp_path, 2)]
    summary = run_units(units, scheduler=cluster, timeout_s=2.0, progress=False)
    # a text unit that finished on the restarted worker before its answer was read runs again
    # there and finds its output: skipped, not computed twice
    assert not summary.failed and "hangs" in summary.done
    assert sorted(summary.done + summary.skipped) == ["hangs", "u0", "u1"]
    assert [(tmp_path / f"u{k}.txt").read_text() for k in range(2)] == ["value 0", "value 1"]
    assert (tmp_path / "hangs.txt").read_text() == "done"
    assert "hangs: timed out after 2 s; restarting its worker and trying again (1 of 2)" in capsys.readouterr().err


@pytest.mark.slow
def test_a_unit_past_its_timeout_on_the_cluster_fails_after_its_tries_and_its_worker_restarts(cluster, tmp_path):
    """The sleeper is tried 1 + retries times, each on a restarted worker, and the job ends long
    before its sleep would. (That the worker asked to restart at the job's end comes back is not
    checked: in CI it did not within 300 s, here it does within seconds.)"""
    units = [Unit("sleeps", sleeps, (120.0,), tmp_path / "sleeps.txt"), *text_units(tmp_path, 2)]
    start = time.perf_counter()
    summary = run_units(units, scheduler=cluster, timeout_s=1.0, retries=1, progress=False)
    assert summary.failed == {"sleeps": "timed out after 1 s, 2 tries"}
    # a text unit whose answer was lost in a restart runs again and finds its output: skipped
    # (CI once saw both so), never failed or missing
    assert sorted(summary.done + summary.skipped) == ["u0", "u1"]
    assert [(tmp_path / f"u{k}.txt").read_text() for k in range(2)] == ["value 0", "value 1"]
    # Two worker restarts took 20-45 s on 2 busy cores; waiting out the sleep would take 120 s.
    assert time.perf_counter() - start < 110


def _hold_lock(out, job="another-job"):
    """Write ``out``'s lock as a live process of another job would (this test's own pid)."""
    lock_path(out).parent.mkdir(parents=True, exist_ok=True)
    lock_path(out).write_text(json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "time": time.time(),
                                          "job": job}))


def test_fit_waits_for_a_calibration_another_process_is_making_and_reads_it(bearings, serial, tmp_path, monkeypatch,
                                                                            capsys):
    """fit's cache path honours the executor's lock: it waits while the lock's holder lives, then
    reads what the holder wrote instead of calibrating the bearing a second time."""
    path = bearings / "femto" / "Bearing1_1.npz"
    record = story.load_bearing(path)
    out = story.calibration_path(tmp_path, "Bearing1_1", story.calibration_key(TINY, None, path, record=record))
    _hold_lock(out)
    monkeypatch.setattr(story, "LOCK_POLL_S", 0.05)

    def no_calibration(*args, **kwargs):
        raise AssertionError("calibrated a bearing whose calibration another process was making")

    monkeypatch.setattr(story, "run_calibration", no_calibration)
    seen_held, real_try_lock = threading.Event(), story.try_lock

    def try_lock_and_tell(*args):
        holder = real_try_lock(*args)
        if holder is not None:
            seen_held.set()
        return holder

    monkeypatch.setattr(story, "try_lock", try_lock_and_tell)

    def the_holder_finishes():
        # only once fit has found the lock held: before, it could find the file and never wait
        assert seen_held.wait(timeout=120)
        time.sleep(0.2)
        with atomic_path(out) as tmp:
            tmp.write_bytes((serial / "Bearing1_1.nc").read_bytes())
        lock_path(out).unlink()

    holder = threading.Thread(target=the_holder_finishes)
    holder.start()
    run = story.cached_calibration(record, path, TINY, cache_dir=tmp_path, progress=False)
    holder.join()
    assert run.cached and run.path == out
    assert "waiting for its calibration" in capsys.readouterr().err


def test_fit_breaks_a_stale_lock_and_calibrates(bearings, tmp_path):
    path = bearings / "femto" / "Bearing1_2.npz"
    record = story.load_bearing(path)
    out = story.calibration_path(tmp_path, "Bearing1_2", story.calibration_key(TINY, None, path, record=record))
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    lock_path(out).parent.mkdir(parents=True, exist_ok=True)
    lock_path(out).write_text(json.dumps({"pid": int(dead.stdout), "host": socket.gethostname(),
                                          "time": time.time() - 60, "job": "a-job-whose-process-died"}))
    run = story.cached_calibration(record, path, TINY, cache_dir=tmp_path, progress=False)
    assert not run.cached and out.is_file() and not lock_path(out).exists()


def test_calibrate_task_gives_each_bearing_the_model_its_task_names(bearings, tmp_path, monkeypatch, capsys):
    """[calibration] models: the named bearing is calibrated with its own model, under its own
    key, and the cache `probrul fit` reads (the same key) finds it."""
    task_file = three_bearing_task(tmp_path, bearings, 'models = { "Bearing1_2" = "slip" }\n')
    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "cache"))
    assert main(["calibrate", "--task", str(task_file), "--scheduler", "serial"]) == 0
    task = load_task(task_file)
    for ref in task.bearings:
        path = bearings / "femto" / f"{ref.bearing}.npz"
        run = story.cached_calibration(task.load_record(path), path, task.calibration_of(ref),
                                       cache_dir=tmp_path / "cache", name=story.calibration_name(ref),
                                       priors=task.priors)
        assert run.cached
        assert run.idata.posterior.attrs["config_model"] == ("slip" if ref.bearing == "Bearing1_2" else "base")
        assert ("slip_ratio" in run.idata.posterior) == (ref.bearing == "Bearing1_2")
