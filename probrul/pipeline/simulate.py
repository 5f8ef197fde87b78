"""``probrul simulate``: 5-DOF simulations written as bearing records in the shared ``.npz`` layout."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pyro
import torch

from probrul import __version__
from probrul.bearings import get_bearing
from probrul.data.record import BearingRecord, write_npz
from probrul.errors import SimulationError
from probrul.models.damage import SPALL, DamageStateModel
from probrul.models.dynamics import Defect, simulate_batch, simulate_bearing
from probrul.models.extensions import EffectSpec, ExtendedDamageModel, parse_effects

# Condition 1 of each test rig, used when the user gives no speed or load.
DEFAULT_CONDITION = {"femto": (1800.0, 4000.0), "xjtu": (2100.0, 12000.0)}
DATASET_OF = {"femto": "PRONOSTIA", "xjtu": "XJTU-SY"}


def simulate_to_npz(
    *,
    bearing: str,
    rpm: float | None,
    load_n: float | None,
    defect: str,
    stage: str,
    width_m: float,
    depth_m: float,
    duration_s: float,
    noise_g: float,
    seed: int,
    out: str,
    fs_hz: float = 25600.0,
):
    """Simulate one continuous signal of ``duration_s`` and write it as a one-snapshot record.

    ``noise_g`` adds white measurement noise (std, g) drawn from ``seed``. Returns the path.
    """
    geometry = get_bearing(bearing)
    rpm0, load0 = DEFAULT_CONDITION[bearing]
    rpm = rpm0 if rpm is None else rpm
    load_n = load0 if load_n is None else load_n
    if defect != "none" and (width_m <= 0 or depth_m <= 0):
        raise SimulationError(f"a defect on the {defect} race needs --width-mm and --depth-um > 0")
    if not (np.isfinite(noise_g) and noise_g >= 0):
        raise SimulationError(f"--noise-g must be >= 0, was {noise_g!r}")
    spec = Defect(location=defect, stage=stage, width_m=width_m, depth_m=depth_m)
    x = simulate_bearing(geometry, rpm=rpm, load_n=load_n, defect=spec, duration_s=duration_s, fs_hz=fs_hz)
    x = x + noise_g * np.random.default_rng(seed).standard_normal(x.shape)
    record = BearingRecord(
        dataset="simulated",
        bearing=f"sim_{bearing}_{defect}",
        rpm=float(rpm),
        load_n=float(load_n),
        fs_hz=fs_hz,
        t_s=np.zeros(1),
        h=x[0][None, :].astype(np.float32),
        v=x[1][None, :].astype(np.float32),
        geometry=geometry,
        meta={
            "bearing_type": bearing,
            "simulates": DATASET_OF[bearing],
            "defect": {"location": defect, "stage": stage, "width_m": width_m, "depth_m": depth_m},
            "noise_g": noise_g,
            "seed": seed,
            "snapshot_duration_s": duration_s,
            "generator": f"probrul {__version__} simulate",
        },
    )
    return write_npz(record, out)


def simulate_life(
    *,
    bearing: str = "femto",
    rpm: float | None = None,
    load_n: float | None = None,
    defect: str = "outer",
    minutes: float,
    cadence_s: float = 60.0,
    fixed: dict[str, float | list[float]] | None = None,
    priors: dict | None = None,
    noise_g: float = 0.4,
    seed: int = 0,
    fs_hz: float = 25600.0,
    n_samples: int = 2560,
    effects=None,
) -> BearingRecord:
    """A run-to-failure record: one damage trajectory of eq. 14, simulated snapshot by snapshot.

    ``fixed`` pins sites of ``DamageStateModel`` (``initial_width_um``, ``initial_depth_um``,
    ``width_rate``/``depth_rate`` as [crack, spall] um/min); the rest are drawn from ``priors``
    with ``seed``. Each snapshot is ``n_samples`` long, with white noise of std ``noise_g``
    (g). The true trajectory is kept in ``meta["truth"]``.

    ``effects`` hides effects the base model lacks: ``["slip=0.03", "extra_resonance=4500,0.02"]``
    (syntax: ``probrul.models.extensions.parse_effects``) or a parsed ``EffectSpec``. They run
    through the model variants of ``probrul.models.extensions`` with their sites fixed, the same
    code the calibration runs; the fixed values are kept in ``meta["truth"]["effects"]``.
    """
    if not (minutes > 0 and cadence_s > 0):
        raise SimulationError(f"--minutes and --cadence-s must be > 0, were {minutes!r}, {cadence_s!r}")
    if defect == "none":
        raise SimulationError("a life needs a defect: --defect outer or inner")
    geometry = get_bearing(bearing)
    rpm0, load0 = DEFAULT_CONDITION[bearing]
    rpm = rpm0 if rpm is None else rpm
    load_n = load0 if load_n is None else load_n
    spec = effects if isinstance(effects, EffectSpec) else parse_effects(effects or [])
    variant = spec.variant
    times_min = np.arange(0.0, minutes + 1e-9, cadence_s / 60.0)
    if variant.effects:
        defect = variant.location if any(e.location() for e in variant.effects) else defect
        model = ExtendedDamageModel(variant, times_min, priors, ball_diameter_um=geometry.ball_diameter * 1e6)
    else:
        model = DamageStateModel(priors, ball_diameter_um=geometry.ball_diameter * 1e6)
    data = {k: torch.as_tensor(v, dtype=torch.float32) for k, v in (fixed or {}).items()}
    unknown = set(data) - set(model.priors)
    if unknown:
        raise SimulationError(f"cannot fix {sorted(unknown)}; sites are {sorted(model.priors)}")
    data.update(spec.conditioning(times_min))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        traj = pyro.poutine.condition(model.model, data=data)(times_min)
    truth = {k: v.detach().numpy() for k, v in traj.items()}
    # Every snapshot of the trajectory is one particle of a single batch.
    rows = {site: np.full(len(times_min), float(value)) for site, value in spec.fixed.items()}
    factor = variant.cage_speed_factor(rows, np.random.default_rng([seed, 1])) if variant.effects else None
    x = simulate_batch(
        geometry,
        rpm=rpm,
        load_n=load_n,
        location=defect,
        stage=truth["stage"] == SPALL,
        width_m=truth["width_um"] * 1e-6,
        depth_m=truth["depth_um"] * 1e-6,
        n_samples=n_samples,
        fs_hz=fs_hz,
        cage_speed_factor=factor,
    )
    if variant.effects:
        x = variant.postprocess(x, rows, fs_hz)
    x = x + noise_g * np.random.default_rng(seed).standard_normal(x.shape)
    return BearingRecord(
        dataset="simulated",
        bearing=f"sim_life_{bearing}_{defect}_seed{seed}",
        rpm=float(rpm),
        load_n=float(load_n),
        fs_hz=fs_hz,
        t_s=times_min * 60.0,
        h=x[:, 0].astype(np.float32),
        v=x[:, 1].astype(np.float32),
        geometry=geometry,
        meta={
            "bearing_type": bearing,
            "simulates": DATASET_OF[bearing],
            "defect": {"location": defect},
            "noise_g": noise_g,
            "seed": seed,
            "generator": f"probrul {__version__} simulate --life",
            "truth": {
                "width_um": truth["width_um"].tolist(),
                "depth_um": truth["depth_um"].tolist(),
                "spall": (truth["stage"] == SPALL).tolist(),
                "width_rate": truth["width_rate"].tolist(),
                "depth_rate": truth["depth_rate"].tolist(),
                "effects": {"names": [e.name for e in variant.effects], **spec.fixed},
            },
        },
    )


def simulate_life_to_npz(out: str | os.PathLike, **kwargs) -> Path:
    """``probrul simulate --life``: :func:`simulate_life` (``kwargs``) written to ``out`` (.npz)."""
    return write_npz(simulate_life(**kwargs), out)
