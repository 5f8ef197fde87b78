"""Simulated inputs: the cache key, biased parameters, noise at a given SNR, eq. 28 samples."""


import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.data.record import BearingRecord
from probrul.inference.augment import bias_states, physics_samples, posterior_states, simulate_states
from probrul.models.extensions import get_variant


class _Group(dict):
    attrs: dict = {}


class _Posterior:
    """The slice of InferenceData that physics_samples reads: posterior[site].values (1, draws, T, ...)
    and posterior.attrs (the calibration's settings; none: the base model)."""

    def __init__(self, attrs=None, **sites):
        self.posterior = _Group({k: type("V", (), {"values": v})() for k, v in sites.items()})
        self.posterior.attrs = attrs or {}


def _record(n=2, m=512):
    return BearingRecord("simulated", "b", 1800.0, 4000.0, 25600.0, np.arange(n) * 60.0, np.zeros((n, m), np.float32),
                         np.zeros((n, m), np.float32), get_bearing("femto"))


def test_bias_moves_towards_the_first_state_within_the_caps():
    states = {"width_um": np.array([1000.0, 5000.0]), "depth_um": np.array([10.0, 100.0]), "stage": np.array([1, 1])}
    theta_0 = {"width_um": 100.0, "depth_um": 5.0}
    rec = _record()
    up = bias_states(states, theta_0, 0.1, rec)
    np.testing.assert_allclose(up["width_um"], [910.0, 4510.0])
    down = bias_states(states, theta_0, -0.5, rec)
    cap = np.pi * rec.geometry.pitch_diameter / rec.geometry.n_balls * 1e6
    assert down["width_um"][1] == pytest.approx(min(5000.0 + 0.5 * 4900.0, cap))
    np.testing.assert_array_equal(down["stage"], states["stage"])


def test_snr_noise_has_the_asked_power():
    rec = _record(n=4, m=2048)
    states = {"width_um": np.full(4, 800.0), "depth_um": np.full(4, 20.0), "stage": np.ones(4, int)}
    clean = simulate_states(rec, states, location="outer", noise=(0.0, 0.0), rng=np.random.default_rng(0))
    noisy = simulate_states(rec, states, location="outer", noise=(0.0, 0.0), rng=np.random.default_rng(0), snr_db=10.0)
    ratio = np.mean(clean**2, axis=-1) / np.mean((noisy - clean) ** 2, axis=-1)
    np.testing.assert_allclose(10 * np.log10(ratio), 10.0, atol=0.5)


def test_physics_samples_take_the_rate_of_each_stage():
    width = np.full((1, 3, 2), 100.0)
    stage = np.array([[[0, 1]] * 3])
    rates = np.broadcast_to(np.array([10.0, 200.0]), (1, 3, 2, 2)).copy()
    post = _Posterior(width_um=width, depth_um=width / 10, stage=stage, width_rate=rates, depth_rate=rates / 2)
    s = physics_samples(post, np.array([0, 1]), np.random.default_rng(0))
    assert s.shape == (6, 4)
    np.testing.assert_allclose(np.exp(s[:, 2]), np.tile([10.0, 200.0], 3))
    np.testing.assert_allclose(np.exp(s[:, 3]), np.tile([5.0, 100.0], 3))
    assert physics_samples(post, np.array([0, 1]), np.random.default_rng(0), max_samples=4).shape == (4, 4)


def test_extended_model_states_and_simulation():
    """An extra_resonance calibration hands its sites on, and its simulation passes the housing mode."""
    shape = (1, 5, 3)
    sites = dict(width_um=np.full(shape, 800.0), depth_um=np.full(shape, 20.0), stage=np.ones(shape, int),
                 width_rate=np.ones((*shape, 2)), depth_rate=np.ones((*shape, 2)),
                 resonance_hz=np.full(shape, 3000.0), resonance_damping=np.full(shape, 0.02))
    states = posterior_states(_Posterior({"config_model": "extra_resonance"}, **sites), np.array([0, 2]))
    assert states["resonance_hz"].shape == (5, 2)
    assert "resonance_hz" not in posterior_states(_Posterior(**sites), np.array([0, 2]))
    rec = _record(n=2, m=2048)
    row = {k: v[0] for k, v in states.items()}
    kw = dict(location="outer", noise=(0.0, 0.0), rng=np.random.default_rng(0))
    base = simulate_states(rec, row, **kw)
    resonant = simulate_states(rec, row, variant=get_variant("extra_resonance"), **kw)
    freqs = np.fft.rfftfreq(2048, 1 / 25600.0)
    band = (freqs > 2700) & (freqs < 3300)

    def share(x):
        p = np.abs(np.fft.rfft(x[0, 0])) ** 2
        return p[band].sum() / p.sum()

    assert share(resonant) > 2 * share(base)


