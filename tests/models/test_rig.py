"""The learned rig: modes, floor and shaft lines recovered from synthetic healthy data whose
structure is known, the path it implies, the netCDF round trip, and bad healthy starts."""

import numpy as np
import pytest
from scipy.signal import iirpeak, lfilter

from probrul.bearings import get_bearing
from probrul.data.record import BearingRecord
from probrul.errors import DataError
from probrul.inference.rig import PATH_LEAD_SAMPLES, REFERENCE_WIDTHS_UM, healthy_start, learn_rig, reference_excitation
from probrul.models.likelihood import SUMMARY_SETS, snapshot_summaries
from probrul.models.rig import (
    defect_path_taps,
    LearnedRig,
    RigModel,
    healthy_background,
    healthy_psd,
    identify_rig,
    model_psd,
    path_response,
    refined_defect_path_taps,
    steady_part,
    transmit,
    without_shaft_lines,
)

FS, N = 25600.0, 2560
MODES = ((2300.0, 0.02, 5.0), (7100.0, 0.04, 3.0))  # (f_n, zeta, gain): the truth


def _healthy(n_snap, rng, modes=MODES, shaft_g=(0.05, 0.02), rpm=1800.0):
    """White excitation through known modes (scipy's peaking filters, not probrul's: unit gain at
    f_n, quality factor 1 / (2 zeta)), plus 1x and 2x lines of known amplitude."""
    t = np.arange(N) / FS
    out = np.empty((n_snap, N))
    peaks = [(g, iirpeak(f, 1.0 / (2.0 * z), fs=FS)) for f, z, g in modes]
    for k in range(n_snap):
        e = 0.1 * rng.standard_normal(N)
        x = e.copy()
        for g, (b, a) in peaks:
            x += g * lfilter(b, a, e)
        for harmonic, amp in enumerate(shaft_g, start=1):
            x += amp * np.sin(2 * np.pi * harmonic * rpm / 60 * t + rng.uniform(0, 2 * np.pi))
        out[k] = x
    return out


def test_identify_rig_recovers_known_modes_and_shaft_lines():
    rng = np.random.default_rng(1)
    h, v = _healthy(20, rng), _healthy(20, rng, modes=MODES[:1])
    rig = identify_rig(h, v, fs_hz=FS, rpm=1800.0)
    for (f, z, g), f_hat, z_hat, g_hat in zip(MODES, rig.modes_hz[0], rig.damping[0], rig.gains[0]):
        assert f_hat == pytest.approx(f, rel=0.02)
        assert z_hat == pytest.approx(z, rel=0.5)  # half-power bandwidth on 50 Hz bins
        assert g_hat == pytest.approx(g, rel=0.35)
    assert rig.n_modes(0) == 2 and rig.n_modes(1) == 1
    assert rig.shaft_g[0] == pytest.approx([0.05, 0.02], rel=0.15)
    # the path it implies reproduces the measured healthy PSD within 2 dB over the modes' band
    band = rig.freqs_hz > 500
    err_db = np.abs(10 * np.log10(model_psd(rig)[0, band] / rig.psd[0, band]))
    assert np.median(err_db) < 2.0


def test_white_noise_has_no_mode():
    rng = np.random.default_rng(2)
    x = rng.standard_normal((10, N))
    rig = identify_rig(x, x.copy(), fs_hz=FS, rpm=1800.0)
    assert rig.n_modes(0) == 0
    assert np.allclose(path_response(rig, 0), 1.0)


def test_transmit_rings_each_mode_at_its_gain():
    rig = identify_rig(_healthy(10, np.random.default_rng(3)), _healthy(10, np.random.default_rng(4)), fs_hz=FS, rpm=1800.0)
    impulse = np.zeros((1, N))
    impulse[0, 100] = 1.0
    y = transmit(impulse, rig)
    assert y.shape == (1, 2, N)
    spec = np.abs(np.fft.rfft(y[0, 0])) ** 2
    freqs = np.fft.rfftfreq(N, 1 / FS)
    expect = path_response(rig, 0, freqs) * rig.broadband[0] ** 2
    assert np.allclose(spec[freqs > 500], expect[freqs > 500], rtol=0.1)


