"""The vibration likelihood as a Pyro observation site of the damage-state model."""

import math

import numpy as np
import pytest
import torch
from pyro import poutine

from probrul.errors import CalibrationError
from probrul.inference.calibrate import CalibrationConfig, calibrate
from probrul.inference.smc import run_filter
from probrul.models.damage import DamageStateModel, ObservedDamageModel
from probrul.pipeline.simulate import simulate_life

TIMES = np.arange(0.0, 60.0, 10.0)


def width_likelihood(state, y, t):
    """Stands in for the simulator: Gaussian on the width, "predicting" width and depth."""
    ll = torch.distributions.Normal(state["width_um"], 60.0).log_prob(torch.tensor(y))
    return ll, torch.stack([state["width_um"], state["depth_um"]], dim=-1)


@pytest.fixture(scope="module")
def observations():
    return list(DamageStateModel().sample_trajectory(TIMES, seed=5)["width_um"])


def test_one_trace_holds_prior_transition_and_observation(observations):
    model = ObservedDamageModel(DamageStateModel(), width_likelihood)
    trace = poutine.trace(model.model).get_trace(TIMES, observations, num_particles=5)
    trace.compute_log_prob()
    nodes = trace.nodes
    assert not nodes["width_rate"]["is_observed"] and not nodes["initial_width_um"]["is_observed"]
    assert not nodes["width_noise_3"]["is_observed"]  # eq. 14's multiplicative noise
    for t, y in enumerate(observations):
        site = nodes[f"vibration_{t}"]
        assert site["is_observed"]
        state = {"width_um": nodes["initial_width_um" if t == 0 else f"width_um_{t}"]["value"],
                 "depth_um": nodes["initial_depth_um" if t == 0 else f"depth_um_{t}"]["value"]}
        ll, predicted = width_likelihood(state, y, t)
        torch.testing.assert_close(site["log_prob"], ll)
        torch.testing.assert_close(nodes[f"vibration_predicted_{t}"]["value"], predicted)


def test_filter_on_the_site_gives_the_numbers_of_the_likelihood(observations):
    """run_filter reading the Pyro site gives, bit for bit, the run on the callable itself."""
    states = DamageStateModel()
    settings = dict(num_particles=40, seed=2, ess_threshold=0.6)
    direct = run_filter(states, observations, TIMES, width_likelihood, **settings)
    via_site = run_filter(ObservedDamageModel(states, width_likelihood), observations, TIMES, **settings)
    for name in direct.particles:
        np.testing.assert_array_equal(via_site.particles[name], direct.particles[name])
    for field in ("log_weights", "log_likelihood", "proposal_log_likelihood", "ancestors",
                  "log_evidence_increments", "predicted"):
        np.testing.assert_array_equal(getattr(via_site, field), getattr(direct, field))


@pytest.mark.filterwarnings("ignore:Encountered NaN:UserWarning")  # pyro's, before the error
def test_nan_at_the_site_names_the_snapshot(observations):
    def broken(state, y, t):
        ll, predicted = width_likelihood(state, y, t)
        if t == 2:
            ll[0] = math.nan
        return ll, predicted

    model = ObservedDamageModel(DamageStateModel(), broken)
    with pytest.raises(CalibrationError, match=r"NaN or \+inf for 1 of 8 particles at snapshot 2"):
        run_filter(model, observations, TIMES, num_particles=8, seed=0)


def test_calibrate_weighs_with_the_site(monkeypatch):
    life = simulate_life(minutes=12, cadence_s=60, seed=3, fixed={
        "initial_width_um": 120.0, "initial_depth_um": 5.0,
        "width_rate": [40.0, 60.0], "depth_rate": [10.0, 30.0]})
    seen = []
    observe = ObservedDamageModel.observe

    def spy(self, state, y, t):
        seen.append((self.site, t))
        return observe(self, state, y, t)

    monkeypatch.setattr(ObservedDamageModel, "observe", spy)
    cal = calibrate(life, CalibrationConfig(particles=4, ensemble=1, max_snapshots=12), progress=False)
    assert seen == [("vibration", t) for t in range(12)]
    assert cal.result.predicted.shape == (12, 4, 4)
