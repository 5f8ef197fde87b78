"""Bearing catalog (Table III) and fault frequencies against published hand values."""

import pytest

from probrul.bearings import BEARINGS, fault_frequencies, get_bearing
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
