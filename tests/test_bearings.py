"""Bearing catalog (Table III), fault frequencies against published hand values, and a user's rig
built from catalogue units."""

import json
import math
import re

import pytest

from probrul.bearings import (
    BEARINGS,
    CATALOGUE_DEFAULTS,
    DERIVED_KEYS,
    fault_frequencies,
    geometry_from_catalogue,
    geometry_from_dict,
    geometry_to_dict,
    get_bearing,
    iso_load_ratings,
)
from probrul.errors import ConfigError
from probrul.models.dynamics import race_radius


def test_xjtu_frequencies_match_the_dataset_paper():
    # Wang, Lei, Li & Li (IEEE Trans. Reliab. 2020), LDK UER204 at 35 Hz:
    # BPFO 107.91 Hz, BPFI 172.09 Hz, BSF 72.33 Hz, FTF 13.49 Hz.
    ff = fault_frequencies(get_bearing("xjtu"), 2100.0)
    assert ff.shaft == pytest.approx(35.0)
    assert ff.bpfo == pytest.approx(107.91, abs=0.01)
    assert ff.bpfi == pytest.approx(172.09, abs=0.01)
    assert ff.bsf == pytest.approx(72.33, abs=0.01)
    assert ff.ftf == pytest.approx(13.49, abs=0.01)


def test_pronostia_frequencies_by_hand():
    # d/D = 3.5 / 25.6 = 0.13671875 at 1800 rpm (30 Hz), Z = 13, contact angle 0:
    # BPFO = 6.5 * 30 * 0.86328125 = 168.33984375
    # BPFI = 6.5 * 30 * 1.13671875 = 221.66015625
    # FTF  = 15 * 0.86328125 = 12.94921875
    # BSF  = 25.6 / 7 * 30 * (1 - 0.13671875^2) = 107.6632...
    ff = fault_frequencies(get_bearing("femto"), 1800.0)
    assert ff.bpfo == pytest.approx(168.33984375)
    assert ff.bpfi == pytest.approx(221.66015625)
    assert ff.ftf == pytest.approx(12.94921875)
    assert ff.bsf == pytest.approx(25.6 / 7 * 30 * (1 - 0.13671875**2))


@pytest.mark.parametrize("name", sorted(BEARINGS))
def test_frequencies_scale_with_speed_and_keep_their_identities(name):
    g = get_bearing(name)
    slow, fast = fault_frequencies(g, 1000.0), fault_frequencies(g, 2000.0)
    assert fast.bpfo == pytest.approx(2 * slow.bpfo)
    # BPFO + BPFI = n_b * shaft rate, and BPFO = n_b * FTF for a cage without slip
    assert slow.bpfo + slow.bpfi == pytest.approx(g.n_balls * slow.shaft)
    assert slow.bpfo == pytest.approx(g.n_balls * slow.ftf)


def test_race_diameters_of_table_iii():
    # PRONOSTIA's raceways are the pitch diameter plus and minus one ball; XJTU-SY's printed race
    # diameters are not (probrul.models.dynamics.race_radius derives the contact radii instead).
    femto, xjtu = get_bearing("femto"), get_bearing("xjtu")
    assert femto.outer_race_diameter == pytest.approx(femto.pitch_diameter + femto.ball_diameter)
    assert femto.inner_race_diameter == pytest.approx(femto.pitch_diameter - femto.ball_diameter)
    assert xjtu.outer_race_diameter < xjtu.pitch_diameter + xjtu.ball_diameter
    assert race_radius(xjtu, "outer") == pytest.approx(0.5 * (34.55e-3 + 7.92e-3))
    assert race_radius(xjtu, "inner") == pytest.approx(0.5 * (34.55e-3 - 7.92e-3))


@pytest.mark.parametrize("rpm", [0.0, -5.0, float("nan")], ids=["zero", "negative", "nan"])
def test_bad_speed(rpm):
    with pytest.raises(ConfigError, match="rpm"):
        fault_frequencies(get_bearing("femto"), rpm)


def test_unknown_bearing_names_the_choices():
    with pytest.raises(ConfigError, match="femto, xjtu"):
        get_bearing("skf6205")


# --------------------------------------------------------------------------- a user's rig, catalogue units

TABLE_III_CATALOGUE = {  # Table III's geometry in catalogue units
    "femto": dict(ball_diameter_mm=3.5, pitch_diameter_mm=25.6, n_balls=13, clearance_um=50),
    "xjtu": dict(ball_diameter_mm=7.92, pitch_diameter_mm=34.55, n_balls=8, clearance_um=30),
}


@pytest.mark.parametrize("name", sorted(TABLE_III_CATALOGUE))
def test_catalogue_units_rebuild_table_iii(name):
    # Given only the catalogue's geometry, the defaults are Table III's model parameters and ISO
    # 281 / ISO 76 derive the load ratings to within 0.5 % of Table III's printed kN.
    g, defaulted = geometry_from_catalogue(name, **TABLE_III_CATALOGUE[name])
    ref = get_bearing(name)
    for field in ("ball_diameter", "pitch_diameter", "radial_clearance", "eccentricity", "contact_stiffness",
                  "contact_angle", "mass_shaft", "mass_pedestal", "mass_resonator", "stiffness_shaft",
                  "stiffness_pedestal", "stiffness_resonator", "damping_shaft", "damping_pedestal",
                  "damping_resonator"):
        assert getattr(g, field) == pytest.approx(getattr(ref, field), rel=1e-12, abs=1e-15), field
    assert g.n_balls == ref.n_balls
    assert g.dynamic_load_rating == pytest.approx(ref.dynamic_load_rating, rel=0.005)
    assert g.static_load_rating == pytest.approx(ref.static_load_rating, rel=0.005)
    assert fault_frequencies(g, 1800.0) == pytest.approx(fault_frequencies(ref, 1800.0))
    assert set(defaulted) == (set(DERIVED_KEYS) | set(CATALOGUE_DEFAULTS)) - {"clearance_um"}


