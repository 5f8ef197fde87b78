"""The independent generator writes what it says, and the blind envelope baseline reads it."""

import filecmp
import time

import numpy as np
import pytest

from probrul.bearings import fault_frequencies, get_bearing
from probrul.data.readers import load_bearing
from tests.independent.envelope_baseline import comb, envelope_diagnosis, line_ratio, squared_envelope_spectrum
from tests.independent.generator import (
    EFFECTS,
    FS_HZ,
    N_SAMPLES,
    START_CLOCK_S,
    healthy_part,
    rig_modes,
    standard_cases,
    write_case,
)

pytestmark = pytest.mark.needs_data

SPACING_S = 60.0
LINE_CASES = ("none", "slip", "inner_race", "ball")


@pytest.fixture(scope="module")
def cases(data_root, tmp_path_factory):
    """The clear seed-0 cases the tests read, written once."""
    out = tmp_path_factory.mktemp("independent")
    return {e: write_case(out, e, effect=e, seed=0, data_root=data_root) for e in LINE_CASES + ("dormant_onset",)}


def test_case_reads_back_with_its_times_and_condition(cases):
    case = cases["none"]
    record = load_bearing(case.path)
    assert case.path.name == "Bearing1_9"
    assert record.n_snapshots == 60 and record.h.shape == (60, N_SAMPLES)
    assert (record.rpm, record.load_n, record.fs_hz) == (case.rpm, case.load_n, FS_HZ) == (1800.0, 4000.0, FS_HZ)
    np.testing.assert_allclose(record.t_s, SPACING_S * np.arange(60))
    assert record.life_min == pytest.approx(case.truth["life_min"]) == pytest.approx(60.0)
    # The clock columns of each file agree with the times told by its number.
    files = sorted(case.path.glob("acc_*.csv"))
    for k in (0, 1, 59):
        hour, minute, second, micro = map(int, files[k].read_text().split("\n", 1)[0].split(",")[:4])
        assert hour * 3600 + minute * 60 + second + micro * 1e-6 == pytest.approx(START_CLOCK_S + k * SPACING_S)


def test_dormant_case_is_the_real_healthy_record_before_onset(cases, data_root):
    case = cases["dormant_onset"]
    record = load_bearing(case.path)
    h, v, _ = healthy_part(case.truth["source"], data_root)
    before = np.flatnonzero(record.t_s / 60.0 < case.truth["onset_time_min"])
    assert 20 <= before.size <= 40
    src = np.asarray(case.truth["source_snapshots"])[before]
    # CSV precision: 3 decimals (float32 adds < 1e-6 g).
    np.testing.assert_allclose(record.h[before], h[src].astype(np.float64), rtol=0, atol=5e-4 + 1e-6)
    np.testing.assert_allclose(record.v[before], v[src].astype(np.float64), rtol=0, atol=5e-4 + 1e-6)
    assert np.abs(record.h[-1] - h[case.truth["source_snapshots"][-1]]).max() > 0.5  # the defect at the end


@pytest.mark.parametrize("effect", LINE_CASES)
def test_late_envelope_line_is_at_the_true_rate(cases, effect):
    case = cases[effect]
    record = load_bearing(case.path)
    rate = case.truth["rate_hz"]
    freq, ses_h = squared_envelope_spectrum(record.h, record.fs_hz)
    ses = ses_h + squared_envelope_spectrum(record.v, record.fs_hz)[1]
    ratio = line_ratio(ses[:12].mean(axis=0), ses[-12:].mean(axis=0), freq)  # first and last 20 %
    # The strongest line near the rate is within one bin (fs / n = 10 Hz) of it ...
    near = (freq > 0.8 * rate) & (freq < 1.2 * rate)
    assert abs(freq[near][np.argmax(ratio[near])] - rate) <= FS_HZ / N_SAMPLES
    # ... and its harmonic comb within 0.3 %: finer than the slip (>= 0.5 %) and the 3 % between
    # BPFI and 2 BSF, so each case's rate is told from the others'.
    f0, score, _ = comb(ratio, freq, rate, 0.95 * rate, 1.05 * rate)
    assert abs(f0 / rate - 1) < 0.003 and score > 10


def test_truth_rates_are_the_kinematic_ones(cases):
    ff = fault_frequencies(get_bearing("femto"), 1800.0)
    t = {e: c.truth for e, c in cases.items()}
    assert t["none"]["rate_hz"] == ff.bpfo and t["inner_race"]["rate_hz"] == ff.bpfi
    assert t["ball"]["rate_hz"] == 2 * ff.bsf and t["ball"]["location"] == "ball"
    assert 0.01 <= t["slip"]["slip_ratio"] <= 0.015
    assert t["slip"]["rate_hz"] == pytest.approx(ff.bpfo * (1 - t["slip"]["slip_ratio"]))


def test_same_seed_same_files_other_seed_other_modes(cases, data_root, tmp_path):
    again = write_case(tmp_path, "none", effect="none", seed=0, data_root=data_root)
    names = sorted(p.name for p in cases["none"].path.iterdir())
    assert names == sorted(p.name for p in again.path.iterdir())
    _, mismatch, errors = filecmp.cmpfiles(cases["none"].path, again.path, names, shallow=False)
    assert not mismatch and not errors
    assert again.truth == cases["none"].truth
    assert rig_modes(0) != rig_modes(1)
    other = write_case(tmp_path, "other", effect="none", seed=1, n_snapshots=2, data_root=data_root)
    assert other.truth["modes"] != again.truth["modes"]


def test_bad_arguments_are_refused(data_root, tmp_path):
    with pytest.raises(ValueError, match="multiple of 10"):
        write_case(tmp_path, "x", spacing_s=15.0, data_root=data_root)
    with pytest.raises(ValueError, match="one of"):
        write_case(tmp_path, "x", effect="cage", data_root=data_root)
    with pytest.raises(ValueError, match="same thing twice"):
        write_case(tmp_path, "x", effect="inner_race+ball", data_root=data_root)


def test_baseline_names_plain_outer_race_none_and_clear_inner_race(cases):
    assert envelope_diagnosis(cases["none"].path, cases["none"].rpm)["cause"] == "none"
    assert envelope_diagnosis(cases["inner_race"].path, cases["inner_race"].rpm)["cause"] == "inner_race"


@pytest.mark.slow
def test_standard_cases_of_one_seed_are_quick_and_read_back(data_root, tmp_path):
    start = time.perf_counter()
    written = standard_cases(tmp_path, seeds=(0,), data_root=data_root)
    assert time.perf_counter() - start < 30.0
    assert len(written) == 2 * (len(EFFECTS) + 1) and len({c.name for c in written}) == len(written)
    for case in written:
        assert load_bearing(case.path).n_snapshots == 60
