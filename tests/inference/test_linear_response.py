"""The linear defect response of criticism's calibrations (``response = "linear"``): the
reference spall's response scaled by the defect area, simulated once per ensemble member, and
monotone in the defect where the 5-DOF response is not."""

import numpy as np
import pytest
import torch
from scipy.signal import iirpeak, lfilter

from probrul.bearings import get_bearing
from probrul.config.calibration import CalibrationConfig
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError, SimulationError
from probrul.inference import calibrate as calibrate_module
from probrul.inference.calibrate import SimulatorLikelihood, select_snapshots
from probrul.inference.criticism import criticism_calibration
from probrul.inference.rig import REFERENCE_SPALL_UM, learn_rig
from probrul.models.likelihood import snapshot_summaries, summary_names

FS, N = 25600.0, 2560


def _record(n=30, seed=4):
    """Healthy noise through one 3 kHz mode; from snapshot 15 on, an impact train at 100 Hz rings
    a 6 kHz mode (so the record shows a defect path to identify)."""
    rng = np.random.default_rng(seed)
    b, a = iirpeak(3000.0, 10.0, fs=FS)
    x = 0.1 * rng.standard_normal((n, N)) + lfilter(b, a, rng.standard_normal((n, N)), axis=-1)
    impacts = np.zeros(N)
    impacts[::256] = 1.0
    b6, a6 = iirpeak(6000.0, 30.0, fs=FS)
    x[15:] += 30.0 * lfilter(b6, a6, impacts)
    return BearingRecord(dataset="simulated", bearing="Test_1", rpm=1800.0, load_n=4000.0, fs_hz=FS,
                         t_s=np.arange(n) * 60.0, h=x.copy(), v=x, geometry=get_bearing("femto"))


def _likelihood(record, model="base"):
    cfg = criticism_calibration(particles=4, model=model)
    idx = select_snapshots(record, cfg.cadence_s)
    rig = learn_rig(record, float(record.t_s[idx[cfg.baseline_snapshots - 1]]))
    sd = np.ones(len(summary_names(cfg.summary_set)))
    return SimulatorLikelihood(record, cfg, (0.1, 0.1), sd, rig=rig), cfg


def _state(area_um2, **sites):
    area = np.asarray(area_um2, dtype=float)
    depth = np.full(area.shape, 10.0)
    return {"width_um": torch.tensor(area / depth), "depth_um": torch.tensor(depth),
            "stage": torch.zeros(area.shape, dtype=torch.int64),
            **{k: torch.full(area.shape, v, dtype=torch.float64) for k, v in sites.items()}}


def test_criticism_uses_the_linear_response_on_a_learned_rig_only():
    assert criticism_calibration().response == "linear"
    assert criticism_calibration(rig="paper").response == "5dof"
    with pytest.raises(ConfigError, match='needs rig = "learned"'):
        CalibrationConfig(rig="paper", response="linear")
    with pytest.raises(ConfigError, match="response must be one of"):
        CalibrationConfig(rig="learned", response="hertz")


