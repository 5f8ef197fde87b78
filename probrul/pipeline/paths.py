"""Where probrul keeps things that do not depend on the working directory: the calibration cache
and the shipped task files. Light on purpose (no numpy, no torch), so the command line can use it
before it imports a pipeline.

- The cache: ``$PROBRUL_CACHE`` if set, else the user cache folder (``platformdirs``'
  ``user_cache_dir("probrul")``: ``~/.cache/probrul`` on Linux, or ``$XDG_CACHE_HOME/probrul``).
- Shipped files (``tasks/F1.toml``, ``tasks/protocols/PHM2012.toml``): a relative path that is not
  found from the working directory is looked up in the probrul checkout (the folder above the
  package), so commands work from any directory.
"""

from __future__ import annotations

import os
from pathlib import Path

import probrul
from probrul.errors import ConfigError

CACHE_ENV = "PROBRUL_CACHE"
# the folder that holds probrul/ (the repository of an editable install), where tasks/ lies
SHIPPED_ROOT = Path(probrul.__file__).resolve().parents[1]


def default_cache_dir() -> Path:
    """``$PROBRUL_CACHE``, else the user cache folder (``~/.cache/probrul`` on Linux).

    The same wherever probrul runs from, so every fit finds the calibrations of earlier ones.
    """
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    try:
        from platformdirs import user_cache_dir  # arviz depends on it; not a dependency of ours
    except ImportError:  # pragma: no cover - platformdirs is present wherever arviz is
        base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
        return Path(base) / "probrul"
    return Path(user_cache_dir("probrul", appauthor=False))


def shipped_path(path: str | os.PathLike, what: str = "task file", option: str | None = None) -> Path:
    """``path`` if it exists; else, for a relative path, the same path in the probrul checkout.

    Raises:
        ConfigError: neither exists; the message says where it looked.
    """
    path = Path(path)
    if path.exists():
        return path
    looked = [Path.cwd() / path]
    if not path.is_absolute():
        shipped = SHIPPED_ROOT / path
        if shipped.exists():
            return shipped
        looked.append(shipped)
    flag = f"{option} " if option else ""
    raise ConfigError(
        f"{flag}{path}: no such {what} (looked in {' and '.join(str(p) for p in dict.fromkeys(looked))}); "
        f"pass an existing file{' with ' + option if option else ''}"
    )
