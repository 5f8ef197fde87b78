"""Shared checks of every TOML table: unknown keys, types, and the file and section in each message.

``_build(cls, table, path, section)`` makes a dataclass from a table; a ``ConfigError`` raised by
the dataclass's own checks comes out prefixed with the file and the section.
"""

from __future__ import annotations

import dataclasses
import difflib
import tomllib
import types
import typing
from pathlib import Path

from probrul.errors import ConfigError


def _build(cls, table, path: Path, section: str):
    """``cls(**table)`` after rejecting unknown keys and wrong types; errors name file and section."""
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [{section}] must be a table, was {type(table).__name__} {table!r}")
    fields = {f.name: f for f in dataclasses.fields(cls) if f.init}
    _reject_unknown(table, tuple(fields), path, section)
    hints = typing.get_type_hints(cls)
    missing = [n for n, f in fields.items() if n not in table and f.default is dataclasses.MISSING
               and f.default_factory is dataclasses.MISSING]
    if missing:
        raise ConfigError(f"{path}: [{section}] is missing required key(s) {', '.join(missing)}")
    values = {k: _coerce(v, hints[k], f"{path}: [{section}] {k}") for k, v in table.items()}
    try:
        return cls(**values)
    except ConfigError as exc:
        raise ConfigError(f"{path}: [{section}] {exc}") from None


def _reject_unknown(table: dict, valid: tuple[str, ...], path: Path, section: str | None) -> None:
    for key in table:
        if key not in valid:
            close = difflib.get_close_matches(key, valid, n=1)
            where = f" in [{section}]" if section else ""
            hint = f" (did you mean {close[0]!r}?)" if close else f"; valid keys: {', '.join(valid)}"
            raise ConfigError(f"{path}: unknown key {key!r}{where}{hint}")


_TYPE_NAMES = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}
_PLURALS = {int: "integers", float: "numbers", str: "strings"}


def _coerce(value, hint, where: str):
    """``value`` as ``hint`` (int, float, str, bool, X | None, tuple[X, ...]); ConfigError if it is not."""
    args = typing.get_args(hint)
    if isinstance(hint, types.UnionType):  # X | None: TOML has no null, so a given value is an X
        return _coerce(value, next(a for a in args if a is not type(None)), where)
    if typing.get_origin(hint) is tuple:
        if not isinstance(value, list):
            raise ConfigError(f"{where} must be a list of {_PLURALS[args[0]]}, was {value!r}")
        return tuple(_coerce(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
    ok = (
        isinstance(value, bool) if hint is bool
        else isinstance(value, int) and not isinstance(value, bool) if hint is int
        else isinstance(value, (int, float)) and not isinstance(value, bool) if hint is float
        else isinstance(value, hint)
    )
    if not ok:
        raise ConfigError(f"{where} must be {_TYPE_NAMES[hint]}, was {type(value).__name__} {value!r}")
    return float(value) if hint is float else value


def read_toml(path: Path, what: str) -> dict:
    """The TOML file at ``path`` as a dict; ConfigError naming it if it is missing or not TOML."""
    try:
        return tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the {what} ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None
