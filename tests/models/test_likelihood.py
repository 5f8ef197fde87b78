"""Snapshot summaries, eq. 16 model-form variance and the likelihood of eq. 15."""

import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.errors import ConfigError
from probrul.models.dynamics import MECH_FIELDS, mech_matrix, simulate_batch
from probrul.models.likelihood import (
    SUMMARY_SETS,
    SummaryNoise,
    correlation_log_weight,
    ensemble_overrides,
    gaussian_log_likelihood,
    snapshot_summaries,
)

GEOM = get_bearing("femto")
SPALL = dict(rpm=1800.0, load_n=4000.0, location="outer", stage="spall", width_m=1e-3, depth_m=20e-6)


@pytest.fixture(scope="module")
def shifted_spalls():
    """The same spall seen at three ball phases (defect angle shifted within the load zone)."""
    return np.array([simulate_batch(GEOM, defect_angle_rad=a, **SPALL)[0] for a in (1.25, 1.3, 1.4)])


def test_summaries_are_phase_robust_where_raw_correlation_is_not(shifted_spalls):
    x = shifted_spalls
    s = snapshot_summaries(x[:, 0], x[:, 1], fs_hz=25600, rpm=1800, geometry=GEOM)
    corr = np.corrcoef(x[:, 1])[np.triu_indices(3, 1)]
    assert np.all(np.abs(corr) < 0.5)  # Algorithm 1's score barely tells these apart from noise
    assert np.ptp(s[:, 1]) < 0.3  # log RMS of the vertical channel agrees within 30%
    assert np.ptp(s[:, 3]) < 0.2


@pytest.mark.parametrize("summary_set", sorted(SUMMARY_SETS))
def test_summary_shapes_and_order(summary_set, shifted_spalls):
    x = shifted_spalls
    s = snapshot_summaries(x[:, 0], x[:, 1], fs_hz=25600, rpm=1800, geometry=GEOM, summary_set=summary_set)
    assert s.shape == (3, len(SUMMARY_SETS[summary_set]))
    assert np.all(np.isfinite(s))
    noise = np.random.default_rng(0).standard_normal((2, 2560))
    quiet = snapshot_summaries(noise[0] * 0.1, noise[1] * 0.1, fs_hz=25600, rpm=1800, geometry=GEOM, summary_set=summary_set)
    assert quiet[1] == pytest.approx(np.log(0.1), abs=0.05)  # log RMS of 0.1 g white noise
    assert quiet[3] == pytest.approx(np.log(3.0), abs=0.15)  # Gaussian kurtosis


def test_unknown_summary_set():
    with pytest.raises(ConfigError, match="unknown summary set"):
        snapshot_summaries(np.zeros(8), np.zeros(8), fs_hz=1.0, rpm=1.0, geometry=GEOM, summary_set="nope")


def test_ensemble_members_perturb_table_iii():
    members = ensemble_overrides(GEOM, 5, spread=0.1, seed=3)
    assert set(members) == set(MECH_FIELDS[:9])
    factors = np.array([members[k] / getattr(GEOM, k) for k in members])
    assert factors.shape == (9, 5)
    assert np.all(factors[:, 0] == 1.0)
    assert np.all((factors > 0.5) & (factors < 2.0)) and np.std(np.log(factors[:, 1:])) > 0.03
    again = ensemble_overrides(GEOM, 5, spread=0.1, seed=3)
    assert all(np.array_equal(again[k], members[k]) for k in members)
    with pytest.raises(ConfigError, match="ensemble size"):
        ensemble_overrides(GEOM, 0)


def test_model_form_variance_widens_the_likelihood():
    observed = np.array([0.0, 0.0])
    noise = SummaryNoise(sd=np.array([0.1, 0.1]))
    tight = np.zeros((1, 4, 2)) + 1.0  # all members agree on a wrong value
    spread = tight + np.array([-1, 1, -1, 1])[None, :, None] * 1.0  # same mean, gamma = 1
    assert gaussian_log_likelihood(spread, observed, noise)[0] > gaussian_log_likelihood(tight, observed, noise)[0]
    exact = -0.5 * 2 * (1.0 / 0.01 + np.log(2 * np.pi * 0.01))
    assert gaussian_log_likelihood(tight, observed, noise)[0] == pytest.approx(exact)


def test_correlation_weight_prefers_the_same_signal(shifted_spalls):
    obs = shifted_spalls[0, 1]
    sims = shifted_spalls[:, 1][:, None, :]
    w = correlation_log_weight(sims, obs)
    assert w[0] == pytest.approx(0.0, abs=1e-9)
    assert np.all(w[1:] < w[0])


