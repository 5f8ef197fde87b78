"""What every report writer shares: atomic PNG, JSON and text writes, and the quoted command."""

from __future__ import annotations

import json
import os
import shlex
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from probrul.atomic import atomic_path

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


def command_line(argv: Sequence[str], command: str) -> str:
    """``probrul <command> <argv...>`` quoted for a shell, as a report states how it was made."""
    return f"probrul {command} " + " ".join(shlex.quote(str(a)) for a in argv)


def _plain(value):
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (np.ndarray, tuple)):
        return np.asarray(value).tolist() if isinstance(value, np.ndarray) else list(value)
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
