"""Task TOML files -> validated, frozen dataclasses (the schema is in docs/tasks.md).

::

    tasks/F1.toml ──tomllib──> dict ──unknown keys, types, ranges──> Task
    Task ──check_task_data──> bearings missing under the data root
         ──require_task_data─> {BearingRef: path} or DataError saying where to put the data

Every section has defaults (the paper's, where it gives them: Table IV for [network], Section
IV-B for [calibration]), so a task file holds only its bearings and what it changes; there is no
``extends``. Unknown keys are errors naming the file, the section and the nearest valid key.

[calibration] is ``probrul.config.calibration.CalibrationConfig`` itself (its keys, defaults and
checks, less ``max_snapshots`` and ``record_set``), plus ``preset`` (named settings the table's
keys override: "criticism", what ``probrul diagnose`` calibrates with) and ``models`` (a damage
model per bearing, e.g. what ``probrul diagnose`` selected for each); [variant] names a row of
``probrul.config.variants.VARIANTS``. Importing this module pulls in neither torch nor the
simulator; only a [priors] table is checked against the models' sites, when a task is loaded.

Bearing ids are ``[dataset:]BearingC_N``: ``pronostia:Bearing1_1`` or ``xjtu:Bearing1_1`` (the two
datasets number their bearings alike); an unqualified id takes ``[task] dataset``.
"""

from __future__ import annotations

import dataclasses
import re
import types
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from probrul.config._schema import _build, _coerce, _reject_unknown, read_toml
from probrul.config.bearing import Rig, rig_from_table
from probrul.config.calibration import PRESETS, CalibrationConfig
from probrul.config.data import data_layout
from probrul.config.variants import VARIANTS, Variant
from probrul.data.fpt import FptRule
from probrul.data.layouts import GenericLayout
from probrul.data.readers import DATASET_FOLDERS, bearing_paths, load_bearing, locate_bearing, resolve_data_path
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError, DataError
from probrul.features.timeseries import N_FEATURES

DATASETS = tuple(DATASET_FOLDERS)  # "pronostia", "xjtu"
# bearings per operating condition: PRONOSTIA 7, 7, 3 (PHM 2012); XJTU-SY 5 each (Wang et al. 2020)
_BEARINGS_PER_CONDITION = {"pronostia": {1: 7, 2: 7, 3: 3}, "xjtu": {1: 5, 2: 5, 3: 5}}
_BEARING_REF = re.compile(r"^(?:(?P<dataset>[a-z]+):)?(?P<bearing>Bearing(?P<c>\d+)_(?P<n>\d+))$")
_USER_REF = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")  # a bearing of a [data] layout: its folder or file name
_XJTU_LAYOUT = "<root>/xjtu/35Hz12kN/Bearing1_1/1.csv"
_PRONOSTIA_LAYOUT = "<root>/femto/Bearing1_1.npz or <root>/pronostia/Learning_set/Bearing1_1/acc_00001.csv"