def test_overrides_feed_the_simulator():
    members = ensemble_overrides(GEOM, 3, spread=0.2, seed=0)
    mech = mech_matrix(GEOM, 3, members)
    assert mech[:, 0] == pytest.approx(members["mass_shaft"])
    x = simulate_batch(GEOM, n_samples=1280, mech_overrides=members, **SPALL)
    assert np.std(np.std(x[:, 1], axis=-1)) > 0  # members respond differently


def test_student_t_matches_scipy_and_forgives_outliers():
    from scipy.stats import t as student_t

    from probrul.models.likelihood import student_t_log_likelihood

    noise = SummaryNoise(sd=np.array([0.2, 0.1]))
    sim = np.array([[[0.0, 1.0]], [[3.0, 1.0]]])  # two particles, one member
    obs = np.array([0.5, 1.1])
    ll = student_t_log_likelihood(sim, obs, noise, dof=4.0)
    exact = student_t.logpdf(0.5, 4.0, loc=0.0, scale=0.2) + student_t.logpdf(1.1, 4.0, loc=1.0, scale=0.1)
    assert ll[0] == pytest.approx(exact)
    far = np.array([30.0, 1.1])  # an outlier snapshot, far from both particles
    t_gap = np.ptp(student_t_log_likelihood(sim, far, noise, dof=4.0))
    g_gap = np.ptp(gaussian_log_likelihood(sim, far, noise))
    assert t_gap < 0.05 * g_gap


@pytest.mark.parametrize("n", [2560, 32768])
def test_a_zoomed_envelope_spectrum_is_the_full_one_in_its_range(n):
    """PRONOSTIA's snapshots take the direct sum, XJTU-SY's the FFT: the same bins either way."""
    from probrul.signal import envelope_spectrum

    x = np.random.default_rng(1).standard_normal((3, n))
    freqs, full = envelope_spectrum(x, 25600.0, pad_to=8 * n)
    f, zoom = envelope_spectrum(x, 25600.0, pad_to=8 * n, range_hz=(11.0, 280.0))
    keep = (freqs >= 11.0) & (freqs <= 280.0)
    np.testing.assert_array_equal(f, freqs[keep])
    np.testing.assert_allclose(zoom, full[..., keep], rtol=1e-9, atol=1e-12 * full.max())


@pytest.mark.parametrize("rpm", [1500.0, 1800.0, 2400.0])
def test_envelope_orders_read_only_the_zoomed_range(monkeypatch, rpm):
    """The peak orders, line ratio and sidebands from the zoomed spectrum equal those from the
    whole one: every bin they read (neighbours and sidebands included) lies in the range."""
    import probrul.models.likelihood as likelihood
    from probrul.signal import envelope_spectrum

    # noisy rows put the window peaks anywhere, their edges included
    x = simulate_batch(GEOM, **{**SPALL, "rpm": rpm})[0] + 0.5 * np.random.default_rng(2).standard_normal((100, 2, 2560))
    x = np.moveaxis(x, 1, 0)
    names = SUMMARY_SETS["criticism_checks"]
    zoomed = snapshot_summaries(x[0], x[1], fs_hz=25600.0, rpm=rpm, geometry=GEOM, summary_set="criticism_checks")
    monkeypatch.setattr(likelihood, "envelope_spectrum",
                        lambda v, fs, pad_to=None, range_hz=None, spec=None: envelope_spectrum(v, fs, pad_to=pad_to))
    whole = snapshot_summaries(x[0], x[1], fs_hz=25600.0, rpm=rpm, geometry=GEOM, summary_set="criticism_checks")
    np.testing.assert_allclose(zoomed, whole, rtol=1e-9, atol=1e-9, err_msg=str(names))


