"""Run independent units of work in this process or on a Dask cluster, each one exactly once.

::

    [Unit(name, fn, args, out), ...] ──run_units(scheduler=...)──> JobSummary(done, skipped, failed)
        "serial":          one after the other in this process (today's path; for debugging)
        "local" (default): a distributed.LocalCluster of processes, one per core, one thread each
        "tcp://HOST:8786": the workers of a running `dask scheduler` (a site's cluster)

A unit calls ``fn(*args, out)``, which writes ``out`` atomically (``probrul.atomic``) and returns
something small and picklable. A job is idempotent: a unit whose ``out`` exists is skipped
(checked before it is shipped and again under its lock), and a unit in progress holds
``OUT.lock`` (``probrul.pipeline.locks``), so neither two workers nor two probrul commands on
one shared file system compute it both; a unit found locked is tried again after the others,
every ``poll_s``, until its holder is done.

A unit that raises is reported (its name and one line) and the others go on. On a cluster, a
unit whose worker dies (killed, out of memory) runs again elsewhere, up to ``retries`` times
(``distributed.scheduler.allowed-failures``; a running scheduler keeps its own setting). One past
``timeout_s`` is reported "timed out after N s"; on a cluster its worker is restarted (Python
cannot stop the unit's thread otherwise) and the unit tried again, up to ``retries`` times, and
the others go on; a unit that had finished on the restarted worker before its answer was read
runs again there, finds its output and is counted as skipped. After its last try its thread runs
on until the job ends, when its worker is asked to restart (a local cluster is closed); on a
loaded machine that worker has been seen not to come back within 300 s. ``serial`` reports a
timed-out unit once and does not try it again: its thread runs on in this process until the
command ends.

Workers run numba and torch on one thread each: a cluster's parallelism is its processes, and two
thread pools per core would only contend.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import resource
import socket
import sys
import threading
import time
import uuid
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from probrul.errors import ConfigError, ProbrulError
from probrul.pipeline.locks import Holder, lock_path, release, try_lock

SCHEDULERS = ("local", "serial")
RETRIES = 2  # reruns of a unit whose worker died
POLL_S = 2.0  # how often a unit locked by another process is looked at again
# numba and the BLAS/OpenMP pools read these when they start; a LocalCluster's workers get them
THREAD_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}


@dataclass(frozen=True)
class Unit:
    """One independent piece of work: ``fn(*args, out)`` writes the file ``out`` atomically.

    ``fn`` and ``args`` travel to a worker by pickle: a module-level function and small values
    (paths, settings), not loaded data.
    """

    name: str
    fn: Callable
    args: tuple
    out: Path


@dataclass(frozen=True)
class Outcome:
    """What running a unit came to: ``done``, ``skipped`` (its output was there), ``busy`` (locked
    by ``holder``) or ``failed`` (``message``, one line); where it ran (``host:pid``), for how
    long (s), and that process's peak resident memory (MB)."""

    name: str
    status: str
    message: str | None = None
    result: object = None
    holder: Holder | None = None
    timed_out: bool = False
    where: str | None = None
    seconds: float | None = None
    peak_rss_mb: float | None = None


@dataclass
class JobSummary:
    """The units of a job by what came of them; ``results`` and ``seconds`` (wall time where it
    ran) of each done unit; the peak resident memory (MB) of each process (``host:pid``) that ran one."""

    done: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    results: dict[str, object] = field(default_factory=dict)
    seconds: dict[str, float] = field(default_factory=dict)
    peak_rss_mb: dict[str, float] = field(default_factory=dict)

    def line(self) -> str:
        """``3 done, 1 skipped (output there), 1 failed``."""
        return f"{len(self.done)} done, {len(self.skipped)} skipped (output there), {len(self.failed)} failed"


def run_units(
    units: Sequence[Unit],
    *,
    scheduler: str = "local",
    workers: int | None = None,
    retries: int = RETRIES,
    timeout_s: float | None = None,
    poll_s: float = POLL_S,
    desc: str = "units",
    progress: bool = True,
) -> JobSummary:
    """Run every unit whose output is missing, on ``scheduler`` (module docstring); one progress
    bar (stderr) over all of them, and each failure on stderr as ``probrul: NAME: message``.

    ``workers``: processes of the ``local`` cluster (default one per core).

    Raises:
        ConfigError: an unknown scheduler, bad ``workers``/``retries``/``timeout_s``, two units
            with one output or one name, or no Dask scheduler at the address.
    """
    _check_job(units, scheduler, workers, retries, timeout_s)
    summary = JobSummary(skipped=[unit.name for unit in units if unit.out.exists()])
    todo = [unit for unit in units if unit.name not in summary.skipped]
    job = uuid.uuid4().hex
    with tqdm(total=len(units), initial=len(summary.skipped), desc=desc, unit="unit", file=sys.stderr,
              disable=not progress, dynamic_ncols=True) as bar:
        record = _Recorder(summary, bar)
        if not todo:
            return summary
        if scheduler == "serial":
            _run_serial(todo, job, record, timeout_s=timeout_s, poll_s=poll_s)
        else:
            _run_on_cluster(todo, job, record, scheduler=scheduler, workers=workers, retries=retries,
                            timeout_s=timeout_s, poll_s=poll_s)
    return summary


