"""DamageStateModel (eq. 14): priors, growth, the crack -> spall switch rule, reproducibility."""

import numpy as np
import pyro
import pyro.distributions as dist
import pytest
import torch

from probrul.errors import ConfigError
from probrul.models.damage import (
    CRACK,
    SPALL,
    DamageStateModel,
    crack_to_spall_width_um,
)

TIMES = np.arange(0.0, 300.0, 10.0)  # 30 snapshots, 10 min apart

# Fast cracks on shallow defects: every trajectory switches to spall within TIMES.
SWITCHING = {
    "initial_width_um": {"dist": "Uniform", "low": 20.0, "high": 40.0},
    "width_rate": {"dist": "LogUniform", "low": [30.0, 100.0], "high": [60.0, 200.0]},
    "depth_rate": {"dist": "LogUniform", "low": [5.0, 5.0], "high": [8.0, 8.0]},
}


def test_default_priors_follow_section_iv_b():
    priors = DamageStateModel().priors
    assert (float(priors["initial_width_um"].low), float(priors["initial_width_um"].high)) == (0.0, 200.0)
    assert (float(priors["initial_depth_um"].low), float(priors["initial_depth_um"].high)) == (1.3, 13.0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        for site in ("width_rate", "depth_rate"):
            rates = priors[site].sample((5000,))
            crack, spall = rates[:, CRACK], rates[:, SPALL]
            assert 5.0 <= crack.min() and crack.max() <= 60.0
            assert 25.0 <= spall.min() and spall.max() <= 600.0
            # LogUniform: the log-median is the mid-point of the log range
            assert abs(float(crack.log().median()) - 0.5 * np.log(5 * 60)) < 0.05


def test_prior_override_in_one_line():
    prior = dist.LogNormal(3.0, 0.5)
    model = DamageStateModel(priors={"width_rate": prior})
    used = model.priors["width_rate"]  # the same prior, in float64 (dtype policy, issue 17)
    assert isinstance(used, dist.LogNormal) and used.loc.dtype == torch.float64
    assert (float(used.loc), float(used.scale)) == (3.0, 0.5)
    assert prior.loc.dtype == torch.float32  # the caller's object is left as it was
    traj = model.sample_trajectory(TIMES, seed=0)
    assert traj["width_rate"].shape == (2,)


def test_prior_override_from_toml_table():
    table = {
        "width_rate": {"dist": "LogNormal", "loc": 3.0, "scale": 0.5},
        "initial_depth_um": {"dist": "Uniform", "low": 2.0, "high": 5.0},
        "depth_rate": {"dist": "Gamma", "concentration": [2.0, 4.0], "rate": [0.1, 0.02]},
    }
    model = DamageStateModel(priors=table)
    depths = [model.sample_trajectory(TIMES[:1], seed=s)["depth_um"][0] for s in range(50)]
    assert 2.0 <= min(depths) and max(depths) <= 5.0
    assert model.priors["depth_rate"].batch_shape == (2,)


@pytest.mark.parametrize(
    "priors, match",
    [
        ({"width_rat": dist.LogNormal(3.0, 0.5)}, r"unknown prior site 'width_rat'; valid sites are: initial_width_um, initial_depth_um, width_rate, depth_rate"),
        ({"width_rate": {"dist": "Cauchy", "loc": 1.0, "scale": 1.0}}, r"unknown distribution 'Cauchy'; choose one of Uniform, LogUniform"),
        ({"width_rate": {"loc": 1.0, "scale": 1.0}}, r"unknown distribution None"),
        ({"width_rate": {"dist": "LogNormal", "loc": 3.0, "scale": -0.5}}, r"LogNormal scale must be > 0, was -0.5"),
        ({"width_rate": {"dist": "LogNormal", "loc": 3.0}}, r"takes parameters loc, scale; missing scale"),
        ({"width_rate": {"dist": "LogNormal", "loc": 3.0, "scale": 1.0, "sigma": 1.0}}, r"unknown sigma"),
        ({"initial_width_um": {"dist": "Uniform", "low": 200.0, "high": 0.0}}, r"needs low < high"),
        ({"width_rate": {"dist": "LogUniform", "low": 0.0, "high": 60.0}}, r"LogUniform needs low > 0"),
        ({"width_rate": {"dist": "LogNormal", "loc": "three", "scale": 1.0}}, r"loc must be a number"),
        ({"width_rate": {"dist": "LogNormal", "loc": float("nan"), "scale": 1.0}}, r"loc must be finite"),
        ({"width_rate": {"dist": "Normal", "loc": 30.0, "scale": 10.0}}, r"'width_rate' is a physical size or rate and must be >= 0"),
        ({"initial_width_um": {"dist": "Uniform", "low": -10.0, "high": 10.0}}, r"must be >= 0"),
        ({"width_rate": dist.LogNormal(torch.zeros(3), 1.0)}, r"batch shape \(3,\).*one value per stage"),
        ({"initial_depth_um": dist.LogNormal(torch.zeros(2), 1.0)}, r"batch shape \(2,\).*must be scalar$"),
        ({"width_rate": torch.distributions.LogNormal(3.0, 0.5)}, r"use pyro.distributions, not torch.distributions"),
        ({"width_rate": 30.0}, r"must be a pyro.distributions object or a spec dict"),
    ],
    ids=["unknown-site", "unknown-dist", "no-dist-key", "negative-scale", "missing-param",
         "extra-param", "low-above-high", "loguniform-zero", "not-a-number", "nan",
         "real-support", "negative-bound", "rate-shape", "state-shape", "torch-dist", "number"],
)
def test_bad_priors_raise_config_error(priors, match):
    with pytest.raises(ConfigError, match=match):
        DamageStateModel(priors=priors)


@pytest.mark.parametrize("name", ["noise_scale", "reference_um", "ball_diameter_um"])
@pytest.mark.parametrize("value", [0.0, -1.0, float("inf")], ids=["zero", "negative", "inf"])
def test_bad_model_arguments_raise(name, value):
    with pytest.raises(ConfigError, match=f"'{name}' must be a positive number"):
        DamageStateModel(**{name: value})


@pytest.mark.parametrize("times", [[], [0.0, 10.0, 10.0], [[0.0, 1.0]], [0.0, float("nan")]],
                         ids=["empty", "repeated", "2d", "nan"])
def test_bad_times_raise(times):
    with pytest.raises(ConfigError, match="times_min"):
        DamageStateModel().sample_trajectory(times, seed=0)


def test_transition_rejects_non_positive_dt():
    model = DamageStateModel()
    state = model.init_particles(4)
    with pytest.raises(ConfigError, match="'dt_min' must be a positive number of minutes, was 0.0"):
        model.transition(state, 0.0, 1)


@pytest.mark.parametrize("seed", range(10))
def test_trajectory_is_positive_and_increasing(seed):
    traj = DamageStateModel().sample_trajectory(TIMES, seed=seed)
    for name in ("width_um", "depth_um"):
        assert traj[name].shape == TIMES.shape
        assert (traj[name] > 0).all()
        assert (np.diff(traj[name]) > 0).all()
    np.testing.assert_array_equal(traj["times_min"], TIMES)


def test_switch_width_inverts_eq_12():
    d = 3500.0
    depth = torch.tensor([1.3, 13.0, 100.0, 1000.0], dtype=torch.float64)
    width = crack_to_spall_width_um(depth, d)
    h_max = d / 2 - torch.sqrt((d / 2) ** 2 - (width / 2) ** 2)  # eq. 12
    torch.testing.assert_close(h_max, depth)
    # a defect deeper than the ball's radius is reached once it is as wide as the ball
    assert float(crack_to_spall_width_um(torch.tensor(3000.0), d)) == d


@pytest.mark.parametrize("seed", range(10))
def test_stage_switch_obeys_the_rule(seed):
    model = DamageStateModel(priors=SWITCHING)
    traj = model.sample_trajectory(TIMES, seed=seed)
    reached = traj["width_um"] >= crack_to_spall_width_um(
        torch.from_numpy(traj["depth_um"]), model.ball_diameter_um
    ).numpy()
    # spall from the first snapshot at which the ball reaches the bottom, and for good
    np.testing.assert_array_equal(traj["stage"], np.maximum.accumulate(reached).astype(np.int64))
    assert traj["stage"][0] == CRACK and traj["stage"][-1] == SPALL  # the test is not vacuous


def test_rate_follows_the_stage():
    model = DamageStateModel(priors=SWITCHING, noise_scale=1e-9)
    traj = model.sample_trajectory(TIMES, seed=3)
    dt = np.diff(TIMES)
    for name, site in (("width_um", "width_rate"), ("depth_um", "depth_rate")):
        relative = np.diff(traj[name]) / traj[name][:-1] / dt  # C of eq. 14, 1/min
        expected = traj[site][traj["stage"][:-1]] / model.reference_um  # stage at t-1
        np.testing.assert_allclose(relative, expected, rtol=1e-6)


def test_particle_starts_as_spall_when_already_wide():
    model = DamageStateModel(priors={
        "initial_width_um": {"dist": "Uniform", "low": 190.0, "high": 200.0},
        "initial_depth_um": {"dist": "Uniform", "low": 1.3, "high": 1.4},
    })
    assert model.sample_trajectory(TIMES[:1], seed=0)["stage"][0] == SPALL  # L_switch(1.4) = 140 um


def test_same_seed_same_trajectory_and_global_rng_untouched():
    model = DamageStateModel()
    torch.manual_seed(123)
    expected_next = torch.rand(3)
    torch.manual_seed(123)
    a = model.sample_trajectory(TIMES, seed=7)
    assert torch.equal(torch.rand(3), expected_next)
    b = model.sample_trajectory(TIMES, seed=7)
    c = model.sample_trajectory(TIMES, seed=8)
    for name in a:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["width_um"], c["width_um"])


