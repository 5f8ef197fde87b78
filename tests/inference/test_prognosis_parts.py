"""Physics RUL forward runs, stacking weights and conformal RUL distributions, on cases whose
answer is known in closed form or by construction."""

import numpy as np
import pytest

from probrul.errors import ConfigError
from probrul.inference.conformal import fit_conformal
from probrul.inference.physics_rul import FailureResponse, end_of_life_peak_g, passage_times
from probrul.inference.stacking import mixture, simplex_grid, stack_weights
from probrul.models.damage import DamageStateModel

# ------------------------------------------------------------------ physics RUL


def _linear_response() -> FailureResponse:
    """Peak (g) = width / 100 um in both stages, whatever the depth."""
    lw = np.linspace(np.log(5.0), np.log(10000.0), 40)
    ld = np.linspace(np.log(0.5), np.log(2000.0), 5)
    log_peak = np.broadcast_to(lw[None, :, None] - np.log(100.0), (2, lw.size, ld.size)).copy()
    return FailureResponse(lw, ld, log_peak)


def _state(n, width=200.0, rate=20.0):
    return {"width_um": np.full(n, width), "depth_um": np.full(n, 5.0), "stage": np.zeros(n, dtype=np.int64),
            "width_rate": np.full((n, 2), rate), "depth_rate": np.full((n, 2), 1e-6)}


def test_failure_response_is_the_median_peak_over_members_on_the_damage_grid():
    """A fake observation model whose peak is width/100 g (member 0), twice that (member 1) and
    three times (member 2): the grid holds the median, 2 width/100, in both stages."""
    import torch

    from probrul.inference.physics_rul import failure_response

    def simulate(state, t):
        assert t == 0 and state["stage"].dtype == torch.int64
        w = state["width_um"].numpy()
        x = np.zeros((w.size, 3, 2, 16))
        x[:, :, 1, 3] = (w[:, None] / 100.0) * np.array([1.0, 2.0, 3.0])
        return x

    response = failure_response(simulate, (6000.0, 1750.0), n_widths=7, n_depths=4)
    assert response.log_peak.shape == (2, 7, 4)
    np.testing.assert_allclose(np.exp(response.log_peak[1, :, 0]), 2 * np.exp(response.log_width) / 100.0)
    w = np.array([50.0, 700.0])
    np.testing.assert_allclose(response.peak_g(w, np.array([3.0, 30.0]), np.array([0, 1])), 2 * w / 100.0, rtol=1e-9)


def test_a_noiseless_exponential_passes_each_threshold_when_eq_14_says():
    """Width 200 um growing at 20 um/min per mm (c = 0.02 /min): peak = width/100 reaches g
    after ln(50 g / 100) / ln(1 + c dt) steps of dt = 1 min, for every threshold of the grid;
    a criterion between two grid thresholds is passed when the exponential says (the log
    interpolation is exact for it)."""
    damage = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0, max_width_um=1e5, max_depth_um=1e5)
    run = passage_times(_state(8), damage, _linear_response(), thresholds_g=[5.0, 10.0, 20.0], dt_min=1.0,
                        horizon_min=500)
    steps = lambda g: np.log(g / 2.0) / np.log(1.02)  # noqa: E731
    np.testing.assert_allclose(run.crossing_min, np.broadcast_to(np.ceil(steps(np.array([5.0, 10.0, 20.0]))), (8, 3)))
    assert np.all(np.isnan(run.caps_min))
    rul = run.rul(15.0)
    np.testing.assert_allclose(rul.draws_min, steps(15.0), atol=1.0)
    assert rul.by_criterion == 8 and rul.by_caps == rul.censored == 0
    per_path = run.rul(np.array([5.0, 10.0, 20.0, 7.0, 5.0, 10.0, 20.0, 7.0]))
    np.testing.assert_allclose(per_path.draws_min, steps(np.array([5.0, 10.0, 20.0, 7.0] * 2)), atol=1.0)


def test_caps_end_paths_before_the_criterion_and_the_horizon_censors_the_rest():
    capped = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0, max_width_um=1000.0, max_depth_um=5.0)
    run = passage_times(_state(4), capped, _linear_response(), thresholds_g=[20.0], dt_min=1.0, horizon_min=500)
    rul = run.rul(20.0)
    assert rul.by_caps == 4 and np.all(rul.draws_min == np.ceil(np.log(5.0) / np.log(1.02)))
    caps_only = passage_times(_state(4), capped, _linear_response(), thresholds_g=[], dt_min=1.0, horizon_min=500)
    assert np.all(caps_only.rul(20.0).draws_min == rul.draws_min) and caps_only.rul(20.0).by_caps == 4
    grown = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0, max_width_um=3000.0, max_depth_um=5.0)
    run = passage_times(_state(4), grown, _linear_response(), thresholds_g=[5.0, 20.0], dt_min=1.0, horizon_min=500)
    assert run.rul(5.0).by_criterion == 4 and run.rul(np.inf).by_caps == 4  # no criterion: the caps alone
    slow = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0, max_width_um=1e5, max_depth_um=1e5)
    rul = passage_times(_state(4, rate=0.1), slow, _linear_response(), dt_min=1.0, horizon_min=50).rul(20.0)
    assert rul.censored == 4 and np.all(rul.draws_min == 50.0) and "did neither within 50 min" in rul.note()


