"""[data]: a user's own file layout (``probrul.data.layouts.GenericLayout``; schema in docs/tasks.md).

::

    layout.toml ──[data]──> GenericLayout ─┐
                ──[bearing] (optional)──> Rig ──> DataSpec(layout, rig) ──> load_bearing(path, layout=, geometry=)
    --bearing NAME|FILE.toml (overrides the file's [bearing]) ┘

The [data] table is the ``GenericLayout`` dataclass itself: its fields are the keys, its checks
the checks. A [data] table without ``rpm`` or ``load_n`` takes the rig's nominal condition.

>>> import tempfile, pathlib
>>> f = pathlib.Path(tempfile.mkdtemp()) / "layout.toml"
>>> _ = f.write_text('[data]\\nfs_hz = 20000\\nh_column = "ax"\\nv_column = "ay"\\ninterval_s = 600\\n'
...                  '[bearing]\\nball_diameter_mm = 7.94\\npitch_diameter_mm = 39.04\\nn_balls = 9\\n'
...                  'rpm = 2950\\nload_n = 1500\\n')
>>> spec = load_data_spec(f)
>>> spec.layout.rpm, spec.rig.geometry.n_balls
(2950.0, 9)
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

from probrul.config._schema import _build, read_toml
from probrul.config.bearing import Rig, load_rig, rig_from_table
from probrul.data.layouts import GenericLayout
from probrul.errors import ConfigError


@dataclass(frozen=True)
class DataSpec:
    """How to read a user's data: the layout and, if known, the rig (its geometry goes into every record)."""

    layout: GenericLayout
    rig: Rig | None = None

    def read_kwargs(self) -> dict:
        """``layout`` and ``geometry`` for ``probrul.data.readers.load_bearing`` and its siblings."""
        return {"layout": self.layout, "geometry": None if self.rig is None else self.rig.geometry}


def data_layout(table, path: str | Path, rig: Rig | None = None, section: str = "data") -> GenericLayout:
    """The [data] table of the TOML file ``path`` as a ``GenericLayout``; ``rpm`` and ``load_n``
    default to ``rig``'s. ConfigError naming the file and the key."""
    path = Path(path)
    layout = _build(GenericLayout, table, path, section)
    filled = {k: getattr(rig, k) for k in ("rpm", "load_n") if rig is not None and getattr(layout, k) is None
              and getattr(rig, k) is not None}
    return dataclasses.replace(layout, **filled) if filled else layout


def load_data_spec(path: str | Path, bearing: str | None = None) -> DataSpec:
    """The [data] table of a layout file (or a task file) and its rig: ``bearing`` (a catalogue name
    or a TOML file holding [bearing]) if given, else the file's own [bearing] table, else none."""
    path = Path(path)
    raw = read_toml(path, "data layout file")
    if "data" not in raw:
        raise ConfigError(f"{path}: no [data] table (it needs at least fs_hz, h_column and v_column, and a "
                          "source of snapshot times; see docs/tasks.md)")
    if bearing is not None:
        rig = load_rig(bearing)
    elif "bearing" in raw:
        rig = rig_from_table(raw["bearing"], path)
    else:
        rig = None
    return DataSpec(data_layout(raw["data"], path, rig), rig)
