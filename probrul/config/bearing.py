"""[bearing]: a rig, by catalogue name or described in catalogue units (schema in docs/tasks.md).

::

    --bearing femto | xjtu ──────────────> CATALOGUE_RIGS[name]
    --bearing rig.toml  ──[bearing] table──> BearingTable ──geometry_from_catalogue──> Rig
    a task's [bearing] table ───────────────┘

A ``Rig`` is a bearing geometry (``probrul.bearings.BearingGeometry``, SI) with what describes
the rig rather than the bearing: its failure criterion and its nominal operating condition. The
geometry keys are those of ``probrul.bearings.geometry_from_catalogue``, whose docstring and
module docstring say which defaults the paper's model gives and which values are derived;
``Rig.note()`` says which were used.

>>> import tempfile, pathlib
>>> rig_file = pathlib.Path(tempfile.mkdtemp()) / "pump.toml"
>>> _ = rig_file.write_text('[bearing]\\nname = "SKF 6205"\\nball_diameter_mm = 7.94\\n'
...                         'pitch_diameter_mm = 39.04\\nn_balls = 9\\nrpm = 1797\\n')
>>> rig = load_rig(str(rig_file))
>>> round(rig.frequencies().bpfo, 2), rig.failure_threshold_g
(107.36, None)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from probrul.bearings import (
    BEARINGS,
    CATALOGUE_DEFAULTS,
    CATALOGUE_KEYS,
    DERIVED_KEYS,
    BearingGeometry,
    FaultFrequencies,
    fault_frequencies,
    geometry_from_catalogue,
)
from probrul.config._schema import _build, read_toml
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError


def _peak_g(record: BearingRecord) -> np.ndarray:
    """(n,) peak |acceleration| (g) of each snapshot over both channels."""
    return np.maximum(np.abs(record.h).max(axis=1), np.abs(record.v).max(axis=1))


@dataclass(frozen=True)
class FailureCheck:
    """How a record's end of life meets its rig's failure criterion (``Rig.failure_check``).

    Attributes:
        threshold_g: the criterion on a snapshot's peak |acceleration| (g, either channel).
        first_over_min: start (min) of the first snapshot over it, or None (none is).
        snapshots_over: how many snapshots are over it.
        life_min: the record's end (min).
        end_peak_g: the last snapshot's peak (g).
    """

    threshold_g: float
    first_over_min: float | None
    snapshots_over: int
    life_min: float
    end_peak_g: float


@dataclass(frozen=True)
class Rig:
    """A test rig: its bearing's geometry, failure criterion and nominal operating condition.

    Attributes:
        name: the catalogue key or the [bearing] table's ``name`` (default the file's stem).
        geometry: the bearing, SI units.
        failure_threshold_g: the rig's end of life: the first snapshot whose peak |acceleration|
            (either channel) exceeds it, in g (PRONOSTIA: 20 g). None: the end of the record.
        rpm, load_n: nominal condition, used where a command is given none (``probrul simulate``,
            a [data] table without rpm or load_n).
        defaulted: the catalogue keys not given, which took a default or were derived.
        source: the TOML file, or None for a catalogued rig.
    """

    name: str
    geometry: BearingGeometry
    failure_threshold_g: float | None = None
    rpm: float | None = None
    load_n: float | None = None
    defaulted: tuple[str, ...] = ()
    source: str | None = None

    @property
    def catalogued(self) -> bool:
        return self.source is None

    def frequencies(self, rpm: float | None = None) -> FaultFrequencies:
        """FTF, BPFO, BPFI, BSF (Hz) at ``rpm`` (default the rig's nominal speed)."""
        rpm = self.rpm if rpm is None else rpm
        if rpm is None:
            raise ConfigError(f"bearing {self.name!r}: no rpm given and the rig names none")
        return fault_frequencies(self.geometry, rpm)

    def failure_snapshot(self, record: BearingRecord) -> int | None:
        """Index of ``record``'s first snapshot whose peak |acceleration| (h or v) exceeds
        ``failure_threshold_g``, or None (none does, or no threshold is set)."""
        if self.failure_threshold_g is None or record.n_snapshots == 0 or record.h.shape[1] == 0:
            return None
        over = np.flatnonzero(_peak_g(record) > self.failure_threshold_g)
        return int(over[0]) if over.size else None

    def failure_check(self, record: BearingRecord) -> FailureCheck | None:
        """How ``record``'s end meets this rig's criterion, or None (no threshold, or no samples)."""
        if self.failure_threshold_g is None or record.n_snapshots == 0 or record.h.shape[1] == 0:
            return None
        peak = _peak_g(record)
        over = np.flatnonzero(peak > self.failure_threshold_g)
        return FailureCheck(self.failure_threshold_g, float(record.t_s[over[0]]) / 60.0 if over.size else None,
                            int(over.size), float(record.life_min), float(peak[-1]))

    def end_of_life(self, record: BearingRecord) -> BearingRecord:
        """``record`` up to and including its :meth:`failure_snapshot`: the rig's failure;
        unchanged if there is none or it is the last. ``meta["failure"]`` says which snapshot ended it."""
        first = self.failure_snapshot(record)
        if first is None or first == record.n_snapshots - 1:
            return record
        n = first + 1
        failure = {"threshold_g": self.failure_threshold_g, "snapshot": n - 1, "time_s": float(record.t_s[n - 1]),
                   "snapshots_recorded": record.n_snapshots}
        return replace(record, t_s=record.t_s[:n], h=record.h[:n], v=record.v[:n],
                       meta={**record.meta, "failure": failure})

    def note(self) -> str | None:
        """One line naming the defaults used and the values derived, or None (a catalogued rig, or
        every key given)."""
        if self.catalogued or not self.defaulted:
            return None
        g = self.geometry
        derived = {
            "outer_race_diameter_mm": g.outer_race_diameter * 1e3,
            "inner_race_diameter_mm": g.inner_race_diameter * 1e3,
            "dynamic_load_rating_n": g.dynamic_load_rating,
            "static_load_rating_n": g.static_load_rating,
        }
        parts = [f"{k} = {derived[k]:.5g} ({DERIVED_KEYS[k]})" for k in DERIVED_KEYS if k in self.defaulted]
        model = [k for k in CATALOGUE_DEFAULTS if k.startswith(_MODEL_PREFIXES)]
        if all(k in self.defaulted for k in model):  # the usual case: one clause for the nine of them
            parts += [f"{k} = {CATALOGUE_DEFAULTS[k][0]:g} ({CATALOGUE_DEFAULTS[k][1]})"
                      for k in CATALOGUE_DEFAULTS if k in self.defaulted and k not in model]
            parts.append("the masses, stiffness and damping of the 5-DOF model (mass_*, stiffness_*, damping_*) = "
                         "Table III's")
        else:
            parts += [f"{k} = {CATALOGUE_DEFAULTS[k][0]:g} ({CATALOGUE_DEFAULTS[k][1]})"
                      for k in CATALOGUE_DEFAULTS if k in self.defaulted]
        return f"{self.source} [bearing] {self.name!r}: not given, so derived or defaulted: " + "; ".join(parts)


_MODEL_PREFIXES = ("mass_", "stiffness_", "damping_")

#: The two catalogued rigs. PRONOSTIA stopped a run when the vibration exceeded 20 g
#: (shared/phm2012-protocol.md); XJTU-SY's criterion is relative (10 x the healthy amplitude,
#: Wang et al. 2020), so its records end at failure and no threshold is set. Condition 1 of each.
CATALOGUE_RIGS: dict[str, Rig] = {
    "femto": Rig("femto", BEARINGS["femto"], failure_threshold_g=20.0, rpm=1800.0, load_n=4000.0),
    "xjtu": Rig("xjtu", BEARINGS["xjtu"], failure_threshold_g=None, rpm=2100.0, load_n=12000.0),
}

_DATASET_RIGS = {"PRONOSTIA": "femto", "XJTU-SY": "xjtu"}


def dataset_rig(dataset: str) -> Rig | None:
    """The catalogued rig of a record's ``dataset`` (``BearingRecord.dataset``: "PRONOSTIA",
    "XJTU-SY"), or None (a user's own data)."""
    return CATALOGUE_RIGS.get(_DATASET_RIGS.get(dataset, ""))


@dataclass(frozen=True)
class BearingTable:
    """The [bearing] table as written: catalogue units (``probrul.bearings.CATALOGUE_KEYS``), plus
    ``name``, ``failure_threshold_g``, ``rpm`` and ``load_n``. Checked when built; ``rig()`` makes
    the ``Rig``."""

    ball_diameter_mm: float
    pitch_diameter_mm: float
    n_balls: int
    name: str | None = None
    contact_angle_deg: float | None = None
    clearance_um: float | None = None
    eccentricity_um: float | None = None
    outer_race_diameter_mm: float | None = None
    inner_race_diameter_mm: float | None = None
    static_load_rating_n: float | None = None
    dynamic_load_rating_n: float | None = None
    contact_stiffness_n_per_m1_5: float | None = None
    mass_shaft_kg: float | None = None
    mass_pedestal_kg: float | None = None
    mass_resonator_kg: float | None = None
    stiffness_shaft_n_per_m: float | None = None
    stiffness_pedestal_n_per_m: float | None = None
    stiffness_resonator_n_per_m: float | None = None
    damping_shaft_ns_per_m: float | None = None
    damping_pedestal_ns_per_m: float | None = None
    damping_resonator_ns_per_m: float | None = None
    failure_threshold_g: float | None = None
    rpm: float | None = None
    load_n: float | None = None

    def __post_init__(self) -> None:
        for key in ("failure_threshold_g", "rpm", "load_n"):
            value = getattr(self, key)
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ConfigError(f"{key} must be a positive number, was {value!r}")
        self.rig("", "user rig")  # every geometry key checked now, so that _build's message names the file

    def rig(self, source: str, default_name: str) -> Rig:
        """The ``Rig`` this table describes; ``default_name`` if it gives no ``name``."""
        name = self.name or default_name
        geometry, defaulted = geometry_from_catalogue(name, **{k: getattr(self, k) for k in CATALOGUE_KEYS})
        return Rig(name, geometry, self.failure_threshold_g, self.rpm, self.load_n, defaulted, source)


def rig_from_table(table, path: str | Path, section: str = "bearing") -> Rig:
    """The ``Rig`` of a [bearing] table of the TOML file ``path``; ConfigError naming file and key."""
    built = _build(BearingTable, table, Path(path), section)
    return built.rig(str(path), Path(path).stem)


def load_rig(spec: str | Path) -> Rig:
    """A catalogued rig by name ("femto", "xjtu") or the [bearing] table of a TOML file (a rig
    file, a [data] layout file or a task file); raises ConfigError."""
    text = str(spec)
    if text in CATALOGUE_RIGS:
        return CATALOGUE_RIGS[text]
    path = Path(text)
    if path.suffix != ".toml" and not path.is_file():
        raise ConfigError(f"unknown bearing {text!r}: choose {', '.join(CATALOGUE_RIGS)} or a TOML file "
                          "holding a [bearing] table")
    raw = read_toml(path, "bearing file")
    if "bearing" not in raw:
        raise ConfigError(f"{path}: no [bearing] table (it needs at least ball_diameter_mm, pitch_diameter_mm "
                          "and n_balls; see docs/tasks.md)")
    return rig_from_table(raw["bearing"], path)
