"""``probrul simulate``: 5-DOF simulations written as bearing records in the shared ``.npz`` layout."""

from __future__ import annotations

import numpy as np

from probrul import __version__
from probrul.bearings import get_bearing
from probrul.data.record import BearingRecord, write_npz
from probrul.errors import SimulationError
from probrul.models.dynamics import Defect, simulate_bearing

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