def test_a_state_already_over_the_criterion_has_failed_and_age_counts_from_now():
    damage = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0)
    run = passage_times(_state(3, width=5000.0), damage, _linear_response(), dt_min=1.0, horizon_min=10)
    rul = run.rul(20.0)
    assert np.all(rul.draws_min == 0) and rul.by_criterion == 3
    grow = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0, max_width_um=1e5, max_depth_um=1e5)
    run = passage_times(_state(2), grow, _linear_response(), thresholds_g=[20.0], dt_min=1.0, horizon_min=500)
    np.testing.assert_allclose(run.aged(30.0).rul(20.0).draws_min, run.rul(20.0).draws_min - 30.0)


def test_a_forward_run_is_the_same_at_any_torch_thread_count_and_restores_the_callers():
    """passage_times runs torch on one thread (benchmarks/bench_physics_rul.py): the caller's
    count comes back after it, and a noisy run gives the same passages whatever that count was."""
    import torch

    damage = DamageStateModel(noise_scale=0.5, ball_diameter_um=3500.0, max_width_um=1e5, max_depth_um=1e5)
    before = torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            runs.append(passage_times(_state(16, rate=5.0), damage, _linear_response(), thresholds_g=[3.0, 6.0],
                                      dt_min=1.0, horizon_min=60, seed=1))
            assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(before)
    np.testing.assert_array_equal(runs[0].crossing_min, runs[1].crossing_min)


def test_each_thresholds_first_passage_on_a_noisy_grid_is_what_a_run_for_it_alone_finds():
    """The grid run keeps one count of passed thresholds per path: on noisy paths (same seed,
    same noise) every threshold's first passage equals that of a run with that threshold only."""
    damage = DamageStateModel(noise_scale=0.5, ball_diameter_um=3500.0, max_width_um=1e5, max_depth_um=1e5)
    grid = [2.5, 3.0, 4.0, 6.0, 9.0]
    kwargs = dict(dt_min=1.0, horizon_min=120, seed=3)
    joint = passage_times(_state(64, rate=5.0), damage, _linear_response(), thresholds_g=grid, **kwargs)
    assert np.isfinite(joint.crossing_min).any() and np.isnan(joint.crossing_min).any()
    for k, g in enumerate(grid):
        alone = passage_times(_state(64, rate=5.0), damage, _linear_response(), thresholds_g=[g], **kwargs)
        np.testing.assert_array_equal(joint.crossing_min[:, k], alone.crossing_min[:, 0])


def test_passage_times_refuse_a_grid_that_is_not_increasing():
    damage = DamageStateModel(noise_scale=1e-9, ball_diameter_um=3500.0)
    with pytest.raises(ConfigError, match="increasing"):
        passage_times(_state(2), damage, _linear_response(), thresholds_g=[20.0, 10.0], dt_min=1.0, horizon_min=5)


def test_a_sources_end_of_life_peak_is_its_largest_over_the_last_minutes():
    t = np.arange(10.0)
    peaks = np.array([1.0, 9.0, 2.0, 3.0, 4.0, 8.0, 5.0, 6.0, 7.0, 3.0])
    assert end_of_life_peak_g(peaks, t, window_min=3.0) == 7.0
    assert end_of_life_peak_g(peaks, t, window_min=4.0) == 8.0
    with pytest.raises(ConfigError, match="non-empty"):
        end_of_life_peak_g(np.zeros(0), np.zeros(0))


def test_forward_noise_is_seeded_and_leaves_the_callers_stream_alone():
    import torch

    damage = DamageStateModel(noise_scale=0.3, ball_diameter_um=3500.0, jump_rate=0.02)
    torch.manual_seed(5)
    before = torch.rand(1)
    torch.manual_seed(5)
    a = passage_times(_state(50), damage, _linear_response(), dt_min=1.0, horizon_min=400, seed=3)
    assert torch.rand(1) == before
    b = passage_times(_state(50), damage, _linear_response(), dt_min=1.0, horizon_min=400, seed=3)
    np.testing.assert_array_equal(a.crossing_min, b.crossing_min)
    assert np.unique(a.rul(20.0).draws_min).size > 5  # each path its own noise


# ------------------------------------------------------------------ stacking


