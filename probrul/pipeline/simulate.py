"""``probrul simulate``: 5-DOF simulations written as bearing records in the shared ``.npz`` layout.

Before anything is simulated: ``out`` must be writable (``check_output_file``) and the run must
fit in memory: :func:`memory_needed` is what it would allocate at its peak, refused with
"would need about X GB" beyond the memory available (:func:`available_memory`). A life is
simulated in batches of snapshots behind a progress bar on stderr; a long single signal states
its estimated time first (it is one integration, with no steps to count).
"""

from __future__ import annotations

import math
import os
import re
import sys
import time
from pathlib import Path

import numpy as np
import pyro
import torch

from probrul import __version__
from probrul.bearings import geometry_to_dict
from probrul.config.bearing import Rig, load_rig
from probrul.data.record import BearingRecord, write_npz
from probrul.errors import SimulationError
from probrul.reports._common import check_output_file
from probrul.models.damage import SPALL, DamageStateModel
from probrul.models.dynamics import Defect, default_defect_angle, simulate_batch, simulate_bearing
from probrul.models.extensions import EffectSpec, ExtendedDamageModel, parse_effects

DATASET_OF = {"femto": "PRONOSTIA", "xjtu": "XJTU-SY"}


def _rig(bearing: str | Rig, rpm: float | None, load_n: float | None) -> tuple[Rig, float, float, dict]:
    """The rig (a catalogue name, a TOML file holding [bearing], or a ``Rig``), the speed and load
    (default: the rig's nominal condition, condition 1 of a catalogued rig) and the record's meta
    naming the rig (with its whole geometry when it is not catalogued, so readers get it back)."""
    rig = bearing if isinstance(bearing, Rig) else load_rig(bearing)
    rpm = rig.rpm if rpm is None else rpm
    load_n = rig.load_n if load_n is None else load_n
    if rpm is None or load_n is None:
        raise SimulationError(f"bearing {rig.name!r} names no rpm or load_n: give --rpm and --load-n, or rpm and "
                              "load_n in its [bearing] table")
    meta = {"bearing_type": rig.name, "simulates": DATASET_OF.get(rig.name, rig.name)}
    if not rig.catalogued:
        meta.update(geometry=geometry_to_dict(rig.geometry), rig_source=rig.source)
    return rig, rpm, load_n, meta