@pytest.mark.parametrize("model", ["base", "slip"])
def test_the_defect_response_scales_with_the_defect_area(model):
    """Background and response come from streams fixed by the snapshot, so x(a) - x(0) is the
    scaled response alone: linear in the area, zero at zero area."""
    lik, _ = _likelihood(_record(), model)
    ref = REFERENCE_SPALL_UM[0] * REFERENCE_SPALL_UM[1]
    sites = {"slip_ratio": 0.01} if model == "slip" else {}
    areas = np.array([0.5, 1.0, 3.0]) * ref
    x0, x1, x2 = (lik.simulate(_state(k * areas, **sites), t=12) for k in (0.0, 1.0, 2.0))
    assert np.abs(x1 - x0).max() > 0.01
    np.testing.assert_allclose(x2 - x0, 2 * (x1 - x0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose((x1 - x0)[2], 6 * (x1 - x0)[0], rtol=1e-9, atol=1e-12)


def test_a_larger_defect_is_louder_than_a_smaller_one(monkeypatch):
    """A crack 20 um to 8 mm wide, 13 um deep: the defect's part of the simulated signal only
    grows under the linear response, while the 5-DOF response rises and falls again (why the
    filter lost growing defects). The linear base model runs the 5-DOF model once in all."""
    record = _record()
    widths = np.array([20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0, 4000.0, 8000.0])

    def defect_rms(response):
        cfg = criticism_calibration(particles=4, response=response)
        idx = select_snapshots(record, cfg.cadence_s)
        rig = learn_rig(record, float(record.t_s[idx[cfg.baseline_snapshots - 1]]))
        lik = SimulatorLikelihood(record, cfg, (0.1, 0.1), np.ones(len(summary_names(cfg.summary_set))), rig=rig)
        state = lambda w: {"width_um": torch.tensor(w), "depth_um": torch.full(w.shape, 13.0, dtype=torch.float64),
                           "stage": torch.zeros(w.shape, dtype=torch.int64)}
        d = lik.simulate(state(widths), t=12) - lik.simulate(state(np.zeros_like(widths)), t=12)
        return np.sqrt(np.mean(d[:, :, 1] ** 2, axis=(1, 2)))

    assert np.any(np.diff(defect_rms("5dof")) < 0)
    calls = []
    original = calibrate_module.simulate_batch
    monkeypatch.setattr(calibrate_module, "simulate_batch", lambda *a, **k: calls.append(1) or original(*a, **k))
    assert np.all(np.diff(defect_rms("linear")) > 0)
    assert len(calls) == 2  # the defect-free reference, then the reference spall, once each


def test_a_slipping_variant_plays_the_one_reference_response_at_its_cage_speed(monkeypatch):
    """Under the linear response ``slip`` runs no 5-DOF per particle: the reference run, time
    scaled, puts the defect's lines at (1 - s) BPFO."""
    from probrul.bearings import fault_frequencies
    from probrul.signal import envelope_spectrum

    record = _record()
    calls = []
    original = calibrate_module.simulate_batch
    monkeypatch.setattr(calibrate_module, "simulate_batch", lambda *a, **k: calls.append(1) or original(*a, **k))
    lik, _ = _likelihood(record, "slip")
    ref = REFERENCE_SPALL_UM[0] * REFERENCE_SPALL_UM[1]
    slips = np.array([0.0, 0.04])
    state = lambda area: {**_state(area), "slip_ratio": torch.tensor(slips)}
    x, x0 = lik.simulate(state(np.full(2, 50.0 * ref)), t=12), lik.simulate(state(np.zeros(2)), t=12)
    assert len(calls) == 2
    bpfo = fault_frequencies(record.geometry, record.rpm).bpfo
    freqs, env = envelope_spectrum((x - x0)[:, 0, 1], record.fs_hz, band_hz=(2000.0, 10000.0), pad_to=8 * x.shape[-1])
    near = (freqs > 0.9 * bpfo) & (freqs < 1.05 * bpfo)
    peaks = freqs[near][np.argmax(env[:, near], axis=1)]
    assert peaks[0] == pytest.approx(bpfo, rel=0.01)
    assert peaks[1] == pytest.approx(0.96 * bpfo, rel=0.01)


def test_time_scaled_plays_each_row_at_its_speed():
    from probrul.models.extensions import time_scaled

    t = np.arange(2000) / 1000.0
    x = np.stack([np.sin(2 * np.pi * 10 * t)] * 2)[:, None, :]
    y = time_scaled(x, np.array([1.0, 0.95]))
    np.testing.assert_allclose(y[0], x[0])
    np.testing.assert_allclose(y[1, 0, :1500], np.sin(2 * np.pi * 9.5 * t[:1500]), atol=1e-3)


def test_time_scaled_keeps_the_power_where_a_rig_rings():
    """White noise played 1 % slower keeps its power band by band up to 0.4 fs (a linear
    interpolation kept 74 % at 5 kHz and 50 % at 8 kHz, at 25.6 kHz), and a tone at 0.31 fs
    comes back at the scaled frequency within 1e-4."""
    from probrul.models.extensions import time_scaled

    x = np.random.default_rng(5).standard_normal((40, 1, N))
    y = time_scaled(x, np.full(40, 0.99))
    freqs = np.fft.rfftfreq(N, 1 / FS)
    px, py = (np.abs(np.fft.rfft(z[:, 0], axis=-1)) ** 2 for z in (x, y))
    edges = np.arange(0.0, 0.4 * FS + 1, 800.0)
    ratio = np.array([py[:, m].sum() / px[:, m].sum() for m in ((freqs >= lo) & (freqs < hi) for lo, hi in zip(edges[:-1], edges[1:]))])
    assert np.all(np.abs(ratio - 1) < 0.05), ratio.round(3)
    t = np.arange(N) / FS
    tone = time_scaled(np.sin(2 * np.pi * 8000.0 * t)[None, None], np.array([0.99]))[0, 0]
    np.testing.assert_allclose(tone[16:-40], np.sin(2 * np.pi * 8000.0 * 0.99 * t)[16:-40], atol=1e-4)


def test_a_slipping_variant_is_simulated_through_a_path_identified_at_the_records_slip(monkeypatch):
    """The slip the record's lines show is the slip of the excitation the path is identified
    against (``path_for_race``); the base model's path stays the kinematic one, and a rig that
    already carries that slip (a calibration's, rebuilt) is not identified again."""
    monkeypatch.setattr(calibrate_module, "located_slip", lambda record: 0.012)
    record = _record()
    base, _ = _likelihood(record)
    slip, _ = _likelihood(record, "slip")
    assert base.rig.path.defect_taps is not None and base.rig.path.defect_slip_ratio == 0.0
    assert slip.rig.path.defect_slip_ratio == 0.012
    assert not np.allclose(slip.rig.path.defect_taps, base.rig.path.defect_taps)
    calls = []
    original = calibrate_module.path_for_race
    monkeypatch.setattr(calibrate_module, "path_for_race", lambda *a, **k: calls.append(1) or original(*a, **k))
    cfg = criticism_calibration(particles=4, model="slip")
    again = SimulatorLikelihood(record, cfg, (0.1, 0.1), np.ones(len(summary_names(cfg.summary_set))), rig=slip.rig)
    assert not calls and again.rig.path is slip.rig.path


def test_time_scaled_from_fewer_rows_plays_the_tiled_rows():
    from probrul.models.extensions import time_scaled

    x = np.random.default_rng(3).standard_normal((2, 2, 300))
    factor = np.array([1.0, 0.97, 1.02, 0.99, 1.01, 0.98])
    np.testing.assert_array_equal(time_scaled(x, factor), time_scaled(np.tile(x, (3, 1, 1)), factor))
    with pytest.raises(SimulationError, match="multiple of the rows"):
        time_scaled(x, factor[:5])
