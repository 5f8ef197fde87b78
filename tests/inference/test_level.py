"""RUL given the degradation level reached (probrul.inference.level) and the stack's geometric-mean
objective and conformal choice (probrul.inference.stacking)."""

import numpy as np
import pytest

from probrul.errors import ConfigError
from probrul.inference.level import LevelError, degradation_level, fit_level_reference, level_rul
from probrul.inference.stacking import choose_conformal, held_out_score, stack_weights


def test_the_level_is_a_running_maximum_of_a_median_above_the_healthy_baseline():
    y = np.r_[np.full(20, -1.0), np.full(10, 0.5), np.full(10, -0.5)]
    y[5] = 3.0  # one impulsive snapshot: no level
    x = degradation_level(y, baseline_snapshots=10, window_snapshots=3)
    assert x.shape == y.shape and np.all(np.diff(x) >= 0)
    np.testing.assert_allclose(x[:20], 0.0)
    assert x[21] == pytest.approx(1.5) and x[-1] == pytest.approx(1.5)  # the drop back heals nothing


def test_a_level_reads_nothing_after_its_snapshot_once_the_baseline_is_seen():
    rng = np.random.default_rng(0)
    y = rng.normal(0, 0.1, 300) + np.linspace(0, 2, 300) ** 3
    x = degradation_level(y, baseline_snapshots=50, window_snapshots=6)
    for j in (49, 120, 299):
        head = degradation_level(y[: j + 1], baseline_snapshots=50, window_snapshots=6)
        assert head[-1] == x[j]
    with pytest.raises(ConfigError, match="non-empty 1-D"):
        degradation_level(np.zeros((2, 3)), baseline_snapshots=5, window_snapshots=2)


def _linear_sources(lives, n=None):
    """Sources whose level rises linearly from 0 at FPT to 2 at failure over ``lives`` (min), a
    snapshot a minute (or ``n`` snapshots)."""
    levels, ruls = [], []
    for life, k in zip(lives, n or [int(v) for v in lives]):
        t = np.linspace(0, life, k, endpoint=False)
        levels.append(2 * t / life)
        ruls.append(life - t)
    return levels, ruls


def test_a_bearing_at_a_level_gets_the_rul_each_source_had_there():
    """Halfway to failure, sources of 100 and 200 min had 50 and 100 min left: the draws centre on
    each (the kernel's width in level spreads them alike on both sides), the two counting alike."""
    same = fit_level_reference(*_linear_sources([100.0, 100.0]))
    assert np.mean(level_rul(same, 1.0, 4000, np.random.default_rng(0))) == pytest.approx(50, abs=3)
    reference = fit_level_reference(*_linear_sources([100.0, 200.0]))
    draws = level_rul(reference, 1.0, 4000, np.random.default_rng(1))
    assert np.mean(draws) == pytest.approx(75, abs=5)
    later = level_rul(reference, 1.5, 4000, np.random.default_rng(1))
    assert np.median(later) < np.median(draws)
    assert np.all(level_rul(reference, 20.0, 500, np.random.default_rng(2)) <= 10.0)  # far past every end: near 0
    early = level_rul(reference, -20.0, 500, np.random.default_rng(3))
    # below every FPT level: about the whole lives after FPT, both sources alike
    assert np.all((early > 90) & (early <= 100) | (early > 180))
    assert 0.35 < np.mean(early <= 100) < 0.65


def test_a_source_slow_at_a_level_does_not_outweigh_one_that_passed_it_fast():
    # Source 0 has 20 times as many snapshots as source 1 over the same levels.
    reference = fit_level_reference(*_linear_sources([100.0, 300.0], n=[2000, 100]))
    draws = level_rul(reference, 1.0, 4000, np.random.default_rng(4))
    assert 0.35 < np.mean(draws < 100) < 0.65


def test_a_level_reference_needs_two_sources_and_finite_values():
    levels, ruls = _linear_sources([100.0])
    with pytest.raises(LevelError, match="two source bearings"):
        fit_level_reference(levels + [np.zeros(0)], ruls + [np.zeros(0)])
    levels, ruls = _linear_sources([100.0, 50.0])
    levels[1][3] = np.nan
    with pytest.raises(ConfigError, match="NaN"):
        fit_level_reference(levels, ruls)


def test_one_bearing_with_a_huge_normalised_crps_does_not_choose_the_weights_alone():
    """Component 0 is 4x better than component 1 on two long lives; on a short life, where both are
    far off on the normalised scale, component 1 is a little less wrong. The arithmetic mean of
    CRPS would take component 1 (the short life's score is most of the sum); the geometric mean
    takes component 0."""
    rng = np.random.default_rng(5)
    comps, truths, scales = [], [], []
    for life, err0, err1 in ((200.0, 5.0, 20.0), (150.0, 4.0, 16.0), (5.0, 60.0, 50.0)):
        y = np.linspace(life, 1, 20)
        comps.append([y + err0 + rng.normal(0, 0.1, (200, 20)), y + err1 + rng.normal(0, 0.1, (200, 20))])
        truths.append(y)
        scales.append(life)
    weights, score = stack_weights(comps, truths, scales)
    assert weights[0] == 1.0
    arithmetic = [np.mean([np.mean(np.abs(c[i] - y[None]).mean(0) / s) for c, y, s in zip(comps, truths, scales)])
                  for i in (0, 1)]
    assert arithmetic[1] < arithmetic[0]  # the arithmetic mean would have chosen otherwise
    assert score == pytest.approx(held_out_score([c[0] for c in comps], truths, scales), rel=0.01)  # resampled


def test_the_conformal_step_is_kept_where_it_helps_the_held_out_bearings_and_dropped_where_not():
    rng = np.random.default_rng(6)

    def bearing(n, error_sd, spread=0.05):
        y = rng.uniform(5, 200, n)
        centre = y * np.exp(rng.normal(0, error_sd, n))
        return y, centre * np.exp(rng.normal(0, spread, (200, n)))

    # Overconfident everywhere: the conformal widening helps.
    held = [bearing(40, 0.5) for _ in range(5)]
    fit, raw, adjusted = choose_conformal([h[0] for h in held], [h[1] for h in held], [200.0] * 5,
                                          offset_min=1.0, num_samples=200)
    assert fit is not None and adjusted < raw
    # Right on four bearings, far off on one: a fit with the far one widens the four, a fit
    # without it leaves the far one as it was, so the step only costs.
    held = [bearing(40, 0.0, 0.02) for _ in range(4)] + [bearing(40, 2.0, 0.02)]
    fit, raw, adjusted = choose_conformal([h[0] for h in held], [h[1] for h in held], [200.0] * 5,
                                          offset_min=1.0, num_samples=200)
    assert fit is None and adjusted >= raw