def _positive(obj, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if not value > 0:
            raise ConfigError(f"{name} must be positive, was {value!r}")


@dataclass(frozen=True, order=True)
class BearingRef:
    """One bearing of one dataset; ``str()`` gives the id syntax, ``xjtu:Bearing1_1``."""

    dataset: str
    bearing: str

    def __str__(self) -> str:
        return f"{self.dataset}:{self.bearing}"

    @classmethod
    def parse(cls, text: str, default_dataset: str | None = None) -> BearingRef:
        """``"xjtu:Bearing1_1"``, or ``"Bearing1_1"`` with ``default_dataset``; raises ConfigError."""
        m = _BEARING_REF.match(text) if isinstance(text, str) else None
        if m is None:
            raise ConfigError(
                f"bearing id {text!r} must look like 'pronostia:Bearing1_1' or 'xjtu:Bearing2_3' "
                "(or 'Bearing1_1' with [task] dataset set)"
            )
        dataset = m.group("dataset") or default_dataset
        if dataset is None:
            raise ConfigError(
                f"bearing {text!r} names no dataset; write 'pronostia:{text}' or 'xjtu:{text}', or set [task] dataset"
            )
        if dataset not in DATASETS:
            raise ConfigError(f"bearing {text!r}: unknown dataset {dataset!r}; choose one of {', '.join(DATASETS)}")
        c, n = int(m.group("c")), int(m.group("n"))
        per_condition = _BEARINGS_PER_CONDITION[dataset]
        if not 1 <= n <= per_condition.get(c, 0):
            have = ", ".join(f"Bearing{k}_1..{k}_{v}" for k, v in per_condition.items())
            raise ConfigError(f"bearing {text!r}: {dataset} has {have}")
        return cls(dataset, m.group("bearing"))

    @classmethod
    def parse_user(cls, text: str, dataset: str) -> BearingRef:
        """A bearing of a [data] layout: its id (folder or file name), optionally ``<dataset>:id``."""
        name = text.split(":", 1)[1] if isinstance(text, str) and text.startswith(f"{dataset}:") else text
        if not (isinstance(name, str) and _USER_REF.match(name)):
            raise ConfigError(f"bearing id {text!r} must be the name of a bearing's folder or file under the data "
                              "root (letters, digits, '_', '.', '-')")
        return cls(dataset, name)


@dataclass(frozen=True)
class FptConfig:
    """[fpt]: the kurtosis rule (``FptRule`` fields) and optional fixed FPTs (min) by bearing."""

    rule: FptRule = FptRule()
    # read-only mappings do not hash; hash=False keeps the frozen dataclass hashable
    fixed_min: Mapping[BearingRef, float] = field(default_factory=lambda: types.MappingProxyType({}), hash=False)

    def fixed(self, ref: BearingRef) -> float | None:
        """The fixed FPT of ``ref`` in minutes, or None to apply the rule."""
        return self.fixed_min.get(ref)


# These keys of [calibration] are not task settings: a fit needs every snapshot calibrated, and the
# recorded summaries only serve model criticism.
_NOT_TASK_CALIBRATION = {
    "max_snapshots": "a fit calibrates every snapshot of each life",
    "record_set": "recorded summaries serve model criticism (probrul.inference.criticism), not fits",
}


#: [network] interval: the BDDN's posterior predictive, that widened by held-out source error
#: (probrul.inference.intervals), or a conformal distribution on the same held-out predictions
#: (probrul.inference.conformal)
INTERVAL_METHODS = ("posterior", "held_out_source", "conformal")


@dataclass(frozen=True)
class NetworkConfig:
    """[network]: Table IV hyperparameters, plus sizes the paper leaves out (probrul's choices).

    Attributes:
        optimizer, learning_rate, iterations, batch_size, dropout, alpha: Table IV (alpha weighs
            the adversarial term of eq. 26).
        gru_hidden: hidden units of the Bayesian GRU (not in the paper).
        cnn_channels: channels of each Bayesian CNN block (not in the paper).
        n_features: time-series features kept after ranking (the paper's 16 of 32).
        image_size: CWT image side in pixels (80).
        seq_len: snapshots per GRU window L, the current one and L - 1 before it (not in the
            paper; 8 snapshots are 8 min at the 60 s cadence).
        interval: "posterior" (the paper's: the BDDN's posterior predictive),
            "held_out_source" (widened by the error on held-out source bearings,
            ``probrul.inference.intervals``; one extra training per source bearing) or
            "conformal" (a conformal predictive distribution fitted on the same held-out
            predictions, ``probrul.inference.conformal``).
        elapsed_input: also give the RUL regressor the time since FPT, in units of the mean
            source life after FPT (not in the paper; it bypasses the feature extractor and the
            discriminators, ``probrul.models.bddn``).
    """

    optimizer: str = "adam"
    learning_rate: float = 5e-4
    iterations: int = 1000
    batch_size: int = 256
    dropout: float = 0.2
    alpha: float = 0.25
    gru_hidden: int = 64
    cnn_channels: tuple[int, ...] = (16, 32)
    n_features: int = 16
    image_size: int = 80
    seq_len: int = 8
    interval: str = "posterior"
    elapsed_input: bool = False

    def __post_init__(self) -> None:
        if self.interval not in INTERVAL_METHODS:
            raise ConfigError(f"interval must be one of {', '.join(map(repr, INTERVAL_METHODS))}, was {self.interval!r}")
        if self.optimizer != "adam":
            raise ConfigError(f"optimizer must be 'adam' (Table IV; no other is wired), was {self.optimizer!r}")
        _positive(self, "learning_rate", "iterations", "batch_size", "gru_hidden", "image_size", "seq_len")
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"dropout must be in [0, 1), was {self.dropout!r}")
        if not self.alpha >= 0:
            raise ConfigError(f"alpha must be >= 0, was {self.alpha!r}")
        if not self.cnn_channels or min(self.cnn_channels) < 1:
            raise ConfigError(
                f"cnn_channels must be a non-empty list of positive integers, was {list(self.cnn_channels)!r}"
            )
        if not 1 <= self.n_features <= N_FEATURES:
            raise ConfigError(f"n_features must be in 1..{N_FEATURES} (Table II), was {self.n_features!r}")


