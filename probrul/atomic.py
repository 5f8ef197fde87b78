"""Atomic file writes: write to a temp file in the target's folder, then ``os.replace`` it.

A reader therefore sees either the old file or the complete new one, never a partial write, and
a failed write leaves no temp file behind. The file gets the permissions a plain ``open(path,
"w")`` would give it (an existing file's, else 0o666 less the umask), not ``mkstemp``'s 0o600.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a fresh temp path next to ``path``; on success move it onto ``path``.

    The temp file lies in the same folder so that the final ``os.replace`` is a rename on one
    file system. On any exception in the ``with`` body the temp file is deleted and the
    exception propagates; an existing ``path`` is left as it was.

        >>> import tempfile, pathlib
        >>> target = pathlib.Path(tempfile.mkdtemp()) / "x.txt"
        >>> with atomic_path(target) as tmp:
        ...     _ = tmp.write_text("done")
        >>> target.read_text()
        'done'
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, _plain_write_mode(path))
        os.replace(tmp_path, path)
    except BaseException:
        tmp_path.unlink(missing_ok=True)
        raise


def _plain_write_mode(path: Path) -> int:
    try:
        return path.stat().st_mode & 0o7777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask
