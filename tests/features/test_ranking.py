"""Monotonicity, prognosability and trendability on synthetic run-to-failure trajectories."""

import numpy as np
import pytest

from probrul.errors import ConfigError, DataError
from probrul.features.ranking import (
    monotonicity,
    prognosability,
    rank_features,
    select_top,
    trendability,
)


def units(seed: int = 0) -> list[np.ndarray]:
    """Four units of different lengths, columns: exponential rise + noise, pure noise, constant,
    and a rise to a unit-specific failure level (good trend, poor prognosability)."""
    rng = np.random.default_rng(seed)
    out = []
    for k, n in enumerate((80, 120, 100, 150)):
        t = np.linspace(0, 1, n)
        rise = np.expm1(3 * t) + 0.05 * rng.normal(size=n)
        noise = rng.normal(size=n)
        const = np.full(n, 2.0)
        scattered = (1 + 3 * k) * t + 0.02 * rng.normal(size=n)
        out.append(np.column_stack([rise, noise, const, scattered]))
    return out


def test_monotone_feature_ranks_first_and_noise_below():
    order, scores = rank_features(units())
    assert order[0] == 0
    assert scores.score[0] > scores.score[1] and scores.score[0] > scores.score[2]
    for s in (scores.monotonicity, scores.prognosability, scores.trendability, scores.score):
        assert s.shape == (4,) and np.all((s >= 0) & (s <= 1))


def test_indices_on_exact_cases():
    t = np.linspace(0, 1, 50)[:, None]
    same = [t, t.copy()]
    assert monotonicity(same)[0] == 1.0 and monotonicity([t[::-1]])[0] == 1.0
    assert prognosability(same)[0] == 1.0  # identical failure values
    assert trendability(same)[0] == pytest.approx(1.0)
    assert trendability([t, -t])[0] == pytest.approx(1.0)  # abs correlation
    const = np.ones((50, 1))
    assert monotonicity([const])[0] == 0 and prognosability([const])[0] == 0 and trendability([const])[0] == 0


def test_scattered_failure_levels_lower_prognosability():
    _, scores = rank_features(units())
    assert scores.prognosability[3] < 0.7 < scores.prognosability[0]
    assert scores.trendability[3] > 0.9


def test_smoothing_rescues_noisy_monotone_feature():
    rng = np.random.default_rng(3)
    n = 200
    noisy = [np.linspace(0, 1, n)[:, None] + 0.05 * rng.normal(size=(n, 1)) for _ in range(3)]
    raw = rank_features(noisy, window=1)[1].monotonicity[0]
    smooth = rank_features(noisy, window=15)[1].monotonicity[0]
    assert raw < 0.5 < smooth


def test_select_top_and_weights():
    assert select_top(units(), k=2).tolist()[0] == 0
    # trendability alone prefers the scattered-level rise (3) to the noise (1)
    order, _ = rank_features(units(), weights=(0, 0, 1))
    assert order.tolist().index(3) < order.tolist().index(1)


@pytest.mark.parametrize(
    "call, error, match",
    [
        (lambda: rank_features([]), DataError, "at least one"),
        (lambda: rank_features([np.ones((2, 3))]), DataError, "n_snapshots >= 3"),
        (lambda: rank_features([np.ones((5, 3)), np.ones((5, 2))]), DataError, "same F"),
        (lambda: rank_features(units(), window=0), ConfigError, "window"),
        (lambda: rank_features(units(), weights=(0, 0, 0)), ConfigError, "weights"),
        (lambda: select_top(units(), k=5), ConfigError, "1..4"),
    ],
    ids=["empty", "short", "ragged", "window", "weights", "k"],
)
def test_bad_input(call, error, match):
    with pytest.raises(error, match=match):
        call()
