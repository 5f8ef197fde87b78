"""Model extensions: slip in the kernel, the housing mode filter, effect syntax, extended damage model."""

import math

import numpy as np
import pytest
import torch

from probrul.bearings import fault_frequencies, get_bearing
from probrul.errors import ConfigError, SimulationError
from probrul.models.dynamics import simulate_batch
from probrul.models.extensions import (
    EFFECTS,
    EXTENSIONS,
    VARIANTS,
    Effect,
    ExtendedDamageModel,
    base_excited_response,
    get_variant,
    parse_effects,
)
from probrul.models.likelihood import snapshot_summaries, summary_names
from probrul.pipeline.simulate import simulate_life
from probrul.signal import envelope_spectrum, peak_frequency

GEOM = get_bearing("femto")
SPALL = dict(rpm=1800.0, load_n=4000.0, location="outer", stage="spall", width_m=6e-4, depth_m=2e-5)
FS = 25600.0


def test_unit_cage_factor_is_the_base_kernel():
    base = simulate_batch(GEOM, n_samples=512, **SPALL)
    same = simulate_batch(GEOM, n_samples=512, cage_speed_factor=np.ones(1), **SPALL)
    np.testing.assert_array_equal(base, same)


def test_per_particle_factors_match_single_runs():
    factors = np.array([0.93, 0.97, 1.0])
    batch = simulate_batch(GEOM, n_samples=512, cage_speed_factor=factors, **{**SPALL, "width_m": np.full(3, 6e-4)})
    for i, f in enumerate(factors):
        one = simulate_batch(GEOM, n_samples=512, cage_speed_factor=f, **SPALL)[0]
        np.testing.assert_allclose(batch[i], one, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("slip", [0.0, 0.03, 0.07])
def test_slip_lowers_the_bpfo_order_by_one_minus_s(slip):
    x = simulate_batch(GEOM, cage_speed_factor=1.0 - slip, **SPALL)[0]
    s = snapshot_summaries(x[0], x[1], fs_hz=FS, rpm=1800.0, geometry=GEOM, summary_set="criticism")
    order = s[summary_names("criticism").index("env_order_bpfo_v")]
    bpfo_order = fault_frequencies(GEOM, 1800.0).bpfo / 30.0
    assert order == pytest.approx((1 - slip) * bpfo_order, rel=2e-3)


def test_bad_cage_factor():
    with pytest.raises(SimulationError, match="cage_speed_factor"):
        simulate_batch(GEOM, n_samples=64, cage_speed_factor=0.0, **SPALL)


def _gain(y, f0):
    freqs = np.fft.rfftfreq(y.shape[-1], 1 / FS)
    return freqs, np.abs(np.fft.rfft(y)) / np.abs(np.fft.rfft(f0))


def test_housing_mode_transmissibility():
    impulse = np.zeros((1, 1, 8192))
    impulse[..., 0] = 1.0
    f_n, zeta = 3000.0, 0.02
    y = base_excited_response(impulse, f_n, zeta, FS)[0, 0]
    freqs, gain = _gain(y, impulse[0, 0])
    assert gain[np.argmin(abs(freqs - 100))] == pytest.approx(1.0, abs=0.01)  # unity far below f_n
    peak = freqs[np.argmax(gain)]
    assert peak == pytest.approx(f_n, rel=0.01)  # prewarped: the peak stays at f_n
    assert gain.max() == pytest.approx(math.sqrt(1 + (2 * zeta) ** 2) / (2 * zeta), rel=0.05)
    assert gain[np.argmin(abs(freqs - 10000))] < 0.2  # roll-off above


def test_housing_mode_rows_have_their_own_frequency():
    x = np.random.default_rng(0).standard_normal((2, 2, 4096))
    y = base_excited_response(x, np.array([2000.0, 6000.0]), np.array([0.02, 0.02]), FS)
    for row, f_n in zip(y, (2000.0, 6000.0)):
        freqs = np.fft.rfftfreq(4096, 1 / FS)
        spec = np.abs(np.fft.rfft(row[1])) ** 2
        smooth = np.convolve(spec, np.ones(31) / 31, mode="same")
        assert freqs[np.argmax(smooth)] == pytest.approx(f_n, rel=0.05)
    with pytest.raises(SimulationError, match="damping"):
        base_excited_response(x, 2000.0, 0.0, FS)


@pytest.mark.parametrize(
    "items,sites",
    [
        (["slip=0.03"], {"slip_ratio": 0.03}),
        (["slip=0.03,0.004"], {"slip_ratio": 0.03}),
        (["inner_race=1"], {}),
        (["ball=1"], {}),
        (["extra_resonance=4500,0.02"], {"resonance_hz": 4500.0, "resonance_damping": 0.02}),
        (["growth_change=20,3", "slip=0.01"], {"change_time_min": 20.0, "growth_factor": 3.0, "slip_ratio": 0.01}),
    ],
    ids=["slip", "slip-jitter", "inner", "ball", "resonance", "two"],
)
def test_effect_syntax(items, sites):
    spec = parse_effects(items)
    assert spec.fixed == sites
    assert {e.name for e in spec.effects} == {i.split("=")[0] for i in items}


def test_ball_effect_syntax():
    assert parse_effects(["ball=1"]).variant.location == "ball"
    assert parse_effects(["ball=0"]).effects == ()
    with pytest.raises(ConfigError, match="two places"):
        parse_effects(["inner_race=1", "ball=1"])


@pytest.mark.parametrize(
    "item,match",
    [
        ("slip", "NAME=VALUE"),
        ("wobble=1", "NAME=VALUE"),
        ("slip=abc", "numbers"),
        ("slip=0.7", "slip ratio"),
        ("inner_race=2", "inner_race takes 1"),
        ("ball=0.5", "ball takes 1"),
        ("extra_resonance=4500", "takes 2"),
        ("extra_resonance=50,0.02", "F >= 100"),
        ("growth_change=20,-1", "K > 0"),
        ("dormant_onset=-3", "onset time"),
        ("shaft_modulation=0.1", "takes 2"),
    ],
    ids=["no-value", "unknown", "text", "slip-range", "flag", "ball-flag", "arity", "f-range", "k-range", "onset",
         "shaft-arity"],
)
def test_bad_effect(item, match):
    with pytest.raises(ConfigError, match=match):
        parse_effects([item])


def test_registry():
    assert set(EXTENSIONS) == {"slip", "inner_race", "ball", "extra_resonance", "growth_change", "dormant_onset",
                               "shaft_modulation"}
    assert set(EFFECTS) == set(EXTENSIONS)
    assert get_variant("inner_race").location == "inner"
    assert get_variant("ball").location == "ball" and get_variant("slip+ball").location == "ball"
    with pytest.raises(ConfigError, match="two races"):
        get_variant("inner_race+ball")
    assert VARIANTS["base"].effects == ()
    with pytest.raises(ConfigError, match="unknown model"):
        get_variant("wobble")


def test_extended_model_samples_its_sites():
    model = ExtendedDamageModel("extra_resonance", [0.0, 1.0, 2.0])
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        state = model.init_particles(64)
        later = model.transition(state, 1.0, 1)
    f = state["resonance_hz"]
    assert f.shape == (64,) and bool(((f >= 1000) & (f <= 12000)).all())
    assert torch.equal(later["resonance_hz"], f)  # static without a site walk
    with pytest.raises(ConfigError, match="unknown prior site"):
        ExtendedDamageModel("slip", [0.0, 1.0], {"resonance_hz": {"dist": "Uniform", "low": 1.0, "high": 2.0}})
    narrow = ExtendedDamageModel("slip", [0.0, 1.0], {"slip_ratio": {"dist": "Uniform", "low": 0.01, "high": 0.02}})
    assert float(narrow.priors["slip_ratio"].high) == 0.02


def test_site_walk_stays_inside_the_prior():
    """A filter's walk (here huge) must not carry a damping ratio past its prior's top: the
    simulator has no meaning for zeta >= 1 (a real-data diagnose once died of it)."""
    model = ExtendedDamageModel("extra_resonance", [0.0, 1.0], site_walk=5.0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        later = model.transition(model.init_particles(256), 1.0, 1)
    zeta, f = later["resonance_damping"], later["resonance_hz"]
    assert bool(((zeta >= 0.01 - 1e-12) & (zeta <= 0.1 + 1e-12)).all()) and float(zeta.max()) == pytest.approx(0.1)
    assert bool(((f >= 1000 - 1e-9) & (f <= 12000 + 1e-9)).all())


def test_a_held_site_does_not_walk():
    """``held``: a walked site a prior placed outside the filter holds (criticism's located slip)
    keeps its values under any walk."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        for held, moved in (((), True), (("slip_ratio",), False)):
            model = ExtendedDamageModel("slip", [0.0, 1.0], site_walk=0.5, held=held)
            state = model.init_particles(64)
            later = model.transition(state, 1.0, 1)
            assert bool((later["slip_ratio"] != state["slip_ratio"]).any()) == moved, held


LIFE = dict(minutes=20, fixed={"initial_width_um": 150.0, "initial_depth_um": 13.0, "width_rate": [20.0, 20.0],
                               "depth_rate": [15.0, 15.0]}, seed=4)


def test_growth_change_truth_multiplies_the_rate_from_tau():
    plain = simulate_life(**LIFE)
    changed = simulate_life(**LIFE, effects=["growth_change=10,3"])
    w0, w1 = np.log(plain.meta["truth"]["width_um"]), np.log(changed.meta["truth"]["width_um"])
    np.testing.assert_allclose(w0[:11], w1[:11])  # the step starting at minute 10 is the first to change
    ratio = np.diff(w1[11:]).mean() / np.diff(w0[11:]).mean()
    assert ratio == pytest.approx(3.0, rel=0.1)
    assert changed.meta["truth"]["effects"] == {"names": ["growth_change"], "change_time_min": 10.0, "growth_factor": 3.0}


def test_effects_reach_the_simulated_signal():
    plain = simulate_life(**LIFE)
    inner = simulate_life(**LIFE, effects=["inner_race=1"])
    assert inner.meta["defect"]["location"] == "inner"
    names = summary_names("criticism_checks")

    def summaries(rec):
        return snapshot_summaries(rec.h[-1].astype(float), rec.v[-1].astype(float), fs_hz=FS, rpm=rec.rpm,
                                  geometry=rec.geometry, summary_set="criticism_checks")

    base, slipped = summaries(plain), summaries(simulate_life(**LIFE, effects=["slip=0.05"]))
    k = names.index("env_order_bpfo_v")
    bpfo_order = fault_frequencies(GEOM, plain.rpm).bpfo / (plain.rpm / 60)
    assert base[k] == pytest.approx(bpfo_order, rel=3e-3)
    assert slipped[k] == pytest.approx(0.95 * bpfo_order, rel=3e-3)
    res = summaries(simulate_life(**LIFE, effects=["extra_resonance=3000,0.02"]))
    band = names.index("bandlog_3_v")  # 2.4-3.2 kHz
    assert res[band] > base[band] + 1.0
    # the same noise stream: without effects the records are identical
    np.testing.assert_array_equal(simulate_life(**LIFE, effects=[]).v, plain.v)


def test_ball_effect_puts_the_envelope_line_at_twice_bsf():
    """``probrul simulate --life --effect ball=1``: the life's envelope (mean over its snapshots)
    has its line at 2 x BSF, where the plain (outer-race) life has none."""
    life = dict(minutes=3, fixed={"initial_width_um": 600.0, "initial_depth_um": 20.0, "width_rate": [20.0, 20.0],
                                  "depth_rate": [15.0, 15.0]}, seed=4, noise_g=0.1, n_samples=8192, progress=False)
    ball = simulate_life(**life, effects=["ball=1"])
    assert ball.meta["defect"]["location"] == "ball"
    assert ball.meta["truth"]["effects"]["names"] == ["ball"]
    line = 2 * fault_frequencies(GEOM, ball.rpm).bsf

    def envelope(rec):
        freqs, spec = envelope_spectrum(rec.v.astype(float), FS, pad_to=2**16)
        spec = spec.mean(axis=0)
        return freqs, spec, spec[np.argmin(abs(freqs - line))] / np.median(spec[(freqs > 5) & (freqs < 1000)])

    freqs, spec, snr = envelope(ball)
    assert peak_frequency(freqs, spec, line, rel_window=0.03) == pytest.approx(line, rel=0.005)
    assert snr > 10
    assert envelope(simulate_life(**life))[2] < 3


def test_robust_sd_ignores_trend_and_outliers():
    from probrul.models.likelihood import robust_summary_sd

    rng = np.random.default_rng(0)
    t = np.arange(12.0)[:, None]
    base = 0.05 * t + 0.02 * rng.standard_normal((12, 3))  # a growing defect plus 0.02 noise
    base[5, 2] += 3.0  # one impulsive snapshot
    sd = robust_summary_sd(base, 0.0)
    assert np.all(sd < 0.05) and np.all(sd > 0.005)
    assert np.std(base[:, 0], ddof=1) > 0.1  # the plain std is inflated by the trend
    np.testing.assert_array_equal(robust_summary_sd(base, 0.2), 0.2)
    with pytest.raises(ConfigError, match="baseline"):
        robust_summary_sd(base[:1], 0.1)


def test_floors_are_in_each_summary_unit():
    from probrul.models.likelihood import ORDER_FLOOR_SCALE, summary_floors

    names = summary_names("criticism")
    floors = summary_floors(names, 0.2)
    assert floors[names.index("env_order_bpfo_v")] == pytest.approx(0.2 * ORDER_FLOOR_SCALE)
    assert floors[names.index("log_rms_v")] == 0.2


def test_pooled_model_variance():
    from probrul.models.likelihood import SummaryNoise, gaussian_log_likelihood, predictive_moments

    sim = np.zeros((2, 2, 1))
    sim[0, :, 0] = [0.0, 0.0]  # members agree: own variance 0
    sim[1, :, 0] = [-1.0, 1.0]  # members disagree: variance 2
    noise = SummaryNoise(sd=np.array([0.1]))
    _, var = predictive_moments(sim, noise)
    _, pooled = predictive_moments(sim, noise, pooled=True)
    np.testing.assert_allclose(var[:, 0], [0.01, 2.01])
    np.testing.assert_allclose(pooled[:, 0], [1.01, 1.01])
    ll = gaussian_log_likelihood(sim, np.array([0.0]), noise, pooled=True)
    assert ll[0] == pytest.approx(ll[1])  # same mean, same pooled variance


def test_dormant_defect_is_silent_until_its_onset_then_grows():
    from probrul.signal import rms

    fixed = {"initial_width_um": 150.0, "initial_depth_um": 10.0, "width_rate": [20.0, 100.0], "depth_rate": [10.0, 60.0]}
    life = simulate_life(minutes=40, cadence_s=120, n_samples=1280, seed=1, effects=["dormant_onset=20"],
                         fixed=fixed, progress=False)
    level = rms(life.v)
    t = life.t_s / 60
    assert np.all(np.abs(level[t < 20] / 0.4 - 1) < 0.05)  # white noise of 0.4 g alone
    assert level[-1] > 1.5 * level[t < 20].mean()
    assert life.meta["truth"]["effects"]["onset_time_min"] == 20


def test_shaft_lines_appear_at_1x_and_2x():
    from probrul.models.rig import shaft_lines

    life = simulate_life(minutes=4, cadence_s=120, n_samples=2560, seed=2, effects=["shaft_modulation=0.5,0.2"],
                         noise_g=0.05, progress=False)
    assert shaft_lines(life.v, life.fs_hz, life.rpm) == pytest.approx([0.5, 0.2], rel=0.1)
    halved = simulate_life(minutes=4, cadence_s=120, n_samples=2560, seed=2, effects=["shaft_modulation=0.2,0.1,0.5"],
                           noise_g=0.05, progress=False)
    assert shaft_lines(halved.h, halved.fs_hz, halved.rpm) == pytest.approx([0.1, 0.05], rel=0.15)
    # growing at 0.1 per minute: e^0.6 = 1.8x over the six minutes from the first snapshot to the last
    growing = simulate_life(minutes=6, cadence_s=120, n_samples=2560, seed=2, effects=["shaft_modulation=0.2,0.1,1,0.1"],
                            noise_g=0.05, progress=False)
    first, last = (shaft_lines(growing.v[[k]], growing.fs_hz, growing.rpm) for k in (0, -1))
    assert first == pytest.approx([0.2, 0.1], rel=0.1)
    assert last / first == pytest.approx(np.exp(0.1 * (growing.t_s[-1] - growing.t_s[0]) / 60), rel=0.1)
    with pytest.raises(ConfigError, match="joins distinct"):
        get_variant("slip+slip")
    with pytest.raises(ConfigError, match="not 'base'"):
        get_variant("slip+base")


def test_shaft_lines_are_added_at_the_sensors_after_a_learned_path_with_their_own_horizontal_share():
    """A learned rig's path is identified from the impacts' ringing above the shaft harmonics,
    so the 1x and 2x lines join what the sensors read, not the path's input."""
    from types import SimpleNamespace

    from probrul.models.extensions import LearnedPath, ShaftModulation

    seen = get_variant("slip+shaft_modulation").on_rig(SimpleNamespace(defect_taps=None))
    assert [type(e) for e in seen.effects][-2:] == [LearnedPath, ShaftModulation]
    state = {"shaft_1x_g": np.array([0.5, 0.1]), "shaft_2x_g": np.array([0.0, 0.2]), "shaft_gain_h": np.array([3.0, 0.5])}
    y = ShaftModulation().postprocess(np.zeros((2, 2, 2560)), state, 25600.0, rpm=1800.0)
    np.testing.assert_allclose(y[:, 0], np.array([3.0, 0.5])[:, None] * y[:, 1])
    np.testing.assert_allclose(np.sqrt(2) * y[0, 1].std(), 0.5, rtol=0.02)  # a 0.5 g sine at the vertical sensor


class _Squared(Effect):
    """An inside effect that does not commute with a path (it squares the waveform)."""

    name = "squared"

    def postprocess(self, x, state, fs_hz, rpm=None):
        return x * x


@pytest.mark.parametrize("name", ["base", "dormant_onset", "extra_resonance", "shaft_modulation", "inner_race", "squared"])
def test_a_response_through_the_learned_path_once_equals_every_row_through_it(name):
    """The linear response's rows are gains on T responses; a path and the effects that commute
    with it carry the T responses once. The numbers are those of every row through the chain."""
    from types import SimpleNamespace

    from probrul.models.extensions import ModelVariant

    rng = np.random.default_rng(3)
    taps = rng.standard_normal((2, 301)) * np.exp(-np.arange(301) / 40.0)
    rig = SimpleNamespace(defect_taps=taps)
    if name == "squared":
        variant = ModelVariant("squared", (_Squared(),)).on_rig(rig)
    else:
        variant = get_variant(name).on_rig(rig)
    T, N, n = 2, 6, 1024
    response = rng.standard_normal((T, 2, n))
    gain = rng.uniform(0.1, 3.0, N * T)
    state = {
        "resonance_hz": rng.uniform(2000, 9000, N * T), "resonance_damping": rng.uniform(0.02, 0.08, N * T),
        "shaft_1x_g": rng.uniform(0, 1, N * T), "shaft_2x_g": rng.uniform(0, 1, N * T),
        "shaft_gain_h": rng.uniform(0.2, 5, N * T), "active": (rng.uniform(size=N * T) > 0.5).astype(float),
    }
    got = variant.simulate(GEOM, state, location="outer", rng=np.random.default_rng(0), fs_hz=FS, gain=gain,
                           response=response, rpm=1800.0)
    rows = np.tile(response, (N, 1, 1)) * gain[:, None, None]
    want = variant.postprocess(rows, state, FS, 1800.0)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