def test_background_is_the_pool_shifted():
    rng = np.random.default_rng(5)
    pool_h, pool_v = rng.standard_normal((4, 64)), rng.standard_normal((4, 64))
    x = healthy_background(pool_h, pool_v, (3, 2), np.random.default_rng(0))
    assert x.shape == (3, 2, 2, 64)
    for snap in x.reshape(-1, 2, 64):
        # every draw is one pool snapshot, circularly shifted, both channels with the same lag
        matches = [(i, s) for i in range(4) for s in range(64)
                   if np.allclose(np.roll(pool_h[i], -s), snap[0]) and np.allclose(np.roll(pool_v[i], -s), snap[1])]
        assert matches
    onto = np.random.default_rng(6).standard_normal((3, 2, 2, 80))[..., 8:72]  # a view, as a calibration passes
    both = healthy_background(pool_h, pool_v, (3, 2), np.random.default_rng(0), onto=onto)
    np.testing.assert_array_equal(both, onto + x)
    steady = (rng.standard_normal((4, 64)), rng.standard_normal((4, 64)))
    kept = healthy_background(pool_h, pool_v, (3, 2), np.random.default_rng(0), steady=steady)
    pick = np.random.default_rng(0).integers(0, 4, size=6)  # the draws' first stream: the snapshots picked
    np.testing.assert_allclose(kept - x, np.stack([steady[0][pick], steady[1][pick]], axis=1).reshape(3, 2, 2, 64))


def test_a_learned_rigs_background_keeps_a_shaft_line_that_does_not_fit_a_snapshot_whole():
    """At 1650 rpm a 0.1 s snapshot holds 2.75 revolutions: a circular shift splices the 1x line
    and spreads it over the half orders; the rig's background keeps it (and what is below 1 kHz)
    in place, and still shifts the rest."""
    rng = np.random.default_rng(8)
    rpm = 1650.0
    pool = _healthy(40, rng, shaft_g=(0.05, 0.0), rpm=rpm)
    rig = RigModel(path=identify_rig(pool, pool, fs_hz=FS, rpm=rpm), pool_h=pool, pool_v=pool)
    kept = rig.background((400,), np.random.default_rng(1))[:, 1]
    spliced = healthy_background(pool, pool, (400,), np.random.default_rng(1))[:, 1]

    def contrast(x):  # 1x power over the half orders', median over snapshots
        s = snapshot_summaries(x, x, fs_hz=FS, rpm=rpm, geometry=get_bearing("femto"), summary_set="criticism")
        return np.median(s[:, SUMMARY_SETS["criticism"].index("shaft_1x_v")])

    assert contrast(kept) == pytest.approx(contrast(pool), abs=0.3)
    assert contrast(spliced) < contrast(pool) - 1.0
    draws = np.random.default_rng(1)
    pick, lag = draws.integers(0, 40, size=400), draws.integers(0, N, size=400)
    low = steady_part(pool, FS)
    expect = [low[p] + np.roll(pool[p] - low[p], -s) for p, s in zip(pick, lag)]
    np.testing.assert_allclose(kept, expect, atol=1e-12)


def test_dataset_round_trip():
    rig = identify_rig(_healthy(6, np.random.default_rng(6)), _healthy(6, np.random.default_rng(7)), fs_hz=FS, rpm=1800.0)
    back = LearnedRig.from_dataset(rig.to_dataset())
    assert back.summary() == rig.summary()
    assert np.array_equal(back.psd, rig.psd)
    from dataclasses import replace

    slipped = replace(rig, defect_taps=np.ones((2, 511)), defect_slip_ratio=0.012)
    assert LearnedRig.from_dataset(slipped.to_dataset()).defect_slip_ratio == 0.012


def _record(h, v, dt_s=10.0):
    n = h.shape[0]
    return BearingRecord(dataset="simulated", bearing="Test_1", rpm=1800.0, load_n=4000.0, fs_hz=FS,
                         t_s=np.arange(n) * dt_s, h=h, v=v, geometry=get_bearing("femto"))


def test_too_short_and_degrading_healthy_starts_are_refused():
    rng = np.random.default_rng(8)
    h = _healthy(12, rng)
    with pytest.raises(DataError, match="too few to learn the rig"):
        learn_rig(_record(h, h), until_s=10.0)
    rising = h * np.linspace(1, 4, 12)[:, None]
    with pytest.raises(DataError, match="no healthy part"):
        learn_rig(_record(rising, rising), until_s=110.0)
    assert healthy_start(_record(h, h), until_s=110.0).size == 12
    with pytest.raises(DataError, match="NaN"):
        bad = h.copy()
        bad[2, 5] = np.nan
        identify_rig(bad, bad, fs_hz=FS, rpm=1800.0)