#: [stack] interval: the stack's mixture made conformal where that helps held-out bearings,
#: always, or never (probrul.pipeline.prognosis)
STACK_INTERVALS = ("auto", "conformal", "mixture")


@dataclass(frozen=True)
class StackConfig:
    """[stack]: the stacked predictor (``probrul predict --method stack``, LOBO, ``probrul phm2012``).

    Attributes:
        interval: "auto" (the conformal step where it lowers the held-out source bearings'
            CRPS, each predicted by a fit to the others), "conformal" (always: the interval's
            coverage is set by the held-out bearings, at the CRPS's expense where they say so) or
            "mixture" (never: the mixture's own spread).
    """

    interval: str = "auto"

    def __post_init__(self) -> None:
        if self.interval not in STACK_INTERVALS:
            raise ConfigError(f"interval must be one of {', '.join(map(repr, STACK_INTERVALS))}, was {self.interval!r}")


@dataclass(frozen=True)
class VariantConfig:
    """[variant]: the model variant of Table VIII or a baseline.

    Attributes:
        name: "full" (the proposed model), "V1".."V6", "dann" or "mmd".
        snr_db: V4 and V6: SNR (dB) of the white noise added to the simulated signals (10).
        bias: V5 and V6: alpha of theta_alpha = theta + alpha (theta_0 - theta) applied to the
            calibrated parameters (the paper runs +0.1 and -0.1; one task file per sign).
    """

    name: str = "full"
    snr_db: float | None = None
    bias: float | None = None

    def __post_init__(self) -> None:
        if self.name not in VARIANTS:
            raise ConfigError(f"variant name must be one of {', '.join(VARIANTS)}, was {self.name!r}")
        spec = self.spec
        for key, default, flag in (("snr_db", spec.default_snr_db, "noisy"), ("bias", spec.default_bias, "biased")):
            value = getattr(self, key)
            if value is not None and default is None:
                users = [n for n, v in VARIANTS.items() if getattr(v, flag)]
                raise ConfigError(f"{key} applies only to variants {', '.join(users)}, not {self.name!r}; remove it")
            if value is None:
                object.__setattr__(self, key, default)
        if self.bias is not None and not (-1 < self.bias < 1 and self.bias != 0):
            raise ConfigError(f"bias must be in (-1, 1) and not 0, was {self.bias!r}")

    @property
    def spec(self) -> Variant:
        """The row of Table VIII (``probrul.config.variants.VARIANTS``) this variant runs."""
        return VARIANTS[self.name]

    @property
    def augment(self) -> bool:
        """Train on calibrated simulations as well as measurements."""
        return self.spec.augment

    @property
    def physics_weights(self) -> bool:
        """Weigh the source discriminators by eq. 28 (else equally)."""
        return self.spec.physics_weights