def test_pyro_trace_has_physical_sites():
    trace = pyro.poutine.trace(DamageStateModel().model).get_trace(TIMES[:4])
    sampled = {n for n, s in trace.nodes.items() if s["type"] == "sample" and not s["is_observed"]}
    assert sampled == {"width_rate", "depth_rate", "initial_width_um", "initial_depth_um"} | {
        f"{q}_noise_{t}" for q in ("width", "depth") for t in (1, 2, 3)
    }
    assert {"width_um_3", "depth_um_3", "stage_3"} <= set(trace.nodes)
    assert torch.isfinite(trace.log_prob_sum())


def test_vectorised_over_particles():
    model = DamageStateModel()
    torch.manual_seed(0)
    state = model.init_particles(100)
    shapes = {k: tuple(v.shape) for k, v in state.items()}
    assert shapes == {"width_um": (100,), "depth_um": (100,), "stage": (100,),
                      "width_rate": (100, 2), "depth_rate": (100, 2)}
    new = model.transition(state, 10.0, 1)
    assert {k: tuple(v.shape) for k, v in new.items()} == shapes
    assert (new["width_um"] > state["width_um"]).all()
    assert torch.equal(new["width_rate"], state["width_rate"])
    assert (new["stage"] >= state["stage"]).all()


def test_rate_walk_moves_rates_only_when_asked():
    still = DamageStateModel()
    state0 = still.init_particles(8)
    assert torch.equal(still.transition(state0, 10.0, 1)["width_rate"], state0["width_rate"])
    walking = DamageStateModel(rate_walk=0.05)
    state = walking.init_particles(64)
    moved = walking.transition(state, 10.0, 1)
    ratio = np.log((moved["width_rate"] / state["width_rate"]).numpy())
    assert ratio.std() == pytest.approx(0.05 * np.sqrt(10.0), rel=0.3)
    with pytest.raises(ConfigError, match="rate_walk"):
        DamageStateModel(rate_walk=-1.0)