def run_unit(unit: Unit, job: str, timeout_s: float | None = None, *, wait_s: float = 0.0,
             pin: bool = False) -> Outcome:
    """Run ``unit`` here, under its lock, unless its output exists or another process holds the lock
    (``busy``). Never raises for the unit's own errors: they come back as a ``failed`` outcome.

    ``wait_s``: sleep first (a unit tried again because it was locked). ``pin``: numba and torch
    on one thread (a cluster's worker).
    """
    time.sleep(wait_s)
    if unit.out.exists():
        return Outcome(unit.name, "skipped")
    unit.out.parent.mkdir(parents=True, exist_ok=True)
    holder = try_lock(unit.out, job)
    if holder is not None:
        return Outcome(unit.name, "busy", holder=holder)
    where = f"{socket.gethostname()}:{os.getpid()}"
    start = time.perf_counter()
    try:
        if unit.out.exists():  # finished by another process between the first look and the lock
            return Outcome(unit.name, "skipped")
        result = _call(unit, timeout_s, pin)
        if not unit.out.is_file():
            raise ProbrulError(f"finished but wrote no {unit.out} (a bug in the unit's function)")
        return Outcome(unit.name, "done", result=result, where=where, seconds=time.perf_counter() - start,
                       peak_rss_mb=_peak_rss_mb())
    except _TimedOut:
        return Outcome(unit.name, "failed", f"timed out after {timeout_s:g} s", timed_out=True, where=where)
    except Exception as exc:  # noqa: BLE001 - one unit's failure, whatever it is, must not stop the others
        return Outcome(unit.name, "failed", _one_line(exc), where=where)
    finally:
        release(unit.out, job)


def local_cluster(workers: int | None = None, *, retries: int = RETRIES):
    """A ``distributed.LocalCluster``: ``workers`` processes (default one per core) of one thread,
    numba and BLAS on one thread (``THREAD_ENV``), a unit rerun up to ``retries`` times if its
    worker dies, no dashboard. Close it when done (it is a context manager)."""
    import dask
    from distributed import LocalCluster

    with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
        return LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1, processes=True,
                            dashboard_address=None, silence_logs=logging.ERROR, env=THREAD_ENV)


class _TimedOut(Exception):
    pass


class _Recorder:
    """Books each outcome into the summary, moves the bar, and says failures and waits on stderr."""

    def __init__(self, summary: JobSummary, bar) -> None:
        self.summary, self.bar = summary, bar
        self.waiting: set[str] = set()

    def say(self, line: str) -> None:
        self.bar.write(line, file=sys.stderr)

    def __call__(self, unit: Unit, outcome: Outcome) -> None:
        s = self.summary
        if outcome.status == "busy":
            if unit.name not in self.waiting:
                self.waiting.add(unit.name)
                self.bar.write(f"probrul: {unit.name}: locked by {outcome.holder.describe()}; waiting for it (if "
                               f"that process is gone, remove {lock_path(unit.out)})", file=sys.stderr)
            return
        if outcome.status == "done":
            s.done.append(unit.name)
            s.results[unit.name] = outcome.result
            s.seconds[unit.name] = outcome.seconds
            s.peak_rss_mb[outcome.where] = max(outcome.peak_rss_mb, s.peak_rss_mb.get(outcome.where, 0.0))
        elif outcome.status == "skipped":
            s.skipped.append(unit.name)
        else:
            s.failed[unit.name] = outcome.message
            self.bar.write(f"probrul: {unit.name}: {outcome.message}", file=sys.stderr)
        self.bar.update(1)


def _run_serial(todo: list[Unit], job: str, record: _Recorder, *, timeout_s: float | None, poll_s: float) -> None:
    queue = deque((unit, 0.0) for unit in todo)
    while queue:
        unit, wait = queue.popleft()
        outcome = run_unit(unit, job, timeout_s, wait_s=wait)
        if outcome.status == "busy":
            queue.append((unit, poll_s))
        record(unit, outcome)