@dataclass(frozen=True)
class Task:
    """One transfer task: bearings and the settings of every stage.

    Attributes:
        name: e.g. "F1".
        path: the TOML file it came from.
        source: labelled training bearings (Table V "Training").
        adaptation: unlabelled target bearings seen in training (Table V "Validation").
        test: target bearings never seen in training.
        data: data root given by the file (relative to it), None for the default.
        seed: seed of every random stage unless a section sets its own.
        bearing: the [bearing] table: the rig of every bearing of the task (its geometry replaces
            the one the data tells; its failure criterion ends each life), or None.
        data_layout: the [data] table: every bearing is read in this layout (``GenericReader``)
            and its ids are folder or file names under the data root, or None (PRONOSTIA, XJTU-SY).
        calibration_models: [calibration] models: the damage model of the bearings it names (e.g.
            the one ``probrul diagnose`` selected for each); the others calibrate ``calibration.model``.
    """

    name: str
    path: Path
    source: tuple[BearingRef, ...]
    adaptation: tuple[BearingRef, ...]
    test: tuple[BearingRef, ...]
    data: Path | None = None
    fpt: FptConfig = FptConfig()
    calibration: CalibrationConfig = CalibrationConfig()
    priors: Mapping[str, Mapping] = field(default_factory=lambda: types.MappingProxyType({}), hash=False)
    network: NetworkConfig = NetworkConfig()
    stack: StackConfig = StackConfig()
    variant: VariantConfig = VariantConfig()
    seed: int = 0
    bearing: Rig | None = None
    data_layout: GenericLayout | None = None
    calibration_models: Mapping[BearingRef, str] = field(default_factory=lambda: types.MappingProxyType({}),
                                                         hash=False)

    def calibration_of(self, ref: BearingRef) -> CalibrationConfig:
        """The [calibration] of bearing ``ref``: the task's, with its own model where
        ``calibration_models`` names one."""
        model = self.calibration_models.get(ref)
        return self.calibration if model is None else dataclasses.replace(self.calibration, model=model)

    @property
    def bearings(self) -> tuple[BearingRef, ...]:
        """Every bearing of the task: source, then adaptation, then test."""
        return self.source + self.adaptation + self.test

    def data_root(self) -> Path:
        """``data`` if the file gave one, else ``resolve_data_path()`` ($PROBRUL_DATA, ../shared/data)."""
        return resolve_data_path(self.data)

    def read_kwargs(self) -> dict:
        """``layout`` and ``geometry`` for ``probrul.data.readers``: the task's [data] and [bearing]."""
        return {"layout": self.data_layout, "geometry": None if self.bearing is None else self.bearing.geometry}

    def load_record(self, path: str | Path) -> BearingRecord:
        """The bearing at ``path`` as this task reads it: in its [data] layout, with its [bearing]
        rig, cut at the rig's failure criterion (``Rig.end_of_life``)."""
        record = load_bearing(path, **self.read_kwargs())
        return record if self.bearing is None else self.bearing.end_of_life(record)


@dataclass(frozen=True)
class _TaskTable:
    """The raw [task] table, before bearing ids are parsed."""

    name: str
    source: tuple[str, ...]
    test: tuple[str, ...]
    adaptation: tuple[str, ...] = ()
    dataset: str | None = None
    data: str | None = None


_TOP_LEVEL = ("task", "fpt", "calibration", "priors", "network", "stack", "variant", "seed", "bearing", "data")