def test_race_diameters_derive_from_ball_and_pitch_unless_given():
    g, defaulted = geometry_from_catalogue(ball_diameter_mm=3.5, pitch_diameter_mm=25.6, n_balls=13)
    assert g.outer_race_diameter == pytest.approx(29.1e-3) and g.inner_race_diameter == pytest.approx(22.1e-3)
    g, defaulted = geometry_from_catalogue(ball_diameter_mm=7.92, pitch_diameter_mm=34.55, n_balls=8,
                                           outer_race_diameter_mm=39.80, inner_race_diameter_mm=29.30)
    assert g.outer_race_diameter == pytest.approx(39.80e-3) and "outer_race_diameter_mm" not in defaulted


def test_skf_6205_frequencies_and_ratings():
    # SKF 6205 (the CWRU bearing): BPFO = 3.5848 x shaft, BPFI = 5.4152 x, BSF = 2.357 x, FTF = 0.398 x;
    # catalogue C = 14.0 kN (ISO 281 gives 14.02), C0 = 7.8 kN (ISO 76: 7.89).
    g, _ = geometry_from_catalogue("SKF 6205", ball_diameter_mm=7.94, pitch_diameter_mm=39.04, n_balls=9)
    ff = fault_frequencies(g, 60.0)
    assert (ff.bpfo, ff.bpfi, ff.bsf, ff.ftf) == pytest.approx((3.5848, 5.4152, 2.357, 0.398), abs=0.002)
    dynamic, static = iso_load_ratings(7.94, 39.04, 9)
    assert dynamic == pytest.approx(14.0e3, rel=0.01) and static == pytest.approx(7.8e3, rel=0.02)


def test_given_values_are_kept_in_si():
    g, defaulted = geometry_from_catalogue(
        ball_diameter_mm=7.94, pitch_diameter_mm=39.04, n_balls=9, contact_angle_deg=15, clearance_um=12,
        dynamic_load_rating_n=14800, static_load_rating_n=7800, mass_shaft_kg=3.0, damping_resonator_ns_per_m=900)
    assert g.contact_angle == pytest.approx(math.radians(15)) and g.radial_clearance == pytest.approx(12e-6)
    assert (g.dynamic_load_rating, g.static_load_rating, g.mass_shaft, g.damping_resonator) == (14800, 7800, 3.0, 900)
    assert "dynamic_load_rating_n" not in defaulted and "mass_pedestal_kg" in defaulted


BAD_CATALOGUE = [
    ("negative-ball", dict(ball_diameter_mm=-1), "ball_diameter_mm must be positive"),
    ("nan-pitch", dict(pitch_diameter_mm=float("nan")), "pitch_diameter_mm must be a finite number"),
    ("text", dict(clearance_um="tight"), "clearance_um must be a finite number"),
    ("float-balls", dict(n_balls=9.0), "n_balls must be an integer >= 3"),
    ("two-balls", dict(n_balls=2), "n_balls must be an integer >= 3"),
    ("ball-over-pitch", dict(ball_diameter_mm=40.0), "ball_diameter_mm (40) must be less than pitch_diameter_mm"),
    ("too-many-balls", dict(n_balls=16), "do not fit on a pitch circle"),
    ("angle", dict(contact_angle_deg=75), "contact_angle_deg must be in [0, 60)"),
    ("outer-race", dict(outer_race_diameter_mm=30.0), "outer_race_diameter_mm (30) must exceed"),
    ("zero-mass", dict(mass_pedestal_kg=0), "mass_pedestal_kg must be positive"),
    ("unknown", dict(ball_diameter=7.94), "unknown bearing key(s) ball_diameter"),
]


@pytest.mark.parametrize("change,match", [c[1:] for c in BAD_CATALOGUE], ids=[c[0] for c in BAD_CATALOGUE])
def test_bad_catalogue_values_name_the_key(change, match):
    values = {**dict(ball_diameter_mm=7.94, pitch_diameter_mm=39.04, n_balls=9), **change}
    with pytest.raises(ConfigError, match=re.escape(match)):
        geometry_from_catalogue(**values)


def test_missing_required_keys_are_named():
    with pytest.raises(ConfigError, match="missing required key.* n_balls"):
        geometry_from_catalogue(ball_diameter_mm=7.94, pitch_diameter_mm=39.04)


def test_geometry_dict_round_trip_and_checks():
    g, _ = geometry_from_catalogue("SKF 6205", ball_diameter_mm=7.94, pitch_diameter_mm=39.04, n_balls=9)
    assert geometry_from_dict(json.loads(json.dumps(geometry_to_dict(g)))) == g
    with pytest.raises(ConfigError, match="ball_diameter must be a finite number"):
        geometry_from_dict({**geometry_to_dict(g), "ball_diameter": "x"})
    with pytest.raises(ConfigError, match=r"missing field\(s\) \['n_balls'\]"):
        geometry_from_dict({k: v for k, v in geometry_to_dict(g).items() if k != "n_balls"})
