"""The record-level fault-line statistics: a comb finds a slipped fundamental and its family."""

import numpy as np
import pytest

from probrul.bearings import fault_families, get_bearing
from probrul.inference.line_spectrum import LINE_NAMES, family_grids, line_statistics
from probrul.signal import harmonic_comb, impulsive_band, squared_envelope_spectrum

FS = 25600.0
N = 2560


def _ringing_impacts(rate_hz: float, rng, *, n_snapshots: int, mode_hz: float = 5000.0, level: float = 1.0,
                     zeta: float = 0.03):
    """(n_snapshots, N) impacts at ``rate_hz`` (random phase per snapshot, 1 % jitter) ringing
    through one mode, in unit Gaussian noise."""
    t = np.arange(N) / FS
    t = t[t < np.log(1e3) / (2 * np.pi * mode_hz * zeta)]  # rung down to 1e-3: no step at its end
    kernel = np.exp(-2 * np.pi * mode_hz * zeta * t) * np.sin(2 * np.pi * mode_hz * t)
    out = rng.standard_normal((n_snapshots, N))
    for i in range(n_snapshots):
        times = np.arange(rng.uniform(0, 1 / rate_hz), N / FS, 1 / rate_hz)
        times = times + rng.normal(0, 0.01 / rate_hz, times.size)
        pulses = np.zeros(N)
        np.add.at(pulses, np.clip((times * FS).astype(int), 0, N - 1), level)
        out[i] += 3 * np.convolve(pulses, kernel)[:N]
    return out


def _ratio(x, early):
    freqs, ses = squared_envelope_spectrum(x, FS, band_hz=(2000.0, 10000.0), max_hz=1010.0)
    _, ref = squared_envelope_spectrum(early, FS, band_hz=(2000.0, 10000.0), max_hz=1010.0)
    return freqs, ses.mean(axis=0) / ref.mean(axis=0)


def test_the_ses_of_gaussian_noise_is_flat_and_ignores_its_level():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((40, N))
    freqs, ses = squared_envelope_spectrum(x, FS, band_hz=(2000.0, 10000.0), max_hz=1000.0)
    _, louder = squared_envelope_spectrum(10 * x, FS, band_hz=(2000.0, 10000.0), max_hz=1000.0)
    np.testing.assert_allclose(louder, ses, rtol=1e-9)
    mean = ses.mean(axis=0)
    # away from 0 Hz (the Hann window's main lobe around the removed mean) it is one level
    low, high = np.median(mean[(freqs > 50) & (freqs < 500)]), np.median(mean[freqs > 500])
    assert abs(low / high - 1.0) < 0.1


def test_the_comb_finds_a_slipped_outer_race_fundamental_to_a_tenth_of_a_percent():
    rng = np.random.default_rng(1)
    geometry = get_bearing("femto")
    rates = fault_families(geometry, 1800.0)
    slipped = rates["bpfo"][0] * (1 - 0.008)
    freqs, ratio = _ratio(_ringing_impacts(slipped, rng, n_snapshots=12), rng.standard_normal((30, N)))
    stats = dict(zip(LINE_NAMES, line_statistics(freqs, ratio, rates)))
    # within two steps of the comb's grid: the checks read the estimator's own scatter from
    # replicates, so it need not be finer
    assert stats["line:bpfo_order"] == pytest.approx(1 - 0.008, abs=0.002)
    assert stats["line:bpfi_over_bpfo"] < -1.0 and stats["line:ball_over_bpfo"] < -1.0


def test_an_inner_race_train_lifts_its_own_family_not_the_ball_three_percent_away():
    rng = np.random.default_rng(2)
    rates = fault_families(get_bearing("femto"), 1800.0)
    freqs, ratio = _ratio(_ringing_impacts(rates["bpfi"][0], rng, n_snapshots=12, level=0.5), rng.standard_normal((30, N)))
    stats = dict(zip(LINE_NAMES, line_statistics(freqs, ratio, rates)))
    assert stats["line:bpfi_over_bpfo"] > stats["line:ball_over_bpfo"] + 0.5
    assert stats["line:bpfi_over_bpfo"] > 0.5
    noise = dict(zip(LINE_NAMES, line_statistics(*_ratio(rng.standard_normal((12, N)), rng.standard_normal((30, N))), rates)))
    assert abs(noise["line:bpfi_over_bpfo"]) < 0.5 and abs(noise["line:ball_over_bpfo"]) < 0.5


@pytest.mark.parametrize("mode_hz", [1500.0, 5000.0, 9000.0])
def test_the_impulsive_band_is_where_the_impacts_ring(mode_hz):
    """Impacts that ring down between strikes (what kurtosis sees: a 1.5 kHz mode at 3 % damping
    rings through the next of 168 strikes a second and reads as a tone, not as impacts)."""
    rng = np.random.default_rng(5)
    x = _ringing_impacts(168.0, rng, n_snapshots=6, mode_hz=mode_hz, level=0.5, zeta=0.05)
    lo, hi = impulsive_band(x, FS)
    assert lo <= mode_hz <= hi and hi - lo == pytest.approx(FS / 16)


def test_family_windows_never_overlap():
    rates = fault_families(get_bearing("femto"), 1800.0)
    grids = family_grids(rates)
    spans = sorted((g.min(), g.max()) for g in grids.values())
    assert all(a[1] < b[0] for a, b in zip(spans, spans[1:]))
    for name, g in grids.items():
        assert g.min() <= rates[name][0] <= g.max()