def test_defect_path_puts_the_response_where_the_excess_is():
    """A defect that rings a 6 kHz mode the healthy rig does not show: the path from the excess
    spectrum over the excitation's carries a flat excitation to a response peaking there."""
    freqs = np.linspace(0, FS / 2, 257)
    excitation = np.full(freqs.size, 1e-6)
    excess = np.stack([np.full(freqs.size, 1e-8), 1e-8 + 1e-5 * np.exp(-0.5 * ((freqs - 6000) / 150) ** 2)])
    taps = defect_path_taps(excess, excitation)
    assert taps.shape == (2, 511)
    response = np.abs(np.fft.rfft(taps, n=4096, axis=-1)) ** 2
    f = np.fft.rfftfreq(4096, 1 / FS)
    assert abs(f[np.argmax(response[1])] - 6000) < 100
    assert response[1].max() / np.median(response[1]) > 100
    # minimum phase: the energy comes first, a mode rings after its impact
    energy = np.cumsum(taps[1] ** 2) / np.sum(taps[1] ** 2)
    assert energy[100] > 0.9


def test_learned_rig_identifies_the_defect_path_only_when_the_record_shows_one():
    rng = np.random.default_rng(9)
    h = _healthy(40, rng)
    quiet = learn_rig(_record(h, h.copy()), until_s=100.0)
    assert quiet.path.defect_taps is None  # nothing added after the healthy start
    grown = h.copy()
    b, a = iirpeak(6000.0, 25.0, fs=FS)
    grown[20:] += 3 * lfilter(b, a, rng.standard_normal((20, N)), axis=-1)
    record = _record(grown, grown.copy())
    rig = learn_rig(record, until_s=100.0)
    assert rig.path.defect_taps is not None
    # Gaussian noise added: the least impulsive of the candidate spalls, the widest
    assert rig.path.defect_width_um == max(REFERENCE_WIDTHS_UM)
    excitation = reference_excitation(record, rig.path.defect_width_um, n_samples=N + PATH_LEAD_SAMPLES)
    y = transmit(excitation, rig.path)[..., PATH_LEAD_SAMPLES:]
    f, spec = healthy_psd(y[:, 1], FS)
    assert abs(f[np.argmax(spec)] - 6000) < 200
    back = LearnedRig.from_dataset(rig.path.to_dataset())
    assert back.defect_taps.shape == rig.path.defect_taps.shape
    assert back.defect_width_um == rig.path.defect_width_um


def test_shaft_lines_are_not_taken_for_a_defect():
    """A record whose only change is a growing 1x line (unbalance) shows no defect to identify a
    path from: the lines are the rig's and the shaft extension's, not the ringing of impacts."""
    rng = np.random.default_rng(4)
    h = _healthy(40, rng)
    t = np.arange(N) / FS
    grown = h.copy()
    grown[20:] += 0.5 * np.sin(2 * np.pi * 30.0 * t + rng.uniform(0, 2 * np.pi, (20, 1)))  # 10x the healthy 1x
    assert learn_rig(_record(grown, grown.copy()), until_s=100.0).path.defect_taps is None
    lines = 0.3 * np.sin(2 * np.pi * 30.0 * t + 1.0) + 0.1 * np.cos(2 * np.pi * 60.0 * t)
    noise = rng.standard_normal((3, N))
    cleaned = without_shaft_lines(noise + lines, FS, 1800.0)
    np.testing.assert_allclose(cleaned, without_shaft_lines(noise, FS, 1800.0), atol=1e-9)
    assert np.std(cleaned - noise) < 0.1 * np.std(noise)  # of the noise only its own few 1x and 2x components go


@pytest.mark.needs_data
def test_real_healthy_spectra_are_reproduced_by_the_learned_path(data_root):
    """On measured PRONOSTIA healthy starts (data probrul did not make) the path the rig implies
    reproduces the measured PSD over 0.5-12.8 kHz within 4 dB (median), both channels."""
    from probrul.data.readers import load_bearing

    for bearing in ("Bearing1_1", "Bearing2_1", "Bearing3_3"):
        record = load_bearing(data_root / "femto" / f"{bearing}.npz")
        rig = learn_rig(record, until_s=540.0, defect_path=False).path
        band = rig.freqs_hz > 500
        err_db = np.abs(10 * np.log10(model_psd(rig)[:, band] / rig.psd[:, band]))
        assert np.all(np.median(err_db, axis=1) < 4.0), (bearing, np.median(err_db, axis=1))
        assert all(rig.n_modes(c) >= 1 for c in range(2))


