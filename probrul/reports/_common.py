"""What every report writer shares: atomic PNG, JSON and text writes, and the quoted command."""

from __future__ import annotations

import json
import os
import shlex
import tempfile
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from probrul.atomic import atomic_path
from probrul.errors import OutputError

DPI = 100


def save_figure(fig, path: str | os.PathLike) -> Path:
    """A matplotlib ``Figure`` as a PNG at ``path`` (atomic; the folder is made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=DPI, format="png")
    return path


def write_json(obj, path: str | os.PathLike) -> Path:
    """``obj`` as indented JSON at ``path`` (atomic; numpy scalars and arrays as plain values)."""
    return write_text(json.dumps(obj, indent=2, default=_plain) + "\n", path)


def write_text(text: str, path: str | os.PathLike) -> Path:
    """``text`` at ``path`` (atomic; the folder is made)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def check_output_file(path: str | os.PathLike, option: str = "--out") -> Path:
    """Fail now, before any work, if ``path`` cannot be written as a file; creates nothing.

    Refused: an existing folder at ``path``; a file where one of its folders should be; a nearest
    existing folder in which a file cannot be created (probed with a temp file, removed at once,
    so a read-only mount is caught even for root). An existing file is fine: writes replace it
    atomically, and only once the run has succeeded.

    Raises:
        OutputError: naming ``option``, the path and the fix.
    """
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{option} {path}: is a folder; name a file in it, e.g. {path / ('out' + path.suffix)}")
    if path.exists() and not path.is_file():
        raise OutputError(f"{option} {path}: exists and is not a regular file; name another path")
    _check_folder_writable(path.parent, path, option)
    return path


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Fail now, before any work, if ``path`` cannot be (made and) written as a folder; creates nothing.

    Raises:
        OutputError: ``path`` is an existing file, or no file can be created where it would be.
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{option} {path}: is a file, not a folder; name a folder (made if missing) or move the file")
    _check_folder_writable(path, path, option)
    return path


def _check_folder_writable(folder: Path, target: Path, option: str) -> None:
    """``folder`` (or, if missing, its nearest existing ancestor) must be a folder one can create files in."""
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{option} {target}: {existing} is a file, so no folder can be made there; name another path")
    try:
        fd, probe = tempfile.mkstemp(prefix=".probrul-probe-", dir=existing)
    except OSError as exc:
        what = f"cannot write in {folder}" if existing == folder else f"cannot make {folder} in {existing}"
        raise OutputError(
            f"{option} {target}: {what} ({exc.strerror or exc}); name a writable place, e.g. under out/ or your home folder"
        ) from None
    os.close(fd)
    os.unlink(probe)


def command_line(argv: Sequence[str], command: str) -> str:
    """``probrul <command> <argv...>`` quoted for a shell, as a report states how it was made."""
    return f"probrul {command} " + " ".join(shlex.quote(str(a)) for a in argv)


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (np.ndarray, tuple)):
        return np.asarray(value).tolist() if isinstance(value, np.ndarray) else list(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
