"""[calibration]: the settings of one calibration run (Section IV-B of the paper, Algorithm 1).

The schema of ``probrul calibrate``, of a task file's ``[calibration]`` table and of the
calibrations behind ``probrul fit``: one dataclass, its defaults and checks, used by all three.
What each setting does is told in ``probrul.inference.calibrate``, which runs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probrul.errors import ConfigError

LIKELIHOODS = ("summaries", "correlation")
MODEL_VARIANCES = ("particle", "pooled")
SUMMARY_SD_METHODS = ("std", "robust")
RIGS = ("paper", "learned")
RESPONSES = ("5dof", "linear")


@dataclass(frozen=True)
class CalibrationConfig:
    """Settings of one calibration run (defaults: the paper's 100 particles, 60 s cadence).

    ``rate_walk`` and ``noise_scale`` go to :class:`DamageStateModel`; ``ensemble_spread`` is
    the relative spread of the T reference models of eq. 16; ``jump_rate`` allows sudden
    damage events (see :class:`DamageStateModel`); ``shrinkage`` is the Liu-West
    kernel applied to width, depth and rates after each resampling (1 switches it off), and
    ``min_log_sd`` the floor of its spread (log units); ``size_log_sd_floor``, if set, is that
    floor for the width and depth instead (``probrul.inference.calibrate``). ``held_sites``:
    extension sites the kernel leaves alone, held where their prior put them.
    ``likelihood_dof``: Student-t errors of that many degrees of freedom on the summaries (None:
    Gaussian), so one impulsive snapshot cannot force a damage jump that monotone growth never
    undoes. ``model``, ``model_variance``, ``summary_sd_method``, ``record_set``, ``noise_g``,
    ``site_walk`` and ``warmup_temper``: ``probrul.inference.calibrate``'s module docstring.
    ``rig``: "paper" simulates the paper's rig (its resonator, white noise of eq. 15); "learned"
    carries the defect response through the rig learned from the record's healthy start and
    adds measured healthy snapshots as the background (``probrul.models.rig``).
    ``response``: "5dof" runs the 5-DOF model at each particle's defect; "linear" (learned rig
    only) scales the response of the rig's reference spall by the particle's defect area
    relative to it (``probrul.inference.calibrate``).
    """

    cadence_s: float = 60.0
    particles: int = 100
    ensemble: int = 5
    ensemble_spread: float = 0.1
    seed: int = 0
    summary_set: str = "rms_kurtosis"
    likelihood: str = "summaries"
    location: str = "outer"
    ess_threshold: float = 0.5
    baseline_snapshots: int = 10
    summary_sd_floor: float = 0.1
    rate_walk: float = 0.02
    noise_scale: float = 0.1
    shrinkage: float = 0.9
    min_log_sd: float = 0.05
    size_log_sd_floor: float | None = None
    held_sites: tuple[str, ...] = ()
    jump_rate: float = 0.01
    max_snapshots: int | None = None
    model: str = "base"
    model_variance: str = "particle"
    likelihood_dof: float | None = 4.0
    summary_sd_method: str = "std"
    record_set: str | None = None
    noise_g: tuple[float, float] | None = None
    site_walk: float = 0.0
    warmup_temper: float = 1.0
    rig: str = "paper"
    response: str = "5dof"

    def __post_init__(self):
        if self.cadence_s <= 0:
            raise ConfigError(f"cadence_s must be > 0, was {self.cadence_s}")
        if self.particles < 2:
            raise ConfigError(f"particles must be >= 2, was {self.particles}")
        if self.likelihood not in LIKELIHOODS:
            raise ConfigError(f"likelihood must be one of {LIKELIHOODS}, was {self.likelihood!r}")
        if self.location not in ("outer", "inner"):
            raise ConfigError(f"location must be 'outer' or 'inner', was {self.location!r}")
        if self.baseline_snapshots < 2:
            raise ConfigError(f"baseline_snapshots must be >= 2, was {self.baseline_snapshots}")
        # the vocabularies live with the models that implement them (a layer below)
        from probrul.models.extensions import get_variant
        from probrul.models.likelihood import summary_names

        summary_names(self.summary_set)
        sites = get_variant(self.model).sites
        if unknown := sorted(set(self.held_sites) - set(sites)):
            raise ConfigError(f"held_sites {unknown} are not sites of model {self.model!r}: choose among {list(sites)}")
        if self.model_variance not in MODEL_VARIANCES:
            raise ConfigError(f"model_variance must be one of {MODEL_VARIANCES}, was {self.model_variance!r}")
        if self.summary_sd_method not in SUMMARY_SD_METHODS:
            raise ConfigError(f"summary_sd_method must be one of {SUMMARY_SD_METHODS}, was {self.summary_sd_method!r}")
        if self.record_set is not None:
            summary_names(self.record_set)
        if self.rig not in RIGS:
            raise ConfigError(f"rig must be one of {RIGS}, was {self.rig!r}")
        if self.response not in RESPONSES:
            raise ConfigError(f"response must be one of {RESPONSES}, was {self.response!r}")
        if self.response == "linear" and self.rig != "learned":
            raise ConfigError('response = "linear" scales the defect response alone, which needs rig = "learned"')
        for name in ("min_log_sd", "size_log_sd_floor"):
            value = getattr(self, name)
            if value is not None and not (np.isfinite(value) and value >= 0):
                raise ConfigError(f"{name} must be a number >= 0, was {value!r}")
        if not 0 < self.warmup_temper <= 1:
            raise ConfigError(f"warmup_temper must lie in (0, 1], was {self.warmup_temper!r}")
        if self.noise_g is not None and not (
            len(self.noise_g) == 2 and all(np.isfinite(g) and g >= 0 for g in self.noise_g)
        ):
            raise ConfigError(f"noise_g must be two stds >= 0 (g), horizontal and vertical, was {self.noise_g!r}")


#: The summary sets of model criticism (``probrul.models.likelihood``): weighed by its
#: calibrations, and recorded for its checks.
LIKELIHOOD_SET = "criticism"
CHECK_SET = "criticism_checks"


def criticism_calibration(**overrides) -> CalibrationConfig:
    """The calibration settings criticism uses: ``CalibrationConfig`` defaults plus the shared
    summary set, the pooled eq. 16 variance, the robust noise sd and recorded predictions."""
    settings = dict(
        rig="learned",
        response="linear",
        # The linear response makes a particle cheap, and a defect invisible for half the record
        # needs many: on two clear independent nulls whose growth 100 particles lost (13-14
        # checks failing), 300 followed it and failed none.
        particles=300,
        ensemble=2,  # members here are noise draws of one model (ensemble_spread 0), not eq. 16's T
        summary_set=LIKELIHOOD_SET,
        record_set=CHECK_SET,
        model_variance="pooled",
        summary_sd_method="robust",
        ensemble_spread=0.0,
        summary_sd_floor=0.2,
        likelihood_dof=None,
        jump_rate=0.0,
        # The rates must be able to move: 100 particles cannot cover the prior's rates finely
        # enough for a defect that is invisible for half the record, and the linear response
        # (one reference spall, scaled) makes a walked rate safe, since a larger defect is
        # always a louder one.
        rate_walk=0.05,
        min_log_sd=0.0,
        # A cloud that narrowed while the defect was invisible must be able to catch its rise
        # (``probrul.inference.calibrate``); the rates keep no floor.
        size_log_sd_floor=0.2,
        site_walk=0.03,
        warmup_temper=0.1,
        shrinkage=0.95,
    )
    settings.update(overrides)
    if "response" not in overrides and settings["rig"] != "learned":
        settings["response"] = "5dof"  # the paper's rig has no defect-free reference to scale against
    if "rate_walk" not in overrides and settings["response"] != "linear":
        # Under the 5-DOF response a walked rate is not safe (a faster-grown defect can be a
        # quieter one), and a walk absorbs a change of growth rate that the checks should see.
        settings["rate_walk"] = 0.0
    if "size_log_sd_floor" not in overrides and settings["response"] != "linear":
        # Under the 5-DOF response the base's growth law must stay rigid for the same reason, and
        # a floored size absorbs a changed growth rate (a hidden 2-3-fold change left no misfit).
        settings["size_log_sd_floor"] = None
    return CalibrationConfig(**settings)


#: ``[calibration] preset`` of a task file: named settings a task's own keys override. "criticism"
#: is what ``probrul diagnose`` calibrates with (the learned rig, the linear response), less the
#: summaries it records for its checks, so a fit's calibrations are those its diagnosis judged.
PRESETS = {"criticism": lambda **overrides: criticism_calibration(**{"record_set": None, **overrides})}