def load_task(path: str | Path) -> Task:
    """Read and validate a task TOML file (schema: docs/tasks.md); raises ConfigError."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(f"{path}: no such task file; the shipped ones are tasks/A1..A6, B1..B8 and F1..F6.toml")
    raw = read_toml(path, "task file")
    _reject_unknown(raw, _TOP_LEVEL, path, None)
    seed = _coerce(raw.get("seed", 0), int, f"{path}: seed")
    if "task" not in raw:
        raise ConfigError(f"{path}: no [task] table; it needs at least name, source and test")
    table = _build(_TaskTable, raw["task"], path, "task")
    rig = rig_from_table(raw["bearing"], path) if "bearing" in raw else None
    layout = data_layout(raw["data"], path, rig) if "data" in raw else None
    if layout is not None:
        if table.dataset is not None:
            raise ConfigError(f"{path}: [task] dataset names a shipped dataset; with a [data] table the bearings "
                              "are read in its layout, so remove dataset")
        if rig is None:
            raise ConfigError(f"{path}: a [data] table needs a [bearing] table: nothing in the files tells the rig")
    if table.dataset is not None and table.dataset not in DATASETS:
        raise ConfigError(f"{path}: [task] dataset must be one of {', '.join(DATASETS)}, was {table.dataset!r}")
    roles = {role: _refs(getattr(table, role), table.dataset, path, role, layout)
             for role in ("source", "adaptation", "test")}
    _check_roles(roles, path)
    calibration = _calibration(raw.get("calibration", {}), seed, path)
    priors = _priors(raw.get("priors", {}), calibration.model, path)
    task_bearings = {ref for refs in roles.values() for ref in refs}
    return Task(
        name=table.name,
        path=path,
        **roles,
        data=None if table.data is None else path.parent / Path(table.data).expanduser(),
        fpt=_fpt(raw.get("fpt", {}), table.dataset, task_bearings, path, layout),
        calibration=calibration,
        priors=priors,
        network=_build(NetworkConfig, raw.get("network", {}), path, "network"),
        stack=_build(StackConfig, raw.get("stack", {}), path, "stack"),
        variant=_build(VariantConfig, raw.get("variant", {}), path, "variant"),
        seed=seed,
        bearing=rig,
        data_layout=layout,
        calibration_models=_calibration_models(raw.get("calibration", {}), table.dataset, task_bearings, path, layout),
    )


def override_task(
    task: Task, *, seed: int | None = None, variant: str | None = None, iterations: int | None = None,
    interval: str | None = None, elapsed_input: bool | None = None,
) -> Task:
    """``task`` with the CLI's overrides: the training seed (not the calibration's), a variant
    name (its own defaults of snr_db and bias), the training iterations, the interval method and
    whether the regressor sees the elapsed time."""
    if seed is not None:
        task = dataclasses.replace(task, seed=seed)
    if variant is not None:
        task = dataclasses.replace(task, variant=VariantConfig(name=variant))
    network = {k: v for k, v in dict(iterations=iterations, interval=interval, elapsed_input=elapsed_input).items()
               if v is not None}
    if network:
        task = dataclasses.replace(task, network=dataclasses.replace(task.network, **network))
    return task


def check_task_data(task: Task) -> list[BearingRef]:
    """The bearings of ``task`` not found under ``task.data_root()`` (empty: all present)."""
    root = task.data_root()
    if task.data_layout is not None:
        return [ref for ref, p in _layout_paths(task).items() if p is None]
    return [ref for ref in task.bearings if locate_bearing(root, ref.dataset, ref.bearing) is None]


def require_task_data(task: Task) -> dict[BearingRef, Path]:
    """The path of every bearing of ``task``; DataError listing the missing ones and where they go."""
    root = task.data_root()
    if task.data_layout is not None:
        paths = _layout_paths(task)
        missing = [ref for ref, p in paths.items() if p is None]
        if missing:
            raise DataError(f"{task.path}: {len(missing)} bearing(s) of task {task.name} not under {root} in its "
                            f"[data] layout: {', '.join(r.bearing for r in missing)}; `probrul data info {root} "
                            f"--data-layout {task.path}` lists the bearings it finds")
        return paths
    paths = {ref: locate_bearing(root, ref.dataset, ref.bearing) for ref in task.bearings}
    missing = [ref for ref, p in paths.items() if p is None]
    if not missing:
        return paths
    hints = []
    if any(ref.dataset == "xjtu" for ref in missing):
        hints.append(
            "XJTU-SY is not shipped with probrul (a 4-5 GB zip from its authors, Wang et al., IEEE Trans. "
            f"Reliab. 2020): unzip it so that {_XJTU_LAYOUT} exists (a symlink <root>/xjtu -> the unzipped "
            "folder will do)"
        )
    if any(ref.dataset == "pronostia" for ref in missing):
        hints.append(f"PRONOSTIA bearings go in {_PRONOSTIA_LAYOUT}")
    raise DataError(
        f"{task.path}: {len(missing)} bearing(s) of task {task.name} not under {root}: "
        f"{', '.join(map(str, missing))}. " + "; ".join(hints)
        + ". Then set PROBRUL_DATA=<root> (or [task] data); shared/data is read-only, so make a new "
        "root holding a femto symlink to it and the xjtu folder."
    )


# --------------------------------------------------------------------------- helpers


def _layout_paths(task: Task) -> dict[BearingRef, Path | None]:
    """Each bearing of a task with a [data] layout -> its path under the data root, or None."""
    found: dict[str, list[Path]] = {}
    for reader, p in bearing_paths(task.data_root(), **task.read_kwargs()):
        found.setdefault(reader.bearing_id(p), []).append(p)
    paths = {}
    for ref in task.bearings:
        hits = found.get(ref.bearing, [])
        if len(hits) > 1:
            raise DataError(f"{task.data_root()}: bearing {ref.bearing!r} is ambiguous ({', '.join(map(str, hits))})")
        paths[ref] = hits[0] if hits else None
    return paths


def _refs(ids: tuple[str, ...], dataset: str | None, path: Path, role: str,
          layout: GenericLayout | None = None) -> tuple[BearingRef, ...]:
    try:
        if layout is not None:
            return tuple(BearingRef.parse_user(i, layout.dataset) for i in ids)
        return tuple(BearingRef.parse(i, dataset) for i in ids)
    except ConfigError as exc:
        raise ConfigError(f"{path}: [task] {role}: {exc}") from None


def _check_roles(roles: dict[str, tuple[BearingRef, ...]], path: Path) -> None:
    """Each role non-repeating, source and test non-empty, test disjoint from training bearings."""
    for role in ("source", "test"):
        if not roles[role]:
            raise ConfigError(f"{path}: [task] {role} must list at least one bearing")
    seen: dict[BearingRef, str] = {}
    for role, refs in roles.items():
        for ref in refs:
            if ref in seen:
                raise ConfigError(
                    f"{path}: [task] {ref} is listed in {seen[ref]} and {role}; a bearing has one role "
                    "(test bearings are never seen in training)"
                )
            seen[ref] = role


def _fpt(table, dataset: str | None, task_bearings: set[BearingRef], path: Path,
         layout: GenericLayout | None = None) -> FptConfig:
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [fpt] must be a table, was {type(table).__name__} {table!r}")
    rule_table = {k: v for k, v in table.items() if k != "fixed_min"}
    rule = _build(FptRule, rule_table, path, "fpt") if rule_table else FptRule()
    fixed_raw = table.get("fixed_min", {})
    if not isinstance(fixed_raw, dict):
        raise ConfigError(
            f'{path}: [fpt] fixed_min must be a table like {{ "xjtu:Bearing1_1" = 78 }}, was {fixed_raw!r}'
        )
    fixed = {}
    for key, minutes in fixed_raw.items():
        try:
            ref = BearingRef.parse_user(key, layout.dataset) if layout else BearingRef.parse(key, dataset)
        except ConfigError as exc:
            raise ConfigError(f"{path}: [fpt] fixed_min: {exc}") from None
        if ref not in task_bearings:
            raise ConfigError(f"{path}: [fpt] fixed_min names {ref}, which is not a bearing of this task")
        minutes = _coerce(minutes, float, f"{path}: [fpt] fixed_min {key}")
        if not minutes >= 0:
            raise ConfigError(f"{path}: [fpt] fixed_min {key} must be >= 0 minutes, was {minutes!r}")
        fixed[ref] = minutes
    return FptConfig(rule, types.MappingProxyType(fixed))


def _calibration(table, seed: int, path: Path) -> CalibrationConfig:
    """[calibration] as ``CalibrationConfig``: ``preset``'s settings (``PRESETS``) or the defaults,
    then the table's own; seed defaults to ``seed``. ``models`` is read by :func:`_calibration_models`."""
    preset = None
    if isinstance(table, dict):
        for key, why in _NOT_TASK_CALIBRATION.items():
            if key in table:
                raise ConfigError(f"{path}: [calibration] {key} is not a task setting ({why}); remove it")
        preset = table.get("preset")
        if preset is not None and preset not in PRESETS:
            raise ConfigError(f"{path}: [calibration] preset must be one of {', '.join(PRESETS)}, was {preset!r}")
        table = {k: v for k, v in table.items() if k not in ("preset", "models")}
    calibration = _build(CalibrationConfig, table, path, "calibration")
    if preset is not None:  # the table's keys, validated above, over the preset's
        calibration = PRESETS[preset](**{key: getattr(calibration, key) for key in table})
    if "seed" not in table:
        calibration = dataclasses.replace(calibration, seed=seed)
    if not calibration.ensemble >= 1:
        raise ConfigError(f"{path}: [calibration] ensemble must be positive, was {calibration.ensemble!r}")
    return calibration