def test_refined_defect_path_reproduces_the_excess_band_by_band():
    """A ball-pass line spectrum falling five decades over the band, and an excess peaking at
    8 kHz where the excitation is weakest: the one-pass path misses the excess's 800 Hz band
    energies, the refined one meets them."""
    from scipy.signal import butter

    t = np.arange(N)
    impacts = (t % 152 == 0).astype(float)  # 168 Hz
    b, a = butter(3, 1500.0, fs=FS)
    excitation = lfilter(b, a, impacts)[None]
    freqs, ex_psd = healthy_psd(excitation, FS)
    excess = np.stack([1e-7 + 1e-4 * np.exp(-0.5 * ((freqs - f0) / 400) ** 2) for f0 in (8000.0, 5000.0)])

    def worst_band(taps):
        y = np.stack([np.convolve(excitation[0], k)[:N] for k in taps])
        edges = np.linspace(0, FS / 2, 17)
        ratio = [healthy_psd(y[c][None], FS)[1][m].sum() / excess[c][m].sum()
                 for c in range(2) for m in ((freqs >= lo) & (freqs < hi) for lo, hi in zip(edges[:-1], edges[1:]))]
        return np.max(np.abs(np.log(ratio)))

    plain = worst_band(defect_path_taps(excess, ex_psd))
    refined = worst_band(refined_defect_path_taps(excess, excitation, FS))
    assert refined < 0.15 and plain > 0.3, (refined, plain)


def test_a_defect_path_from_combs_that_do_not_align_carries_bands_not_lines():
    """The model's comb at 168 Hz, the record's 1.5 % slower through a 6 kHz mode: the path from
    their band powers carries the slower comb to the excess band by band (a ratio taken line by
    line lifted the bins between the model's lines, and the slower comb through it came out
    several times too loud where the two combs part)."""
    from scipy.signal import butter

    t = np.arange(8 * N)

    def comb(period):  # impacts every ``period`` samples through a 1.5 kHz low-pass
        b, a = butter(3, 1500.0, fs=FS)
        return lfilter(b, a, (np.mod(t, period) < 1).astype(float))

    model, slipped = comb(152.0), comb(152.0 / 0.985)
    bp, ap = iirpeak(6000.0, 20.0, fs=FS)
    freqs, excess = healthy_psd(lfilter(bp, ap, slipped).reshape(8, N), FS)
    _, model_psd_ = healthy_psd(model.reshape(8, N), FS)
    taps = defect_path_taps(np.stack([excess, excess]), model_psd_)
    y = np.convolve(slipped, taps[1])[: t.size].reshape(8, N)[1:]
    got = healthy_psd(y, FS)[1]
    edges = np.arange(3000.0, 9001.0, 800.0)
    ratio = np.array([got[m].sum() / excess[m].sum() for m in ((freqs >= lo) & (freqs < hi) for lo, hi in zip(edges[:-1], edges[1:]))])
    assert np.all(np.abs(np.log(ratio)) < np.log(1.5)), ratio.round(2)


def test_defect_kurtosis_sees_through_the_background():
    """Cumulants add: sparse impacts (kurtosis about 40) under Gaussian noise of the same variance
    are recovered from the mixture; a defect under half the variance gives no estimate."""
    from probrul.inference.rig import defect_kurtosis

    rng = np.random.default_rng(3)
    healthy = rng.standard_normal((20, N))
    d = rng.standard_normal((20, N)) * (rng.random((20, N)) < 0.025)
    d *= np.sqrt(2.0) / d.std()
    truth = np.log(np.mean(d**4) / np.mean(d**2) ** 2)
    assert abs(defect_kurtosis(rng.standard_normal((20, N)) + d, healthy) - truth) < 0.15
    assert defect_kurtosis(rng.standard_normal((20, N)) + 0.5 * d, healthy) is None


def test_an_impulsive_defect_gets_a_narrow_reference_spall():
    rng = np.random.default_rng(10)
    h = _healthy(40, rng)
    impacts = np.zeros((20, N))
    impacts[:, ::152] = 1.0  # a 168 Hz impact train, each ringing a well damped 6 kHz mode
    b, a = iirpeak(6000.0, 3.0, fs=FS)  # log kurtosis 3.9; a Q of 25 rings into the next impact (1.9)
    grown = h.copy()
    grown[20:] += 4 * lfilter(b, a, impacts, axis=-1)
    rig = learn_rig(_record(grown, grown.copy()), until_s=100.0)
    assert rig.path.defect_width_um < 300