def _slug(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "rig"

# Peak bytes per simulated sample (both channels), a bound: float64 (2 channels, 16 bytes) held
# at once as the simulator's output, the noise draw, its scaled copy and the sum (the kernel's
# per-thread chunk and a life's batches joined are less), then the record's float32 h and v.
BYTES_PER_SAMPLE = 4 * 16
LIFE_BATCH = 32  # snapshots simulated per batch of a life (one tick of the progress bar)
ANNOUNCE_S = 3.0  # a single signal expected to take longer than this says so first


def memory_needed(n_signals: int, n_samples: int) -> int:
    """Peak bytes of simulating ``n_signals`` signals of ``n_samples`` samples and writing them."""
    return int(n_signals) * int(n_samples) * BYTES_PER_SAMPLE


def available_memory() -> int | None:
    """Bytes the system can give now: /proc/meminfo's MemAvailable, else free pages; None if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def check_memory(n_signals: int, n_samples: int, what: str, fix: str) -> None:
    """Refuse a run whose :func:`memory_needed` exceeds :func:`available_memory`, before allocating.

    Raises:
        SimulationError: "``what`` would need about X GB of memory ...; ``fix``".
    """
    need = memory_needed(n_signals, n_samples)
    have = available_memory()
    if have is not None and need > have:
        raise SimulationError(
            f"{what} would need about {_gb(need)} of memory ({n_signals} x {n_samples:,} samples x "
            f"{BYTES_PER_SAMPLE} bytes at the peak), {_gb(have)} is available; {fix}"
        )


def _gb(n_bytes: float) -> str:
    gb = n_bytes / 1e9
    return f"{gb:,.0f} GB" if gb >= 10 else f"{gb:.2g} GB"


def simulate_to_npz(
    *,
    bearing: str | Rig,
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

    ``noise_g`` adds white measurement noise (std, g) drawn from ``seed``. ``bearing``: a
    catalogue name, a TOML file holding a [bearing] table, or a ``Rig``. Returns the path.

    Raises:
        OutputError: ``out`` cannot be written (checked first).
        SimulationError: bad settings, or more memory than is available (checked before allocating).
    """
    check_output_file(out)
    rig, rpm, load_n, rig_meta = _rig(bearing, rpm, load_n)
    geometry = rig.geometry
    if defect != "none" and (width_m <= 0 or depth_m <= 0):
        raise SimulationError(f"a defect ({defect}) needs --width-mm and --depth-um > 0")
    if not (np.isfinite(noise_g) and noise_g >= 0):
        raise SimulationError(f"--noise-g must be >= 0, was {noise_g!r}")
    spec = Defect(location=defect, stage=stage, width_m=width_m, depth_m=depth_m)
    if math.isfinite(duration_s) and duration_s > 0:  # else simulate_bearing says what is wrong
        n_samples = round(duration_s * fs_hz)
        have = available_memory()
        most = f"at most about {have / BYTES_PER_SAMPLE / fs_hz:,.0f} s here; " if have else ""
        check_memory(1, n_samples, f"--duration-s {duration_s:g} ({n_samples:,} samples at {fs_hz:g} Hz)",
                     f"simulate {most}a longer record as a life (--life) or several shorter signals")
        _announce(geometry, rpm, load_n, spec, duration_s, fs_hz)
    x = simulate_bearing(geometry, rpm=rpm, load_n=load_n, defect=spec, duration_s=duration_s, fs_hz=fs_hz)
    x = x + noise_g * np.random.default_rng(seed).standard_normal(x.shape)
    record = BearingRecord(
        dataset="simulated",
        bearing=f"sim_{_slug(rig.name)}_{defect}",
        rpm=float(rpm),
        load_n=float(load_n),
        fs_hz=fs_hz,
        t_s=np.zeros(1),
        h=x[0][None, :].astype(np.float32),
        v=x[1][None, :].astype(np.float32),
        geometry=geometry,
        meta={
            **rig_meta,
            "defect": {"location": defect, "stage": stage, "width_m": width_m, "depth_m": depth_m},
            "noise_g": noise_g,
            "seed": seed,
            "snapshot_duration_s": duration_s,
            "generator": f"probrul {__version__} simulate",
        },
    )
    return write_npz(record, out)


def _announce(geometry, rpm, load_n, spec, duration_s: float, fs_hz: float) -> None:
    """Say on stderr how long a long signal will take, from pilots of 0.05 and 0.25 s of the same
    bearing (their difference leaves out the fixed cost of a call)."""
    if duration_s <= 1.0:
        return
    seconds = []
    for pilot_s in (0.05, 0.05, 0.25):  # the first call may load the compiled kernel
        start = time.perf_counter()
        simulate_bearing(geometry, rpm=rpm, load_n=load_n, defect=spec, duration_s=pilot_s, fs_hz=fs_hz, settle_s=0.0)
        seconds.append(time.perf_counter() - start)
    estimate = max(seconds[2] - seconds[1], 0.0) / 0.2 * duration_s
    if estimate > ANNOUNCE_S:
        print(f"simulate: {duration_s:g} s of signal, about {_duration(estimate)} (an estimate from two short pilots)",
              file=sys.stderr, flush=True)


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    return f"{seconds / 60:.0f} min" if seconds < 7200 else f"{seconds / 3600:.1f} h"


def simulate_life(
    *,
    bearing: str | Rig = "femto",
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
    progress: bool = True,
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
    The snapshots are simulated in batches of ``LIFE_BATCH`` (the same numbers as one batch),
    with a progress bar on stderr if ``progress``.

    Raises:
        SimulationError: bad settings, or more memory than is available (checked before allocating).
    """
    if not (minutes > 0 and cadence_s > 0):
        raise SimulationError(f"--minutes and --cadence-s must be > 0, were {minutes!r}, {cadence_s!r}")
    if defect == "none":
        raise SimulationError("a life needs a defect: --defect outer, inner or ball")
    n_snapshots = math.floor(minutes * 60.0 / cadence_s + 1e-9) + 1
    check_memory(n_snapshots, n_samples, f"--minutes {minutes:g} at --cadence-s {cadence_s:g} ({n_snapshots:,} snapshots)",
                 "fewer --minutes or a longer --cadence-s")
    rig, rpm, load_n, rig_meta = _rig(bearing, rpm, load_n)
    geometry = rig.geometry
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
    x = _simulate_in_batches(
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
        progress=progress,
    )
    if variant.effects:
        # The effects' sensor hooks read the fixed sites and the trajectory's own state (a
        # dormant defect's ``active`` flag, snapshot by snapshot).
        rows.update({site: truth[site] for site in variant.state_sites})
        x = variant.postprocess(x, rows, fs_hz, rpm)
    x = x + noise_g * np.random.default_rng(seed).standard_normal(x.shape)
    return BearingRecord(
        dataset="simulated",
        bearing=f"sim_life_{_slug(rig.name)}_{defect}_seed{seed}",
        rpm=float(rpm),
        load_n=float(load_n),
        fs_hz=fs_hz,
        t_s=times_min * 60.0,
        h=x[:, 0].astype(np.float32),
        v=x[:, 1].astype(np.float32),
        geometry=geometry,
        meta={
            **rig_meta,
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


def _simulate_in_batches(geometry, *, stage, width_m, depth_m, cage_speed_factor, progress: bool, **kwargs):
    """``simulate_batch`` over the snapshots, ``LIFE_BATCH`` at a time behind a progress bar.

    Every snapshot is an independent row of the batch, and each part gets the defect angle the
    whole batch would (``default_defect_angle``), so the result is that of one batch.
    """
    from tqdm.auto import tqdm

    if kwargs.get("defect_angle_rad") is None and kwargs.get("location", "none") != "none":
        kwargs["defect_angle_rad"] = default_defect_angle(geometry, kwargs["location"], stage, width_m, depth_m)
    n = len(width_m)
    per_row = [np.asarray(a) for a in (stage, width_m, depth_m)]
    factor = None if cage_speed_factor is None else np.asarray(cage_speed_factor, dtype=float)
    parts = []
    with tqdm(total=n, desc="simulate: snapshots", unit="snapshot", disable=not progress, leave=False) as bar:
        for lo in range(0, n, LIFE_BATCH):
            rows = slice(lo, min(n, lo + LIFE_BATCH))
            st, w, d = (a[rows] if a.ndim else a for a in per_row)
            f = None if factor is None else factor[rows] if factor.ndim else factor
            parts.append(simulate_batch(geometry, stage=st, width_m=w, depth_m=d, cage_speed_factor=f, **kwargs))
            bar.update(rows.stop - rows.start)
    return np.concatenate(parts)


def simulate_life_to_npz(out: str | os.PathLike, **kwargs) -> Path:
    """``probrul simulate --life``: :func:`simulate_life` (``kwargs``) written to ``out`` (.npz),
    which is checked before anything is simulated."""
    check_output_file(out)
    return write_npz(simulate_life(**kwargs), out)