def _run_on_cluster(todo: list[Unit], job: str, record: _Recorder, *, scheduler: str, workers: int | None,
                    retries: int, timeout_s: float | None, poll_s: float) -> None:
    from distributed import as_completed

    with _client(scheduler, workers, retries) as client:
        def submit(unit: Unit, wait: float = 0.0):
            # pure=False: a unit tried again must run again, not reuse the key of its busy answer
            return client.submit(run_unit, unit, job, timeout_s, wait_s=wait, pin=True, pure=False,
                                 key=f"{unit.name}-{uuid.uuid4().hex[:8]}")

        futures = {submit(unit): unit for unit in todo}
        finished = as_completed(futures)
        stuck: set[str] = set()  # workers where a timed-out unit's thread runs on
        timed_out: dict[str, int] = {}
        for future in finished:
            unit = futures.pop(future)
            try:
                outcome = future.result()
            except Exception as exc:  # noqa: BLE001 - the task itself was lost, not the unit's code
                outcome = Outcome(unit.name, "failed", _lost(exc))
            where = client.who_has([future]).get(future.key, ()) if outcome.timed_out else ()
            future.release()
            if outcome.timed_out:
                timed_out[unit.name] = tries = timed_out.get(unit.name, 0) + 1
                if tries <= retries:
                    # its thread holds the worker's core until the worker restarts; every unit there
                    # that has not finished is rescheduled by the scheduler
                    record.say(f"probrul: {unit.name}: {outcome.message}; restarting its worker and trying again "
                               f"({tries} of {retries})")
                    client.restart_workers(list(where), raise_for_error=False)
                    outcome = Outcome(unit.name, "busy")
                else:
                    stuck.update(where)
                    outcome = dataclasses.replace(outcome, message=f"{outcome.message}, {tries} tries")
            if outcome.status == "busy":
                again = submit(unit, poll_s if outcome.holder else 0.0)  # submitted last: after every waiting unit
                futures[again] = unit
                finished.add(again)
                if not outcome.holder:
                    continue
            record(unit, outcome)
        if stuck and scheduler != "local":  # a local cluster closes now anyway
            # only now: a restart loses the results a worker holds, and every one is gathered by now
            client.restart_workers(sorted(stuck), raise_for_error=False)


@contextmanager
def _client(scheduler: str, workers: int | None, retries: int) -> Iterator:
    from distributed import Client

    if scheduler == "local":
        with local_cluster(workers, retries=retries) as cluster, Client(cluster) as client:
            yield client
        return
    try:
        client = Client(scheduler, timeout="10s")
    except OSError as exc:  # a timeout is an OSError too
        raise ConfigError(f"--scheduler {scheduler}: no Dask scheduler answers there ({_one_line(exc)}); start one "
                          "with `dask scheduler` (and workers with `dask worker ADDRESS`), or use --scheduler "
                          "local") from None
    with client:
        yield client


def _call(unit: Unit, timeout_s: float | None, pin: bool):
    def call():
        if pin:
            _pin_threads()
        return unit.fn(*unit.args, unit.out)

    if timeout_s is None:
        return call()
    box: dict = {}

    def target() -> None:
        try:
            box["result"] = call()
        except BaseException as exc:  # noqa: BLE001 - carried to the caller's thread
            box["error"] = exc

    thread = threading.Thread(target=target, name=f"probrul-unit-{unit.name}", daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        raise _TimedOut
    if "error" in box:
        raise box["error"]
    return box["result"]


def _pin_threads() -> None:
    """numba and torch on one thread in this worker. The environment serves a library the unit
    imports later; numba's count is per calling thread, so it is set in the thread that runs the
    unit (a library imported already, e.g. while the unit was unpickled, is set directly)."""
    os.environ.update(THREAD_ENV)
    if "numba" in sys.modules:
        sys.modules["numba"].set_num_threads(1)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: KiB


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text if isinstance(exc, ProbrulError) and text else f"{type(exc).__name__}: {text}".rstrip(": ")


def _lost(exc: BaseException) -> str:
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):  # the scheduler's allowed-failures are spent
        return ("every worker that ran it died (killed, or out of memory: the workers' logs say which) and its "
                "retries are spent; run the command again to retry it, or give the workers more memory")
    return f"lost by the cluster ({_one_line(exc)}); run the command again to retry it"


def _check_job(units: Sequence[Unit], scheduler: str, workers: int | None, retries: int,
               timeout_s: float | None) -> None:
    if scheduler not in SCHEDULERS and "://" not in scheduler:
        raise ConfigError(f"--scheduler {scheduler!r}: choose local, serial or the address of a running Dask "
                          "scheduler (tcp://HOST:8786)")
    if workers is not None and (scheduler != "local" or workers < 1):
        raise ConfigError(f"--workers {workers}: must be >= 1, and applies to --scheduler local only (a running "
                          "cluster has the workers started with `dask worker`)")
    if retries < 0:
        raise ConfigError(f"--retries {retries}: must be >= 0")
    if timeout_s is not None and not timeout_s > 0:
        raise ConfigError(f"--timeout-s {timeout_s}: must be > 0 seconds (leave it out for no timeout)")
    for what, values in (("output", [u.out for u in units]), ("name", [u.name for u in units])):
        twice = sorted({str(v) for v in values if values.count(v) > 1})
        if twice:
            raise ConfigError(f"two units share the {what} {twice[0]}; give each unit its own")