def test_a_dormant_onset_calibration_hands_on_its_states_and_simulates_dormant_rows_quieter():
    """dormant_onset's states (active, onset time) travel with the draws, and a row still dormant
    is simulated quieter than an active one of the same defect."""
    shape = (1, 4, 2)
    sites = dict(width_um=np.full(shape, 800.0), depth_um=np.full(shape, 20.0), stage=np.ones(shape, int),
                 width_rate=np.ones((*shape, 2)), depth_rate=np.ones((*shape, 2)),
                 active=np.array([0.0, 1.0])[None, None, :].repeat(4, axis=1), onset_time_min=np.full(shape, 5.0))
    states = posterior_states(_Posterior({"config_model": "dormant_onset"}, **sites), np.array([0, 1]))
    assert states["active"].shape == (4, 2) and states["onset_time_min"].shape == (4, 2)
    row = {k: v[0] for k, v in states.items()}
    x = simulate_states(_record(n=2, m=2048), row, location="outer", noise=(0.0, 0.0), rng=np.random.default_rng(0),
                        variant=get_variant("dormant_onset"))
    assert np.std(x[0]) < 0.5 * np.std(x[1])


def _band_fraction(x: np.ndarray, fs: float, lo: float, hi: float) -> float:
    power = np.abs(np.fft.rfft(x, axis=-1)) ** 2
    freqs = np.fft.rfftfreq(x.shape[-1], 1.0 / fs)
    return float(power[..., (freqs >= lo) & (freqs <= hi)].sum() / power.sum())


def test_the_simulated_inputs_of_a_learned_rig_calibration_ring_its_measured_modes():
    """A fit on a learned rig simulates its inputs as its calibration did: the healthy snapshots
    keep the record's 3 kHz mode (the paper's rig puts its energy elsewhere), and a larger defect
    rings the 6 kHz path the record's defect showed."""
    from probrul.inference.augment import draw_per_snapshot, simulate_calibrated
    from probrul.inference.calibrate import calibrate, calibration_inference_data
    from probrul.inference.criticism import criticism_calibration
    from tests.inference.test_linear_response import _record as rig_record

    record = rig_record()
    config = criticism_calibration(particles=8)
    idata = calibration_inference_data(calibrate(record, config, progress=False))
    positions = np.arange(idata.posterior.sizes["time_min"])
    states = draw_per_snapshot(posterior_states(idata, positions), np.random.default_rng(0))
    x = simulate_calibrated(record, idata, config, states, rng=np.random.default_rng(1))[:, 1]
    paper = simulate_states(record, states, location="outer", noise=(0.1, 0.1), rng=np.random.default_rng(1))[:, 1]
    measured = _band_fraction(record.v[:10], record.fs_hz, 2700.0, 3300.0)
    assert x.shape == (positions.size, record.v.shape[1])
    assert _band_fraction(x[:10], record.fs_hz, 2700.0, 3300.0) == pytest.approx(measured, rel=0.3)
    assert _band_fraction(paper[:10], record.fs_hz, 2700.0, 3300.0) < 0.3 * measured
    grown = {**states, "width_um": states["width_um"] * 30.0}  # a larger defect: its path identified late
    y = simulate_calibrated(record, idata, config, grown, rng=np.random.default_rng(1))[:, 1]
    assert _band_fraction(y, record.fs_hz, 5700.0, 6300.0) > 3 * _band_fraction(x, record.fs_hz, 5700.0, 6300.0)
