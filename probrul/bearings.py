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

A user's own rig: ``geometry_from_catalogue`` builds a ``BearingGeometry`` from the numbers of a
bearing catalogue (mm, um, deg, N) and says which keys it had to default (``CATALOGUE_DEFAULTS``
and ``DERIVED_KEYS``; the [bearing] table of ``probrul.config.bearing`` reads it from TOML):

- the raceway diameters are derived, D_m +- d (true of PRONOSTIA's Table III column);
- the load ratings are derived by ISO 281:2007 (dynamic, C_r = b_m f_c (i cos a)^0.7 Z^(2/3)
  D_w^1.8 for D_w <= 25.4 mm, else 3.647 b_m f_c (i cos a)^0.7 Z^(2/3) D_w^1.4, b_m = 1.3) and ISO
  76:2006 (static, C_0r = f_0 i Z D_w^2 cos a) for a single-row deep-groove ball bearing, f_c
  and f_0 linearly interpolated in the standards' tables of D_w cos a / D_pw. From Table III's
  geometry they give 4.01/2.46 kN for PRONOSTIA (Table III: 4.00/2.47) and 12.79/6.64 kN for
  XJTU-SY (12.82/6.65). The model does not use the ratings; they are the rig's description;
- contact angle 0 deg (a deep-groove ball bearing under radial load, as both of Table III's);
- radial clearance 30 um and eccentricity 50 um (Table III, XJTU-SY; PRONOSTIA's clearance is
  50 um. 30 um is the nearer to ISO 5753's C3 group of mid-size bearings, 13-33 um, and either
  only shifts the load zone of the 5-DOF model a little);
- the load-deflection factor K = 9.545e9 N/m^1.5 and the masses, stiffness and damping of the
  5-DOF model: Table III's, which the paper uses for both of its bearings and rigs. They describe
  the rig (shaft, pedestal, sensor resonance near 1.5 kHz) more than the bearing; give yours
  where you know them.
"""

from __future__ import annotations

import dataclasses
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


# Search windows of a fault family's fundamental, relative to its kinematic rate: rolling
# elements run up to ~2-3 % below it (slip) and never faster (0.5 % covers an estimate's scatter).
FAMILY_SLIP = 0.03
FAMILY_FAST = 0.005


def fault_families(bearing: BearingGeometry, rpm: float) -> dict[str, tuple[float, float, float]]:
    """Kinematic fundamental and search window (f0, low, high), Hz, of each fault family whose
    defect strikes at a rate: ``bpfo`` (outer race), ``bpfi`` (inner race), ``ball`` (2 BSF, a
    ball defect strikes both races once per spin). A window spans ``FAMILY_SLIP`` below to
    ``FAMILY_FAST`` above f0 and stops halfway to another family's f0 (BPFI and 2 BSF lie 3 %
    apart on the shared bearings), so the windows never overlap, nor do their harmonics'."""
    ff = fault_frequencies(bearing, rpm)
    rates = {"bpfo": ff.bpfo, "bpfi": ff.bpfi, "ball": 2.0 * ff.bsf}
    out = {}
    for name, f in rates.items():
        lo, hi = f * (1 - FAMILY_SLIP), f * (1 + FAMILY_FAST)
        for other, g in rates.items():
            if other != name and g > f:
                hi = min(hi, 0.5 * (f + g))
            elif other != name and g < f:
                lo = max(lo, 0.5 * (f + g))
        out[name] = (f, lo, hi)
    return out


def damage_caps_um(bearing: BearingGeometry, location: str = "outer") -> tuple[float, float]:
    """(width, depth) in um at which a defect has failed and growth stops. The calibration grows
    damage to these caps and the biased variants V5/V6 keep it within them.

    A race defect ("outer", "inner"): one ball spacing (a longer defect always holds a ball) and
    the ball radius. A ball defect ("ball"): the ball radius deep, and ``BALL_WIDTH_CAP`` of an
    eighth of the ball's circumference (pi d / 8) wide, just inside the widest ball defect the
    5-DOF model simulates (``probrul.models.dynamics``: its span limit pi/2, two contacts a spin).
    """
    if location == "ball":
        return BALL_WIDTH_CAP * math.pi * bearing.ball_diameter / 8.0 * 1e6, 0.5 * bearing.ball_diameter * 1e6
    return math.pi * bearing.pitch_diameter / bearing.n_balls * 1e6, 0.5 * bearing.ball_diameter * 1e6


#: Fraction of pi d / 8 a ball defect may grow to: the margin keeps a width clamped at the cap
#: (and rounded through um and float32 on its way to the simulator) below the span limit.
BALL_WIDTH_CAP = 0.98


# --------------------------------------------------------------------------- a user's rig

#: ISO 281:2007 Table 2, f_c of single-row radial contact groove ball bearings, by D_w cos a / D_pw.
_ISO281_FC = (
    (0.05, 46.7), (0.06, 49.1), (0.07, 51.1), (0.08, 52.8), (0.09, 54.3), (0.10, 55.5), (0.12, 57.5),
    (0.14, 58.8), (0.16, 59.6), (0.18, 59.9), (0.20, 59.9), (0.22, 59.6), (0.24, 59.0), (0.26, 58.2),
    (0.28, 57.1), (0.30, 56.0), (0.32, 54.6), (0.34, 53.2), (0.36, 51.7), (0.38, 50.0), (0.40, 48.4),
)
#: ISO 76:2006 Table 2, f_0 of radial groove ball bearings, by D_w cos a / D_pw (0.00 to 0.40).
_ISO76_F0 = tuple(zip(
    [k / 100 for k in range(41)],
    (14.7, 14.9, 15.1, 15.3, 15.5, 15.7, 15.9, 16.1, 16.3, 16.5, 16.4, 16.1, 15.9, 15.6, 15.4, 15.2, 14.9,
     14.7, 14.4, 14.2, 14.0, 13.7, 13.5, 13.2, 13.0, 12.8, 12.5, 12.3, 12.1, 11.8, 11.6, 11.4, 11.2, 10.9,
     10.7, 10.5, 10.3, 10.0, 9.8, 9.6, 9.4),
))

#: Catalogue keys that take a default value when not given, with that value (catalogue units) and
#: where it comes from (module docstring).
CATALOGUE_DEFAULTS: dict[str, tuple[float, str]] = {
    "contact_angle_deg": (0.0, "deep-groove ball bearing under radial load, as both of Table III's"),
    "clearance_um": (30.0, "Table III, XJTU-SY"),
    "eccentricity_um": (50.0, "Table III, both bearings"),
    "contact_stiffness_n_per_m1_5": (9.545e9, "Table III, K of both bearings"),
    "mass_shaft_kg": (1.2638, "Table III"),
    "mass_pedestal_kg": (12.638, "Table III"),
    "mass_resonator_kg": (1.0, "Table III"),
    "stiffness_shaft_n_per_m": (4.241e8, "Table III"),
    "stiffness_pedestal_n_per_m": (15.1056e8, "Table III"),
    "stiffness_resonator_n_per_m": (8.8826e7, "Table III"),
    "damping_shaft_ns_per_m": (1376.8, "Table III"),
    "damping_pedestal_ns_per_m": (2210.7, "Table III"),
    "damping_resonator_ns_per_m": (2424.8, "Table III"),
}
#: Catalogue keys derived from the geometry when not given, and how.
DERIVED_KEYS: dict[str, str] = {
    "outer_race_diameter_mm": "pitch + ball diameter",
    "inner_race_diameter_mm": "pitch - ball diameter",
    "dynamic_load_rating_n": "ISO 281 for a deep-groove ball bearing",
    "static_load_rating_n": "ISO 76 for a deep-groove ball bearing",
}
#: Catalogue keys that must be given: they set the fault frequencies.
REQUIRED_KEYS = ("ball_diameter_mm", "pitch_diameter_mm", "n_balls")
#: Every key ``geometry_from_catalogue`` takes (its keyword arguments less ``name``).
CATALOGUE_KEYS = REQUIRED_KEYS + tuple(DERIVED_KEYS) + tuple(CATALOGUE_DEFAULTS)

# catalogue key -> (BearingGeometry field, factor to SI)
_SI = {
    "ball_diameter_mm": ("ball_diameter", 1e-3),
    "pitch_diameter_mm": ("pitch_diameter", 1e-3),
    "outer_race_diameter_mm": ("outer_race_diameter", 1e-3),
    "inner_race_diameter_mm": ("inner_race_diameter", 1e-3),
    "clearance_um": ("radial_clearance", 1e-6),
    "eccentricity_um": ("eccentricity", 1e-6),
    "static_load_rating_n": ("static_load_rating", 1.0),
    "dynamic_load_rating_n": ("dynamic_load_rating", 1.0),
    "contact_stiffness_n_per_m1_5": ("contact_stiffness", 1.0),
    "contact_angle_deg": ("contact_angle", math.pi / 180.0),
    "mass_shaft_kg": ("mass_shaft", 1.0),
    "mass_pedestal_kg": ("mass_pedestal", 1.0),
    "mass_resonator_kg": ("mass_resonator", 1.0),
    "stiffness_shaft_n_per_m": ("stiffness_shaft", 1.0),
    "stiffness_pedestal_n_per_m": ("stiffness_pedestal", 1.0),
    "stiffness_resonator_n_per_m": ("stiffness_resonator", 1.0),
    "damping_shaft_ns_per_m": ("damping_shaft", 1.0),
    "damping_pedestal_ns_per_m": ("damping_pedestal", 1.0),
    "damping_resonator_ns_per_m": ("damping_resonator", 1.0),
}


def _interpolate(table, x: float, what: str) -> float:
    xs = [p for p, _ in table]
    if not xs[0] <= x <= xs[-1]:
        raise ConfigError(
            f"{what}: d cos(alpha) / D_m = {x:.3f} is outside the ISO table ({xs[0]:g}-{xs[-1]:g}); "
            "give the rating from the catalogue"
        )
    for (x0, y0), (x1, y1) in zip(table, table[1:]):
        if x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    return table[-1][1]


def iso_load_ratings(ball_diameter_mm: float, pitch_diameter_mm: float, n_balls: int,
                     contact_angle_deg: float = 0.0) -> tuple[float, float]:
    """(dynamic C_r, static C_0r) in N of a single-row deep-groove ball bearing by ISO 281 / ISO 76.

    >>> [round(c) for c in iso_load_ratings(3.5, 25.6, 13)]   # PRONOSTIA, Table III: 4000, 2470
    [4015, 2463]
    """
    d, dm, z = ball_diameter_mm, pitch_diameter_mm, n_balls
    cos_a = math.cos(math.radians(contact_angle_deg))
    ratio = d * cos_a / dm
    fc = _interpolate(_ISO281_FC, ratio, "dynamic_load_rating_n")
    f0 = _interpolate(_ISO76_F0, ratio, "static_load_rating_n")
    bm = 1.3
    if d <= 25.4:
        dynamic = bm * fc * cos_a**0.7 * z ** (2 / 3) * d**1.8
    else:
        dynamic = 3.647 * bm * fc * cos_a**0.7 * z ** (2 / 3) * d**1.4
    return dynamic, f0 * z * d * d * cos_a


def geometry_from_catalogue(name: str = "user rig", **values) -> tuple[BearingGeometry, tuple[str, ...]]:
    """A ``BearingGeometry`` (SI) from catalogue units, and the keys that took a default or were derived.

    Keys (``CATALOGUE_KEYS``): ``ball_diameter_mm``, ``pitch_diameter_mm``, ``n_balls`` (required);
    ``outer_race_diameter_mm``, ``inner_race_diameter_mm``, ``dynamic_load_rating_n``,
    ``static_load_rating_n`` (derived, ``DERIVED_KEYS``); the contact angle, clearance,
    eccentricity, K and the 5-DOF model's masses, stiffness and damping (``CATALOGUE_DEFAULTS``).
    A key given as None counts as not given. Raises ConfigError naming the key.

    >>> g, defaulted = geometry_from_catalogue("SKF 6205", ball_diameter_mm=7.94, pitch_diameter_mm=39.04,
    ...                                        n_balls=9, clearance_um=15)
    >>> round(g.ball_diameter, 5), round(g.outer_race_diameter, 5), round(g.dynamic_load_rating)
    (0.00794, 0.04698, 14023)
    >>> "clearance_um" in defaulted, "dynamic_load_rating_n" in defaulted
    (False, True)
    """
    unknown = sorted(set(values) - set(CATALOGUE_KEYS))
    if unknown:
        raise ConfigError(f"unknown bearing key(s) {', '.join(unknown)}; valid keys: {', '.join(CATALOGUE_KEYS)}")
    given = {k: v for k, v in values.items() if v is not None}
    missing = [k for k in REQUIRED_KEYS if k not in given]
    if missing:
        raise ConfigError(f"missing required key(s) {', '.join(missing)} (they set the fault frequencies)")
    for key, value in given.items():
        if key == "n_balls":
            if isinstance(value, bool) or not isinstance(value, int) or value < 3:
                raise ConfigError(f"n_balls must be an integer >= 3, was {value!r}")
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, was {value!r}")
        if key == "contact_angle_deg":
            if not 0 <= value < 60:
                raise ConfigError(f"contact_angle_deg must be in [0, 60) degrees, was {value!r}")
        elif key in ("clearance_um", "eccentricity_um"):
            if value < 0:
                raise ConfigError(f"{key} must be >= 0, was {value!r}")
        elif not value > 0:
            raise ConfigError(f"{key} must be positive, was {value!r}")
    d, dm, z = given["ball_diameter_mm"], given["pitch_diameter_mm"], given["n_balls"]
    if not d < dm:
        raise ConfigError(f"ball_diameter_mm ({d:g}) must be less than pitch_diameter_mm ({dm:g})")
    if not d < dm * math.sin(math.pi / z):
        raise ConfigError(
            f"n_balls = {z} balls of ball_diameter_mm {d:g} do not fit on a pitch circle of {dm:g} mm "
            f"(at most {math.floor(math.pi / math.asin(d / dm))})"
        )
    outer = given.get("outer_race_diameter_mm", dm + d)
    inner = given.get("inner_race_diameter_mm", dm - d)
    if not dm < outer:
        raise ConfigError(f"outer_race_diameter_mm ({outer:g}) must exceed pitch_diameter_mm ({dm:g})")
    if not inner < dm:
        raise ConfigError(f"inner_race_diameter_mm ({inner:g}) must be less than pitch_diameter_mm ({dm:g})")
    full = {**{k: v for k, (v, _) in CATALOGUE_DEFAULTS.items()}, **given,
            "outer_race_diameter_mm": outer, "inner_race_diameter_mm": inner}
    if "dynamic_load_rating_n" not in given or "static_load_rating_n" not in given:
        dynamic, static = iso_load_ratings(d, dm, z, full["contact_angle_deg"])
        full.setdefault("dynamic_load_rating_n", dynamic)
        full.setdefault("static_load_rating_n", static)
    fields = {field: full[key] * factor for key, (field, factor) in _SI.items()}
    geometry = BearingGeometry(name=name, n_balls=z, **fields)
    defaulted = tuple(k for k in CATALOGUE_KEYS if k not in given)
    return geometry, defaulted


def geometry_to_dict(geometry: BearingGeometry) -> dict:
    """Every field of ``geometry`` (SI), JSON-able: what a record's metadata stores for a rig that
    is not catalogued (``geometry_from_dict`` reads it back)."""
    return {f: getattr(geometry, f) for f in BearingGeometry.__dataclass_fields__}


def geometry_from_dict(values: dict, where: str = "geometry") -> BearingGeometry:
    """``BearingGeometry(**values)`` with its fields checked; raises ConfigError naming the field."""
    fields = BearingGeometry.__dataclass_fields__
    unknown = sorted(set(values) - set(fields))
    missing = sorted(f for f, spec in fields.items() if f not in values and spec.default is dataclasses.MISSING)
    if unknown or missing:
        raise ConfigError(f"{where}: unknown field(s) {unknown}, missing field(s) {missing}")
    for key, value in values.items():
        if key == "name":
            continue
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"{where}: {key} must be a finite number >= 0, was {value!r}")
    return BearingGeometry(**{**values, "n_balls": int(values["n_balls"])})
