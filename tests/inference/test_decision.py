"""Bayes actions minimise the expected loss they are named after."""

import numpy as np
import pytest

from probrul.errors import ConfigError
from probrul.inference.decision import Loss, phm2012_accuracy

DRAWS = np.random.default_rng(0).gamma(3.0, 400.0, size=500)  # a right-skewed RUL distribution
GRID = np.linspace(1.0, DRAWS.max(), 4000)


def _expected(loss_of) -> np.ndarray:
    return np.array([loss_of(a, DRAWS).mean() for a in GRID])


def test_symmetric_minimises_the_absolute_error():
    action = Loss.parse("symmetric").action(DRAWS)
    assert np.abs(action - DRAWS).mean() <= _expected(lambda a, r: np.abs(a - r)).min() * (1 + 1e-3)


@pytest.mark.parametrize("k", [0.25, 1.0, 4.0])
def test_late_costs_minimise_the_asymmetric_linear_loss(k):
    cost = lambda a, r: np.where(a > r, k * (a - r), r - a)  # noqa: E731
    expected = _expected(cost)
    action = Loss.parse(f"late-costs={k:g}").action(DRAWS)
    # the action's expected loss is the grid's minimum, to the grid's resolution
    assert cost(action, DRAWS).mean() <= expected.min() * (1 + 1e-3)
    assert (action < np.median(DRAWS)) == (k > 1)  # dearer late predictions pull the action early


def test_phm2012_maximises_the_mean_accuracy_and_predicts_early():
    action = Loss.parse("phm2012").action(DRAWS)
    best = phm2012_accuracy(DRAWS[None, :], GRID[:, None]).mean(axis=1).max()
    assert phm2012_accuracy(DRAWS, action).mean() >= best - 1e-3
    assert action < np.median(DRAWS)  # A punishes late predictions harder


@pytest.mark.parametrize("text", ["late-costs=0", "late-costs=-1", "late-costs=x", "late-costs=nan", "squared"])
def test_bad_losses_name_the_fix(text):
    with pytest.raises(ConfigError, match="--loss"):
        Loss.parse(text)