def test_simplex_grid_and_mixture_proportions():
    grid = simplex_grid(3, 0.25)
    assert grid.shape == (15, 3) and np.allclose(grid.sum(axis=1), 1)
    rng = np.random.default_rng(0)
    draws = mixture([np.zeros((10, 2)), np.ones((10, 2))], np.array([0.3, 0.7]), 20000, rng)
    assert draws.shape == (20000, 2) and draws.mean() == pytest.approx(0.7, abs=0.02)
    with pytest.raises(ConfigError, match="summing to 1"):
        mixture([np.zeros(3)], np.array([0.5]), 5, rng)


def test_stacking_weighs_the_component_that_is_right_on_the_held_out_bearings():
    rng = np.random.default_rng(1)
    comps, truths, scales = [], [], []
    for k in range(4):
        y = rng.uniform(10, 100, 30)
        good = y + rng.normal(0, 3, (200, 30))
        bad = y * 3 + rng.normal(0, 3, (200, 30))
        comps.append([bad, good])
        truths.append(y)
        scales.append(100.0)
    weights, score = stack_weights(comps, truths, scales)
    assert weights[1] >= 0.9 and score < 0.1


# ------------------------------------------------------------------ conformal


def test_conformal_draws_cover_at_the_nominal_rate_where_the_predictive_is_overconfident():
    """Predictive draws with a log-sd of 0.05 about a median whose error has a log-sd of 0.5:
    their own 90 % interval covers about 8 %; the conformal one, fitted on 6 held-out bearings,
    covers about 90 % of new bearings' truths."""
    rng = np.random.default_rng(2)

    def bearing(n):
        y = rng.uniform(5, 200, n)
        centre = y * np.exp(rng.normal(0, 0.5, n))
        return y, centre * np.exp(rng.normal(0, 0.05, (300, n)))

    held = [bearing(80) for _ in range(6)]
    cps = fit_conformal([h[0] for h in held], [h[1] for h in held], offset_min=1.0)
    assert cps.bearings == 6 and cps.n_calibration == 6 * 50
    y, draws = bearing(400)
    raw = np.mean([(np.quantile(d, 0.05) <= t <= np.quantile(d, 0.95)) for d, t in zip(draws.T, y)])
    conf = [cps.draws(d, 200) for d in draws.T]
    got = np.mean([(np.quantile(c, 0.05) <= t <= np.quantile(c, 0.95)) for c, t in zip(conf, y)])
    assert raw < 0.3 and 0.83 <= got <= 0.96
    assert all(np.all(c >= 0) and np.all(np.isfinite(c)) for c in conf)


def test_conformal_rejects_mismatched_input():
    with pytest.raises(ConfigError, match="one draws array per truth"):
        fit_conformal([np.ones(3)], [], offset_min=1.0)
    with pytest.raises(ConfigError, match="must be"):
        fit_conformal([np.ones(3)], [np.ones((5, 4))], offset_min=1.0)
    with pytest.raises(ConfigError, match="offset_min"):
        fit_conformal([np.ones(3)], [np.ones((5, 3))], offset_min=0.0)


def test_a_sure_and_wrong_held_out_prediction_does_not_blow_up_later_intervals():
    """One held-out bearing of four predicted 0.01 min with no spread where the truth was 300 min:
    its scores are bounded by beta, the median sigma. A quarter of the held-out bearings being that
    wrong rightly stretches the upper tail, but by decades, not by the hundreds of decades that
    residual / (a floored sigma of 0.05) gave."""
    rng = np.random.default_rng(3)
    truths = [rng.uniform(20, 200, 40) for _ in range(3)] + [np.full(10, 300.0)]
    draws = [t * np.exp(rng.normal(0, 0.6, (200, t.size))) for t in truths[:3]] + [np.full((200, 10), 0.01)]
    cps = fit_conformal(truths, draws, offset_min=1.0)
    out = cps.draws(50.0 * np.exp(rng.normal(0, 0.6, 200)), 200)
    assert cps.beta > 0.3 and np.all(np.isfinite(out)) and out.max() < 1e8
    assert 50.0 / 3 < np.median(out) < 50.0 * 3