@pytest.mark.parametrize("n", [2560, 2561])
def test_the_envelope_is_that_of_scipys_analytic_signal(n):
    from scipy.signal import hilbert

    from probrul.signal import envelope

    x = np.random.default_rng(4).standard_normal((3, 2, n))
    kept = x.copy()
    np.testing.assert_allclose(envelope(x), np.abs(hilbert(x, axis=-1)), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(x, kept)  # the input is left as it is
    # a strided view gives the numbers of its contiguous copy, to the bit
    np.testing.assert_array_equal(envelope(np.asfortranarray(x)), envelope(x))


def test_shaft_order_powers_of_a_batch_are_those_of_each_snapshot():
    from probrul.models.likelihood import SHAFT_ORDERS, shaft_order_powers

    x = np.random.default_rng(5).standard_normal((3, 2, 2560))
    batch = shaft_order_powers(x, 25600.0, 1800.0)
    assert batch.shape == (3, 2, len(SHAFT_ORDERS))
    for i in range(3):
        for j in range(2):
            np.testing.assert_allclose(batch[i, j], shaft_order_powers(x[i, j], 25600.0, 1800.0), rtol=1e-12)


def test_rms_and_kurtosis_are_the_moment_formulas():
    from probrul.signal import rms_and_kurtosis

    x = np.random.default_rng(5).standard_normal((4, 3, 257)) * 3.0 + 1.0
    x[0, 0] = 2.5  # a constant row: kurtosis 0, not a division by zero
    x[0, 1, 7] = np.nan
    level, kurt = rms_and_kurtosis(x)
    d = x - x.mean(axis=-1, keepdims=True)
    var = (d**2).mean(axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        expect = np.where(var > 0, (d**4).mean(axis=-1) / var**2, 0.0)
    np.testing.assert_allclose(level, np.sqrt((x**2).mean(axis=-1)), rtol=1e-12)
    np.testing.assert_allclose(kurt, np.where(np.isnan(var), np.nan, expect), rtol=1e-12)
    assert kurt[0, 0] == 0.0 and np.isnan(kurt[0, 1]) and np.isnan(level[0, 1])


def test_an_envelope_order_whose_window_holds_no_bin_is_refused_by_name(monkeypatch):
    """At 300 rpm FTF is 2.2 Hz: its window holds no bin of a 0.1 s snapshot's spectrum."""
    monkeypatch.setitem(SUMMARY_SETS, "with_ftf", ("log_rms_v", "env_order_ftf_v"))
    x = np.random.default_rng(5).standard_normal((2, 2560))
    with pytest.raises(ConfigError, match="env_order_ftf_v"):
        snapshot_summaries(x, x, fs_hz=25600.0, rpm=300.0, geometry=GEOM, summary_set="with_ftf")
    # the checks' set leaves FTF out and works at that speed
    assert np.isfinite(snapshot_summaries(x, x, fs_hz=25600.0, rpm=300.0, geometry=GEOM,
                                          summary_set="criticism_checks")).all()


def _shaft_contrast(x: np.ndarray, rpm: float = 1650.0) -> np.ndarray:
    """(n, 2) shaft_1x_v, shaft_2x_v of vertical snapshots x (n, 2560) at 25.6 kHz."""
    s = snapshot_summaries(x, x, fs_hz=25600.0, rpm=rpm, geometry=GEOM, summary_set="criticism")
    names = SUMMARY_SETS["criticism"]
    return s[:, [names.index("shaft_1x_v"), names.index("shaft_2x_v")]]


def test_shaft_lines_stand_out_of_the_half_orders_and_not_of_low_frequency_broadband():
    """A 1x line (unbalance) lifts shaft_1x_v by its power over the half orders'; a growing
    low-frequency broadband, which lifts line and half orders alike, does not lift it."""
    rng = np.random.default_rng(3)
    t = np.arange(2560) / 25600.0
    noise = 0.3 * rng.standard_normal((400, 2560))
    fr = 1650.0 / 60.0  # 2.75 revolutions a snapshot: the orders are not the DFT's bins
    line = 0.2 * np.sin(2 * np.pi * fr * t + rng.uniform(0, 2 * np.pi, (400, 1)))
    quiet, loud = _shaft_contrast(noise), _shaft_contrast(noise + line)
    assert abs(np.median(quiet[:, 0])) < 0.5 and abs(np.median(quiet[:, 1])) < 0.5
    # white noise of sd s puts 4 s^2 / n of power at each order (two coefficients of variance
    # 2 s^2 / n): the line's 0.2^2 stands ~280x over it
    assert np.median(loud[:, 0]) == pytest.approx(np.log(0.04 / (4 * 0.09 / 2560)), abs=0.4)
    assert abs(np.median(loud[:, 1] - quiet[:, 1])) < 0.5  # a 1x line leaves 2x alone
    # 0-200 Hz broadband ten times the white noise's level there
    spec = np.fft.rfft(rng.standard_normal((400, 2560)), axis=-1)
    spec[:, np.fft.rfftfreq(2560, 1 / 25600.0) > 200.0] = 0.0
    rumble = np.fft.irfft(spec, n=2560, axis=-1)
    rumble *= 10 * 0.3 / rumble.std()
    assert abs(np.median(_shaft_contrast(noise + rumble)[:, 0])) < 0.5


def test_shaft_lines_weigh_nothing_where_a_snapshot_is_shorter_than_two_revolutions():
    x = np.random.default_rng(5).standard_normal((3, 2560))
    assert np.all(_shaft_contrast(x, rpm=600.0) == 0.0)  # one revolution in 0.1 s
    assert np.all(_shaft_contrast(x, rpm=1800.0) != 0.0)
