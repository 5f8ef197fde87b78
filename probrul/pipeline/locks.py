"""The lock file of a unit of work, beside its output, so that no two processes compute it at once.

::

    OUT.lock   created with O_CREAT | O_EXCL (one winner, also between hosts on one shared file
               system), holding {"pid", "host", "time", "job"} of its holder; removed on finish

A lock is stale, and broken, when its holder cannot be working on it any more: its pid is dead (or
reused by a later process) on this host, or it names this very job (an earlier attempt whose worker
died: a job runs each unit once at a time). A lock held from another host cannot be checked; it
stays until that process removes it, or a person does (the waiting message names the file).
"""

from __future__ import annotations

import json
import os
import socket
import time
import uuid
from dataclasses import asdict, dataclass
from pathlib import Path

import psutil

# a lock file still empty or half-written after this long was left by a process that died between
# creating and writing it (both take microseconds)
UNREADABLE_GRACE_S = 30.0


@dataclass(frozen=True)
class Holder:
    """Who holds a lock: process id and host, when it took it (Unix time, s), and its job's id."""

    pid: int
    host: str
    time: float
    job: str

    def describe(self) -> str:
        """``pid 123 on host since 12:00:00`` (for one-line messages)."""
        if self.pid < 0:
            return "a process that is writing the lock now"
        return f"pid {self.pid} on {self.host} since {time.strftime('%H:%M:%S', time.localtime(self.time))}"


_WRITING = Holder(-1, "?", 0.0, "?")  # a lock file created but not yet written


def lock_path(out: str | os.PathLike) -> Path:
    """``OUT.lock`` beside the output ``out``."""
    out = Path(out)
    return out.with_name(out.name + ".lock")


def try_lock(out: str | os.PathLike, job: str) -> Holder | None:
    """Take the lock of ``out`` for this process and ``job``: None when taken, else the live holder.

    A stale lock (module docstring) is broken and taken. Breaking renames the lock aside and
    checks it was the stale one, so a lock that another process took meanwhile is put back.
    """
    path = lock_path(out)
    me = Holder(os.getpid(), socket.gethostname(), time.time(), job)
    for _ in range(3):  # a broken lock may be taken again by another process before us
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
        except FileExistsError:
            holder = read_holder(path)
            if holder is None:
                if _age_s(path) < UNREADABLE_GRACE_S:
                    return _WRITING
            elif not is_stale(holder, job):
                return holder
            _break(path, holder)
            continue
        with os.fdopen(fd, "w") as fh:
            json.dump(asdict(me), fh)
        return None
    return read_holder(path) or _WRITING


def release(out: str | os.PathLike, job: str) -> None:
    """Remove the lock of ``out`` if this process holds it for ``job`` (a broken and retaken lock is
    another's)."""
    path = lock_path(out)
    holder = read_holder(path)
    if holder is not None and holder.pid == os.getpid() and holder.job == job and holder.host == socket.gethostname():
        path.unlink(missing_ok=True)


def read_holder(path: Path) -> Holder | None:
    """The holder a lock file names; None if it is gone, empty or not (yet) readable."""
    try:
        return Holder(**json.loads(path.read_text()))
    except (OSError, ValueError, TypeError):
        return None


def is_stale(holder: Holder, job: str) -> bool:
    """True when ``holder`` cannot be computing any more (module docstring)."""
    if holder.job == job:
        return True
    if holder.host != socket.gethostname():
        return False
    try:
        started = psutil.Process(holder.pid).create_time()
    except psutil.NoSuchProcess:
        return True
    except psutil.Error:  # a process of another user: alive, not ours to judge
        return False
    return started > holder.time + 1.0  # the pid was reused by a process started after the lock


def _age_s(path: Path) -> float:
    try:
        return time.time() - path.stat().st_mtime
    except FileNotFoundError:
        return 0.0


def _break(path: Path, seen: Holder | None) -> None:
    aside = path.with_name(f"{path.name}.{uuid.uuid4().hex[:8]}.broken")
    try:
        os.rename(path, aside)
    except FileNotFoundError:
        return  # broken by another process already
    if read_holder(aside) != seen:  # another process took the lock after we read it: give it back
        try:
            os.link(aside, path)
        except FileExistsError:
            pass
    aside.unlink(missing_ok=True)