def test_jumps_add_to_width_and_depth_together():
    torch.manual_seed(0)
    model = DamageStateModel(jump_rate=0.5)
    state = model.init_particles(2000)
    moved = model.transition(state, 1.0, 1)
    no_jump = DamageStateModel().transition(state, 1.0, 1)
    dw = (moved["width_um"] - no_jump["width_um"]).numpy()
    dd = (moved["depth_um"] - no_jump["depth_um"]).numpy()
    jumped = dw > 40.0  # jumps add at least 50 um; eq. 14's noise moves a few um
    assert jumped.mean() == pytest.approx(1 - np.exp(-0.5), abs=0.05)
    assert np.all(dd[jumped] > 0.9) and np.all(dw[jumped] < 2100)
    with pytest.raises(ConfigError, match="jump_rate"):
        DamageStateModel(jump_rate=-0.1)


def test_without_the_stage_switch_a_defect_stays_a_crack():
    model = DamageStateModel(priors=SWITCHING, noise_scale=1e-9, stage_switch=False)
    traj = model.sample_trajectory(TIMES, seed=3)
    assert (traj["stage"] == CRACK).all()
    switching = DamageStateModel(priors=SWITCHING).sample_trajectory(TIMES, seed=3)
    assert switching["stage"][-1] == SPALL  # the same prior draw would have spalled
    relative = np.diff(traj["width_um"]) / traj["width_um"][:-1] / np.diff(TIMES)
    np.testing.assert_allclose(relative, traj["width_rate"][CRACK] / model.reference_um, rtol=1e-6)
