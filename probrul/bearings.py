"""Bearing geometry catalog (Table III of the paper) and characteristic fault frequencies.

Two bearings are catalogued:

- ``xjtu``: LDK UER204 of the XJTU-SY test rig, Table III column "XJTU-SY".
- ``femto``: the PRONOSTIA (FEMTO-ST) test bearing, Table III column "PRONOSTIA", which agrees
  with the challenge appendix (d = 3.5 mm, Z = 13, outer/inner race 29.1/22.1 mm, pitch 25.6 mm,
  static/dynamic rating 2470/4000 N).

Table III prints the load-deflection factor K = 9.545e9 N/m^1.5 only once, for both bearings;
probrul uses it for both (see ``probrul.models.dynamics`` for why the contact model needs it).

Fault frequencies (Hz) follow the usual rigid-kinematics formulas for a cage without slip, with
``f_r`` the shaft rate in Hz, ``d`` the ball diameter, ``D`` the pitch diameter and ``alpha`` the
contact angle:

- FTF  = f_r / 2 * (1 - d/D cos alpha)               (cage)
- BPFO = n_b f_r / 2 * (1 - d/D cos alpha)           (ball pass, outer race)
- BPFI = n_b f_r / 2 * (1 + d/D cos alpha)           (ball pass, inner race)
- BSF  = D f_r / (2 d) * (1 - (d/D cos alpha)^2)     (ball spin; a ball defect hits at 2 BSF)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from probrul.errors import ConfigError


@dataclass(frozen=True)
class BearingGeometry:
    """Geometry and dynamic-model parameters of one bearing type, in SI units.

    Lengths in m, masses in kg, stiffness in N/m, damping in N s/m, loads in N.
    ``contact_stiffness`` is the Hertzian load-deflection factor K of eq. 7 (N/m^1.5).
    """

    name: str
    outer_race_diameter: float  # D_o, m (outer raceway)
    inner_race_diameter: float  # D_i, m (inner raceway)
    pitch_diameter: float  # D_m, m
    ball_diameter: float  # d, m
    radial_clearance: float  # C_r, m
    eccentricity: float  # e, m
    n_balls: int  # n_b
    static_load_rating: float  # N
    dynamic_load_rating: float  # N
    contact_stiffness: float  # K, N/m^1.5
    contact_angle: float = 0.0  # alpha, rad (deep-groove ball bearing under radial load)
    # Model internal parameters of Table III (shared by both bearings in the paper).
    mass_shaft: float = 1.2638  # m_s, inner race and shaft
    mass_pedestal: float = 12.638  # m_p, outer race and pedestal
    mass_resonator: float = 1.0  # m_r, unit resonator
    stiffness_shaft: float = 4.241e8  # k_s
    stiffness_pedestal: float = 15.1056e8  # k_p
    stiffness_resonator: float = 8.8826e7  # k_r
    damping_shaft: float = 1376.8  # c_s
    damping_pedestal: float = 2210.7  # c_p
    damping_resonator: float = 2424.8  # c_r

    @property
    def diameter_ratio(self) -> float:
        """d / D_m cos(alpha), the kinematic ratio every fault frequency depends on."""
        return self.ball_diameter / self.pitch_diameter * math.cos(self.contact_angle)


BEARINGS: dict[str, BearingGeometry] = {
    "xjtu": BearingGeometry(
        name="LDK UER204 (XJTU-SY)",
        outer_race_diameter=39.80e-3,
        inner_race_diameter=29.30e-3,
        pitch_diameter=34.55e-3,
        ball_diameter=7.92e-3,
        radial_clearance=30e-6,
        eccentricity=50e-6,
        n_balls=8,
        static_load_rating=6.65e3,
        dynamic_load_rating=12.82e3,
        contact_stiffness=9.545e9,
    ),
    "femto": BearingGeometry(
        name="PRONOSTIA test bearing (FEMTO-ST)",
        outer_race_diameter=29.10e-3,
        inner_race_diameter=22.10e-3,
        pitch_diameter=25.60e-3,
        ball_diameter=3.50e-3,
        radial_clearance=50e-6,
        eccentricity=50e-6,
        n_balls=13,
        static_load_rating=2.47e3,
        dynamic_load_rating=4.00e3,
        contact_stiffness=9.545e9,
    ),
}


def get_bearing(name: str) -> BearingGeometry:
    """Look up a catalogued bearing by key (``femto`` or ``xjtu``)."""
    try:
        return BEARINGS[name]
    except KeyError:
        raise ConfigError(
            f"unknown bearing {name!r}: choose one of {', '.join(sorted(BEARINGS))}"
        ) from None


@dataclass(frozen=True)
class FaultFrequencies:
    """Characteristic frequencies in Hz at one shaft speed."""

    shaft: float
    ftf: float
    bpfo: float
    bpfi: float
    bsf: float


def fault_frequencies(bearing: BearingGeometry, rpm: float) -> FaultFrequencies:
    """FTF, BPFO, BPFI and BSF (Hz) of ``bearing`` at ``rpm`` (formulas in the module docstring)."""
    if not (rpm > 0 and math.isfinite(rpm)):
        raise ConfigError(f"rpm must be a positive number, was {rpm!r}")
    fr = rpm / 60.0
    ratio = bearing.diameter_ratio
    n = bearing.n_balls
    return FaultFrequencies(
        shaft=fr,
        ftf=0.5 * fr * (1.0 - ratio),
        bpfo=0.5 * n * fr * (1.0 - ratio),
        bpfi=0.5 * n * fr * (1.0 + ratio),
        bsf=0.5 * fr * bearing.pitch_diameter / bearing.ball_diameter * (1.0 - ratio**2),
    )


def damage_caps_um(bearing: BearingGeometry) -> tuple[float, float]:
    """(width, depth) in um at which a race defect has failed and growth stops: one ball spacing
    (a longer defect always holds a ball) and the ball radius. The calibration grows damage to
    these caps and the biased variants V5/V6 keep it within them."""
    return math.pi * bearing.pitch_diameter / bearing.n_balls * 1e6, 0.5 * bearing.ball_diameter * 1e6