def test_a_predictive_wider_than_any_held_out_one_is_scaled_as_the_widest():
    """Normalised scores are calibrated over the spreads of the held-out predictions only: a new
    predictive with a log-sd of 4 (held-out ones 0.2-0.6, each as wrong as it is wide) gets the
    interval of the widest held-out spread, not scores times 4, which put the upper bound decades
    beyond any life."""
    from scipy.stats import norm

    rng = np.random.default_rng(4)
    truths = [rng.uniform(20, 200, 40) for _ in range(4)]
    spreads = [0.2, 0.3, 0.5, 0.6]
    draws = [(t * np.exp(rng.normal(0, s, t.size))) * np.exp(rng.normal(0, s, (200, t.size)))
             for t, s in zip(truths, spreads)]
    cps = fit_conformal(truths, draws, offset_min=1.0)
    lo, hi = cps.sigma_range
    assert 0.15 < lo < 0.25 and 0.5 < hi < 0.7
    base = norm.ppf((np.arange(400) + 0.5) / 400)  # median 0: both predictives share their centre
    wide = cps.draws(50.0 * np.exp(4.0 * base), 200)
    widest = cps.draws(50.0 * np.exp(hi * base / np.std(base)), 200)
    np.testing.assert_allclose(np.quantile(wide, [0.05, 0.5, 0.95]), np.quantile(widest, [0.05, 0.5, 0.95]), rtol=0.02)
    assert 50.0 * 1.5 < np.quantile(wide, 0.95) < 50.0 * 10


# ------------------------------------------------------------------ trend


def _ar1(rng, n, sd, rho):
    e = np.empty(n)
    e[0] = rng.normal(0, sd)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + rng.normal(0, sd * np.sqrt(1 - rho**2))
    return e


def test_trend_rul_finds_the_crossing_of_a_growing_peak():
    """Log peaks on lines of slope 0.01-0.02 per min with AR(1) noise: the prior from five such
    sources and 60 min of a new one put the crossing of log 20 g near the line's own."""
    from probrul.inference.trend import fit_trend_prior, trend_rul

    rng = np.random.default_rng(5)
    taus, ys = [], []
    for b in (0.010, 0.013, 0.016, 0.018, 0.020):
        tau = np.arange(0.0, (np.log(20) - 0.0) / b, 1.0)
        taus.append(tau)
        ys.append(0.0 + b * tau + _ar1(rng, tau.size, 0.15, 0.8))
    prior = fit_trend_prior(taus, ys)
    assert prior.sources == 5 and 0.012 < prior.mean[1] < 0.018
    assert prior.noise_sd > 0.15 * 2  # inflated for the autocorrelation: sqrt(1.8 / 0.2) = 3
    b_true = 0.015
    tau = np.arange(0.0, 60.0, 1.0)
    y = b_true * tau + _ar1(rng, tau.size, 0.15, 0.8)
    draws = trend_rul(tau, y, 60.0, prior, log_threshold_g=np.log(20), num_samples=4000, rng=rng,
                      horizon_min=3000.0)
    truth = np.log(20) / b_true - 60.0
    lo, med, hi = np.quantile(draws, [0.05, 0.5, 0.95])
    assert lo < truth < hi and abs(med - truth) < 0.35 * truth
    assert np.all(draws >= 0) and np.all(draws <= 3000.0)


def test_trend_rul_censors_a_flat_peak_at_the_horizon_and_needs_two_sources():
    from probrul.inference.trend import TrendError, TrendPrior, fit_trend_prior, trend_rul

    prior = TrendPrior(np.array([0.0, -0.01]), np.diag([1e-4, 1e-8]), 0.1, 3)  # sure the peak falls
    draws = trend_rul(np.arange(10.0), np.zeros(10), 10.0, prior, log_threshold_g=np.log(20), num_samples=100,
                      rng=np.random.default_rng(0), horizon_min=500.0)
    np.testing.assert_array_equal(draws, 500.0)
    with pytest.raises(TrendError, match="two source bearings"):
        fit_trend_prior([np.arange(10.0), np.arange(2.0)], [np.zeros(10), np.zeros(2)])


def test_a_spread_that_does_not_predict_the_error_is_not_used_to_scale():
    """Held-out bearings predicted sure and wrong, and unsure and nearly right: the residuals'
    size falls with the spread, so the scores are the residuals themselves and a new prediction's
    interval does not grow with its own spread."""
    from scipy.stats import norm

    rng = np.random.default_rng(6)
    truths = [rng.uniform(50, 200, 30) for _ in range(4)]
    draws = [t * np.exp(3.0 + rng.normal(0, 0.05, (200, t.size))) for t in truths[:2]]  # sure, 20x too long
    draws += [t * np.exp(rng.normal(0, 0.2, t.size)) * np.exp(rng.normal(0, 1.5, (200, t.size))) for t in truths[2:]]
    cps = fit_conformal(truths, draws, offset_min=1.0)
    assert not cps.normalised
    base = norm.ppf((np.arange(400) + 0.5) / 400)
    narrow, wide = (cps.draws(50.0 * np.exp(s * base), 200) for s in (0.3, 1.4))
    np.testing.assert_allclose(np.quantile(narrow, [0.05, 0.5, 0.95]), np.quantile(wide, [0.05, 0.5, 0.95]),
                               rtol=0.02)
    assert np.quantile(wide, 0.95) < 50.0 * 30
