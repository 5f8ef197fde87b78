"""Every schema of probrul in one place, below the code that uses it.

- ``task``: a task TOML file -> validated, frozen dataclasses (docs/tasks.md): ``load_task``.
- ``calibration``: ``CalibrationConfig``, the [calibration] table and ``probrul calibrate``.
- ``variants``: Table VIII's variants (``VARIANTS``), one table for config, fit and training.
- ``bearing``: the [bearing] table, a user's rig in catalogue units, or a catalogued rig by
  name (``load_rig``; ``--bearing NAME|FILE.toml``).
- ``data``: the [data] table, a user's own file layout (``load_data_spec``; ``--data-layout``).

Command-line flags of ``probrul`` are generated from these dataclasses (``probrul.cli``), so a
default is stated once, here.
"""

from probrul.config.bearing import CATALOGUE_RIGS, FailureCheck, Rig, dataset_rig, load_rig
from probrul.config.calibration import CalibrationConfig
from probrul.config.data import DataSpec, load_data_spec
from probrul.config.task import (
    BearingRef,
    FptConfig,
    NetworkConfig,
    StackConfig,
    Task,
    VariantConfig,
    check_task_data,
    load_task,
    override_task,
    require_task_data,
)
from probrul.config.variants import VARIANTS, Variant

__all__ = [
    "CATALOGUE_RIGS",
    "FailureCheck",
    "VARIANTS",
    "BearingRef",
    "CalibrationConfig",
    "DataSpec",
    "FptConfig",
    "NetworkConfig",
    "Rig",
    "StackConfig",
    "Task",
    "Variant",
    "VariantConfig",
    "check_task_data",
    "dataset_rig",
    "load_data_spec",
    "load_rig",
    "load_task",
    "override_task",
    "require_task_data",
]