def _calibration_models(table, dataset: str | None, task_bearings: set[BearingRef], path: Path,
                        layout: GenericLayout | None = None) -> Mapping[BearingRef, str]:
    """[calibration] models = { "Bearing1_1" = "slip", ... }: a damage model per bearing of the task."""
    raw = table.get("models", {}) if isinstance(table, dict) else {}
    if not isinstance(raw, dict):
        raise ConfigError(f'{path}: [calibration] models must be a table like {{ "Bearing1_1" = "slip" }}, was {raw!r}')
    from probrul.models.extensions import get_variant  # pulls in torch and pyro

    models = {}
    for key, model in raw.items():
        try:
            ref = BearingRef.parse_user(key, layout.dataset) if layout else BearingRef.parse(key, dataset)
            get_variant(_coerce(model, str, f"{path}: [calibration] models {key}"))
        except ConfigError as exc:
            raise ConfigError(f"{path}: [calibration] models: {exc}") from None
        if ref not in task_bearings:
            raise ConfigError(f"{path}: [calibration] models names {ref}, which is not a bearing of this task")
        models[ref] = model
    return types.MappingProxyType(models)


def _priors(table, model: str, path: Path) -> Mapping[str, Mapping]:
    """The [priors] table as given, after ``probrul.models.priors.resolve_priors`` accepted it."""
    if not isinstance(table, dict):
        raise ConfigError(f"{path}: [priors] must be a table of site = {{ dist = ..., ... }}, was {table!r}")
    if table:
        from probrul.models.extensions import variant_priors  # pulls in torch and pyro
        from probrul.models.priors import resolve_priors

        try:
            resolve_priors(variant_priors(model), table, nonnegative=True)
        except ConfigError as exc:
            raise ConfigError(f"{path}: [priors] {exc}") from None
    return types.MappingProxyType({site: types.MappingProxyType(dict(spec)) for site, spec in table.items()})

