"""Life given survival: ISO 281 scaling, Weibull fit, conditional remaining life."""

import numpy as np
import pytest
from scipy import stats

from probrul.errors import ConfigError, DataError
from probrul.inference.life import LifeModel, equivalent_life, fit_life_model


def test_iso281_scaling_of_lives():
    kw = dict(rpm_ref=1800.0, load_ref_n=4000.0)
    assert equivalent_life(1000.0, 1800.0, 4000.0, **kw) == pytest.approx(1000.0)
    # twice the load: an eighth of the life (p = 3), so the same life there is worth 8 at the reference
    assert equivalent_life(1000.0, 1800.0, 8000.0, **kw) == pytest.approx(8000.0)
    # twice the speed: half the time to the same number of revolutions
    assert equivalent_life(1000.0, 3600.0, 4000.0, **kw) == pytest.approx(2000.0)
    with pytest.raises(DataError, match="load_n must be finite and positive"):
        equivalent_life(1000.0, 1800.0, 0.0, **kw)


def test_fit_recovers_a_known_weibull_across_conditions():
    """Lives drawn at two conditions from one ISO-281-scaled Weibull: the fit finds it."""
    rng = np.random.default_rng(0)
    k, lam = 2.0, 10_000.0
    n = 400
    load = np.where(np.arange(n) % 2 == 0, 4000.0, 5000.0)
    scale = lam / (load / 4000.0) ** 3
    lives = scale * rng.weibull(k, size=n)
    model = fit_life_model(lives, 1800.0, load, n_boot=50, seed=1)
    # 4 asymptotic standard errors of the Weibull MLE: sd(k) = 0.78 k / sqrt(n), sd(lam) = 1.053 lam / (k sqrt(n))
    assert np.median(model.shape) == pytest.approx(k, rel=4 * 0.78 / np.sqrt(n))
    rel = 4 * 1.053 / (k * np.sqrt(n))
    assert np.median(model.scale_s) == pytest.approx(lam, rel=rel)
    assert np.median(model.scale_at(1800.0, 5000.0)) == pytest.approx(lam / 1.25 ** 3, rel=rel)


def _fixed(k: float, lam: float) -> LifeModel:
    return LifeModel(np.array([k]), np.array([lam]), 1800.0, 4000.0, 3.0, np.array([lam]), np.array([lam]))


@pytest.mark.parametrize("k", [0.8, 1.0, 2.5])
def test_remaining_life_follows_the_conditional_survival(k):
    """P(RUL > s | alive at t) = S(t + s) / S(t), within the Monte Carlo error of 20000 draws."""
    lam, t = 1000.0, 700.0
    model = _fixed(k, lam)
    rul = model.rul_draws(t, 1800.0, 4000.0, 20_000, np.random.default_rng(2))
    for s in (100.0, 500.0, 1500.0):
        expected = float(model.survival(t + s, 1800.0, 4000.0) / model.survival(t, 1800.0, 4000.0))
        got = float(np.mean(rul > s))
        assert abs(got - expected) < 4 * np.sqrt(expected * (1 - expected) / rul.size) + 1e-3, (s, got, expected)


def test_exponential_lives_are_memoryless_and_wearout_is_not():
    rng = np.random.default_rng(3)
    exp = _fixed(1.0, 1000.0)
    young, old = (exp.rul_draws(t, 1800.0, 4000.0, 20_000, rng).mean() for t in (0.0, 2000.0))
    assert young == pytest.approx(1000.0, rel=0.04) and old == pytest.approx(1000.0, rel=0.04)
    wear = _fixed(3.0, 1000.0)
    young, old = (wear.rul_draws(t, 1800.0, 4000.0, 20_000, rng).mean() for t in (0.0, 1000.0))
    assert young == pytest.approx(stats.weibull_min(3.0, scale=1000.0).mean(), rel=0.03)
    assert old < 0.6 * young  # a worn-out survivor has less left than a new bearing


def test_bad_input():
    with pytest.raises(DataError, match="at least 2"):
        fit_life_model([1000.0], 1800.0, 4000.0)
    with pytest.raises(DataError, match="different lives"):
        fit_life_model([1000.0, 1000.0], 1800.0, 4000.0)
    with pytest.raises(ConfigError, match="elapsed_s"):
        _fixed(2.0, 1.0).rul_draws(float("nan"), 1800.0, 4000.0, 10, np.random.default_rng(0))


def test_weibull_mle_is_scipys_estimate():
    from probrul.inference.life import weibull_mle

    rng = np.random.default_rng(4)
    for _ in range(20):
        x = rng.weibull(rng.uniform(0.6, 5.0), size=int(rng.integers(2, 15))) * rng.uniform(1.0, 1e5)
        k, lam = weibull_mle(x)
        k_ref, _, lam_ref = stats.weibull_min.fit(x, floc=0.0)
        assert k == pytest.approx(k_ref, rel=1e-4) and lam == pytest.approx(lam_ref, rel=1e-4)


def test_remaining_life_far_in_the_tail_is_small_but_not_zero():
    """Alive at three times the training lives: T - t would round to 0 as T - t, not as computed."""
    model = fit_life_model(np.array([145.0, 152.0, 132.0]) * 60, 1800, 4000)
    rul = model.rul_draws(467.0 * 60, 1800, 4000, 500, np.random.default_rng(0))
    assert np.all(rul > 0) and np.all(np.isfinite(rul)) and np.median(rul) < 60.0


def test_remaining_life_early_in_a_long_life_is_finite():
    """A few seconds into a life of hours, with a steep Weibull: (lambda / t)^k would overflow."""
    model = LifeModel(np.array([40.0]), np.array([3e4]), 1800.0, 4000.0, 3.0, np.ones(2), np.ones(2))
    rul = model.rul_draws(5.0, 1800.0, 4000.0, 300, np.random.default_rng(0))
    assert np.all(np.isfinite(rul)) and np.median(rul) == pytest.approx(3e4, rel=0.05)