def test_harmonic_comb_averages_the_same_harmonics_of_each_fundamental():
    freqs = np.arange(0, 1000.0, 0.5)
    ratio = np.ones_like(freqs)
    ratio[[200, 400, 600, 800]] = 11.0  # lines at 100, 200, 300, 400 Hz
    scores = harmonic_comb(freqs, ratio, np.array([100.0, 103.0]), 450.0)
    assert scores[0] == pytest.approx(11.0)
    assert scores[1] == pytest.approx(1.0)
    # 112.6 Hz has only three harmonics under 450 Hz: both candidates use three, so a weak fourth
    # line of the true fundamental does not hand the comb to a wrong one
    ratio[800] = 1.0
    scores = harmonic_comb(freqs, ratio, np.array([100.0, 112.6]), 450.0)
    assert scores[0] == pytest.approx(11.0) and scores[0] > scores[1]


def test_line_checks_are_gaussian_one_sided_for_contrasts_and_tested_with_the_rest():
    from probrul.inference.criticism import run_checks
    from probrul.inference.fault_lines import LineReplicates
    from tests.inference.test_criticism import _synthetic_predictive

    rng = np.random.default_rng(4)
    draws = np.stack([1.0 + 0.001 * rng.standard_normal(200), rng.normal(-1.5, 0.2, 200), rng.normal(-1.5, 0.2, 200)], axis=1)
    bias = {"line:bpfo_order": 0.001, "line:bpfi_over_bpfo": 0.2, "line:ball_over_bpfo": 0.2}

    def checks(observed):
        lines = LineReplicates(LINE_NAMES, np.array(observed), draws)
        return {c.name: c for c in run_checks(_synthetic_predictive(np.random.default_rng(0)), alpha=0.05,
                                              lines=lines, line_bias=bias)}

    fine = checks([1.0, -1.5, -1.5])
    assert not any(fine[n].failed for n in LINE_NAMES)
    assert fine["line:bpfi_over_bpfo"].p_value == pytest.approx(0.5, abs=0.05)
    # an inner-race family standing out of the outer race's, and a slipped fundamental
    found = checks([0.985, 0.5, -1.5])
    assert found["line:bpfo_order"].failed and found["line:bpfi_over_bpfo"].failed and not found["line:ball_over_bpfo"].failed
    # a family standing out less than predicted is the model's own outer race, not a misfit
    assert not checks([1.0, -4.0, -4.0])["line:bpfi_over_bpfo"].failed
    # the bias counts: 0.4 % off a fundamental whose replicates agree to 0.1 % is z ~ 3, within BH
    assert checks([0.997, -1.5, -1.5])["line:bpfo_order"].discrepancy == pytest.approx(0.003 / np.hypot(0.001, 0.001), rel=0.1)


def test_record_lines_see_the_slip_the_base_model_lacks():
    """On a simulated life (0.1 s snapshots) whose rolling elements slip 2 %, the late record's
    outer-race comb sits 2 % below BPFO, and the base model's replicated records at BPFO."""
    from probrul.inference.calibrate import calibrate
    from probrul.inference.criticism import criticism_calibration
    from probrul.inference.fault_lines import record_lines
    from probrul.pipeline.simulate import simulate_life
    from tests.inference.test_criticism import SCENARIO

    life = simulate_life(**{**SCENARIO, "minutes": 14, "n_samples": 2560}, seed=2, effects=["slip=0.02"])
    cal = calibrate(life, criticism_calibration(particles=8, ensemble=2, noise_g=(0.4, 0.4), rig="paper"), progress=False)
    lines = record_lines(cal, life, replicates=20, rng=np.random.default_rng(0))
    order = LINE_NAMES.index("line:bpfo_order")
    assert lines.observed[order] == pytest.approx(0.98, abs=0.002)
    assert np.all(np.abs(lines.draws[:, order] - 1.0) < 0.005)


@pytest.mark.parametrize("slip,level,expected", [(0.012, 1.0, 0.012), (0.0, 1.0, None), (0.012, 0.0, None)],
                         ids=["slipped-line", "line-at-bpfo", "no-line"])
def test_located_slip_reads_the_records_own_lines(slip, level, expected):
    """A slipped outer-race train (1 % jitter per impact) gives its slip to 0.2 %; a train at BPFO and a
    record with no line give none (nothing to locate a slip from)."""
    from probrul.data.record import BearingRecord
    from probrul.inference.line_spectrum import located_slip

    rng = np.random.default_rng(6)
    bpfo = fault_families(get_bearing("femto"), 1800.0)["bpfo"][0]
    x = np.concatenate([rng.standard_normal((30, N)),
                        _ringing_impacts(bpfo * (1 - slip), rng, n_snapshots=10, level=level)])
    record = BearingRecord(dataset="simulated", bearing="Test_1", rpm=1800.0, load_n=4000.0, fs_hz=FS,
                           t_s=np.arange(40) * 60.0, h=x.copy(), v=x, geometry=get_bearing("femto"))
    got = located_slip(record)
    if expected is None:
        assert got is None
    else:
        assert got == pytest.approx(expected, abs=0.002)  # within the located prior's 0.3 %
