"""Every schema of probrul in one place, below the code that uses it.

- ``task``: a task TOML file -> validated, frozen dataclasses (docs/tasks.md): ``load_task``.
- ``calibration``: ``CalibrationConfig``, the [calibration] table and ``probrul calibrate``.
- ``variants``: Table VIII's variants (``VARIANTS``), one table for config, fit and training.

Command-line flags of ``probrul`` are generated from these dataclasses (``probrul.cli``), so a
default is stated once, here.
"""

from probrul.config.calibration import CalibrationConfig
from probrul.config.task import (
    BearingRef,
    FptConfig,
    NetworkConfig,
    Task,
    VariantConfig,
    check_task_data,
    load_task,
    override_task,
    require_task_data,
)
from probrul.config.variants import VARIANTS, Variant

__all__ = [
    "VARIANTS",
    "BearingRef",
    "CalibrationConfig",
    "FptConfig",
    "NetworkConfig",
    "Task",
    "Variant",
    "VariantConfig",
    "check_task_data",
    "load_task",
    "override_task",
    "require_task_data",
]
