"""SIR filter: exactness against a Kalman filter and pyro's SMCFilter, weight collapse,
reproducibility, ancestry, resuming."""

import dataclasses
import math

import numpy as np
import pyro
import pyro.distributions as dist
import pytest
import torch
from pyro.infer import SMCFilter
from scipy.special import logsumexp

import probrul.inference.smc as smc
from probrul.errors import CalibrationError, ConfigError, DataError
from probrul.inference.smc import observation_log_likelihood, run_filter, systematic_resample
from probrul.models.damage import DamageStateModel

# Linear-Gaussian toy: x_0 ~ N(M0, P0), x_t = A x_{t-1} + N(0, Q), y_t = x_t + N(0, R).
A, Q, R, M0, P0 = 0.9, 0.5, 1.0, 0.0, 1.0
T_KF, N_KF = 40, 4000
TIMES_KF = np.arange(T_KF) * 10.0


def _f64(value):
    return torch.tensor(value, dtype=torch.float64)


class LinearGaussian:
    """The toy as a Pyro model in the filter protocol (DamageStateModel's), with its
    observation as a Pyro site."""

    def init_particles(self, num_particles):
        prior = dist.Normal(_f64(M0), math.sqrt(P0)).expand([num_particles])
        return {"x": pyro.sample("x_0", prior)}

    def transition(self, state, dt_min, t):
        return {"x": pyro.sample(f"x_{t}", dist.Normal(A * state["x"], math.sqrt(Q)))}

    def observe(self, state, y, t):
        pyro.sample(f"y_{t}", dist.Normal(state["x"], math.sqrt(R)), obs=_f64(y))


@pytest.fixture(scope="module")
def kalman():
    """Observations of one simulated path and the exact filter: means, sds, log evidence."""
    rng = np.random.default_rng(0)
    x, ys = M0 + math.sqrt(P0) * rng.standard_normal(), []
    for t in range(T_KF):
        if t:
            x = A * x + math.sqrt(Q) * rng.standard_normal()
        ys.append(x + math.sqrt(R) * rng.standard_normal())
    m, p, log_z, means, sds = M0, P0, 0.0, [], []
    for t, y in enumerate(ys):
        if t:
            m, p = A * m, A * A * p + Q
        s = p + R
        log_z += -0.5 * (math.log(2 * math.pi * s) + (y - m) ** 2 / s)
        gain = p / s
        m, p = m + gain * (y - m), (1 - gain) * p
        means.append(m)
        sds.append(math.sqrt(p))
    return {"ys": ys, "mean": np.array(means), "sd": np.array(sds), "log_z": log_z}


def kalman_discrepancy(kalman, ess_threshold):
    """Worst |mean error| / sd_kf, worst |var / var_kf - 1| over the steps, |log Z error|."""
    result = run_filter(LinearGaussian(), kalman["ys"], TIMES_KF, num_particles=N_KF, seed=0,
                        ess_threshold=ess_threshold)
    mean = result.weighted_mean("x")
    var = (result.weights * (result.particles["x"] - mean[:, None]) ** 2).sum(axis=1)
    return (
        np.max(np.abs(mean - kalman["mean"]) / kalman["sd"]),
        np.max(np.abs(var / kalman["sd"] ** 2 - 1)),
        abs(result.log_evidence - kalman["log_z"]),
    )


# Tolerances. The Monte Carlo sd of a filtered mean is about sd_kf / sqrt(N_eff), N_eff ~ 1000
# here after resampling losses, i.e. 0.03 sd_kf: 0.15 sd_kf is 5 of those, for the worst of 40
# steps. The relative error of a variance from N_eff draws is about sqrt(2 / N_eff) = 0.045:
# 0.2 is 4.5 of those. The log evidence estimate has sd about 0.1 at this T and N (20 seeds);
# 0.4 is 4 sd. Over 20 seeds the worst values were 0.12, 0.14 and 0.26.
TOL_MEAN, TOL_VAR, TOL_LOG_Z = 0.15, 0.2, 0.4


@pytest.mark.parametrize("ess_threshold", [0.5, 1.0], ids=["adaptive", "always"])
def test_matches_the_kalman_filter(kalman, ess_threshold):
    mean_err, var_err, log_z_err = kalman_discrepancy(kalman, ess_threshold)
    assert mean_err < TOL_MEAN
    assert var_err < TOL_VAR
    assert log_z_err < TOL_LOG_Z


def test_kalman_check_fails_when_resampling_ignores_the_weights(kalman, monkeypatch):
    monkeypatch.setattr(smc, "systematic_resample", lambda weights, u: torch.arange(len(weights)))
    mean_err, var_err, log_z_err = kalman_discrepancy(kalman, 0.5)
    assert mean_err > 10 * TOL_MEAN and log_z_err > 10 * TOL_LOG_Z


class SMCFilterAdapter:
    """pyro.infer.SMCFilter's model protocol, ``init(state, y_0)`` and ``step(state, y_t, t)``,
    over a model in probrul's filter protocol: latent sites from its ``init_particles`` and
    ``transition``, weights from its observation sites. SMCFilter keeps no evidence, so the
    adapter keeps each step's (N,) log-likelihoods, as ``run_filter`` reads them."""

    def __init__(self, model, times_min, num_particles):
        self.model, self.times_min, self.num_particles = model, times_min, num_particles
        self.likelihood = observation_log_likelihood(model)
        self.log_likelihoods = []

    def init(self, state, y):
        self._observe(state, self.model.init_particles(self.num_particles), y, 0)

    def step(self, state, y, t):
        dt = float(self.times_min[t] - self.times_min[t - 1])
        self._observe(state, self.model.transition(dict(state), dt, t), y, t)

    def _observe(self, state, new, y, t):
        for name, value in new.items():  # item by item: dict.update skips SMCState's checks
            state[name] = value
        # the trace inside the likelihood passes the observation sites on to SMCFilter's
        self.log_likelihoods.append(self.likelihood(new, y, t))


class Bootstrap:
    """A guide without sites: SMCFilter then draws the latent sites from the model's own
    transition, the bootstrap proposal of run_filter."""

    def init(self, state, *args):
        pass

    def step(self, state, *args):
        pass


def pyro_smc_filter(ys, num_particles, seed):
    """pyro.infer.SMCFilter on the toy: filtered means and sds (T,), and the log evidence."""
    adapter = SMCFilterAdapter(LinearGaussian(), TIMES_KF, num_particles)
    pyro_filter = SMCFilter(adapter, Bootstrap(), num_particles=num_particles, max_plate_nesting=0,
                            ess_threshold=ESS_THRESHOLD)
    means, sds, log_z = [], [], 0.0
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        for t, y in enumerate(ys):
            if t == 0:
                before = torch.zeros(num_particles)
                pyro_filter.init(y)
            else:  # a copy: SMCFilter updates its log-weights in place
                before = pyro_filter.get_empirical()["x"].log_weights.clone()
                pyro_filter.step(y, t)
            # log sum_i w_{t-1,i} p(y_t | x_t^i), the increment run_filter records
            log_w = torch.log_softmax(before.double(), 0) + adapter.log_likelihoods[-1]
            log_z += float(torch.logsumexp(log_w, 0))
            empirical = pyro_filter.get_empirical()["x"]
            means.append(float(empirical.mean))
            sds.append(float(empirical.variance.sqrt()))
    return np.array(means), np.array(sds), log_z


def probrul_filter(ys, num_particles, seed):
    """run_filter on the toy: filtered means and sds (T,), and the log evidence."""
    result = run_filter(LinearGaussian(), ys, TIMES_KF, num_particles=num_particles, seed=seed,
                        ess_threshold=ESS_THRESHOLD)
    mean = result.weighted_mean("x")
    var = (result.weights * (result.particles["x"] - mean[:, None]) ** 2).sum(axis=1)
    return mean, np.sqrt(var), result.log_evidence


def replicated(run_one, ys):
    """Each estimate over R_SMC seeds, averaged, with the standard error of that average.

    The log evidence estimate log Z^ is asymptotically N(log Z - s^2 / 2, s^2) (Berard, Del
    Moral & Doucet 2014): its average is corrected by s^2 / 2, with s^2 the seeds' variance.
    """
    runs = [run_one(ys, N_SMC, seed) for seed in range(R_SMC)]
    out = {}
    for key, values in zip(("mean", "sd", "log_z"), map(np.array, zip(*runs))):
        average = values.mean(axis=0) + (values.var(ddof=1) / 2 if key == "log_z" else 0.0)
        out[key] = (average, values.std(axis=0, ddof=1) / math.sqrt(R_SMC))
    return out


# R_SMC seeds of N_SMC particles each. The standard error of an average over the seeds has
# R_SMC - 1 = 19 degrees of freedom; |t_19| > Z_SMC has probability 8e-5, so a correct filter
# fails one of the 2 x 81 checks against the Kalman filter or the 81 between the filters with
# probability below 2 %. Z_SMC standard errors are at most 0.17 sd_kf for a filtered mean here;
# a filter blind to the observation site is off by hundreds of standard errors.
R_SMC, N_SMC, Z_SMC, ESS_THRESHOLD = 20, 500, 5.0, 0.5


@pytest.fixture
def one_thread():
    """Torch on one thread: on tensors of N_SMC values two threads mostly wait for each other."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def test_pyro_smcfilter_and_run_filter_agree_with_the_kalman_filter(kalman, one_thread):
    exact = {"mean": kalman["mean"], "sd": kalman["sd"], "log_z": kalman["log_z"]}
    ours = replicated(probrul_filter, kalman["ys"])
    pyros = replicated(pyro_smc_filter, kalman["ys"])
    for key in exact:
        for name, (average, se) in (("run_filter", ours[key]), ("SMCFilter", pyros[key])):
            z = np.abs(average - exact[key]) / se
            assert np.max(z) < Z_SMC, f"{name} {key}: {np.max(z):.1f} standard errors off Kalman"
        z = np.abs(ours[key][0] - pyros[key][0]) / np.hypot(ours[key][1], pyros[key][1])
        assert np.max(z) < Z_SMC, f"{key}: the filters differ by {np.max(z):.1f} standard errors"


def test_observation_site_is_the_likelihood():
    model = LinearGaussian()
    state = {"x": torch.linspace(-2.0, 2.0, 5, dtype=torch.float64)}
    expected = dist.Normal(state["x"], math.sqrt(R)).log_prob(_f64(0.3))
    torch.testing.assert_close(observation_log_likelihood(model)(state, 0.3, 4), expected)

    class Unobserved(LinearGaussian):
        def observe(self, state, y, t):
            pyro.deterministic(f"echo_{t}", state["x"])

    with pytest.raises(ConfigError, match=r"Unobserved.observe declared no observation site at "
                       r"snapshot 4"):
        observation_log_likelihood(Unobserved())(state, 0.3, 4)
    with pytest.raises(ConfigError, match=r"DamageStateModel has no 'observe' method"):
        run_filter(DamageStateModel(), [1.0], [0.0], num_particles=4, seed=0)


def test_systematic_resample_counts_are_floor_or_ceil_of_n_w():
    weights = torch.tensor([0.0, 0.37, 0.0, 0.13, 0.5], dtype=torch.float64)
    for u in (0.0, 0.3, 0.999):
        counts = torch.bincount(systematic_resample(weights, u), minlength=5)
        assert counts[0] == counts[2] == 0  # zero weight is never drawn
        assert ((counts >= torch.floor(5 * weights)) & (counts <= torch.ceil(5 * weights))).all()
        assert counts.sum() == 5


def damage_problem():
    """DamageStateModel with a Gaussian likelihood on the width of one prior trajectory."""
    model = DamageStateModel()
    times = np.arange(0.0, 120.0, 10.0)
    truth = model.sample_trajectory(times, seed=99)["width_um"]

    def log_likelihood(state, y, t):
        return torch.distributions.Normal(state["width_um"], 80.0).log_prob(torch.tensor(y))

    return model, list(truth), times, log_likelihood


def assert_same(a, b):
    assert a.particles.keys() == b.particles.keys()
    for name in a.particles:
        np.testing.assert_array_equal(a.particles[name], b.particles[name])
    for field in ("times_min", "log_weights", "log_likelihood", "ess", "log_evidence_increments",
                  "resampled", "ancestors", "proposal_log_likelihood", "predicted"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert (a.seed, a.ess_threshold) == (b.seed, b.ess_threshold)


def test_records_ess_evidence_and_resampling():
    model, ys, times, log_lik = damage_problem()
    result = run_filter(model, ys, times, log_lik, num_particles=200, seed=1, ess_threshold=0.5)
    n_steps = len(times)
    assert result.ess.shape == result.log_evidence_increments.shape == result.resampled.shape == (n_steps,)
    assert result.particles["width_rate"].shape == (n_steps, 200, 2)
    assert result.log_weights.shape == result.log_likelihood.shape == (n_steps, 200)
    np.testing.assert_array_equal(result.resampled, result.ess < 0.5 * 200)
    assert result.resampled.any() and not result.resampled.all()
    np.testing.assert_allclose(result.log_weights[result.resampled], -math.log(200))
    np.testing.assert_allclose(result.weights.sum(axis=1), 1.0)
    # right after a resampling the increment is the log mean of the unnormalised weights;
    # at a step that did not resample itself the stored log-likelihoods are still unpermuted
    after = np.flatnonzero(result.resampled[:-1] & ~result.resampled[1:]) + 1
    assert after.size > 0
    for t in after:
        expected = float(torch.logsumexp(torch.tensor(result.log_likelihood[t]), 0)) - math.log(200)
        assert result.log_evidence_increments[t] == pytest.approx(expected)
    assert result.log_evidence == pytest.approx(result.log_evidence_increments.sum())
    # the stored log-likelihoods belong to the stored (resampled) particles
    for t in range(n_steps):
        state = {name: torch.from_numpy(v[t]) for name, v in result.particles.items()}
        np.testing.assert_allclose(result.log_likelihood[t], log_lik(state, ys[t], t))


def test_ancestry_links_each_particle_to_its_parent():
    """With fixed rates (no rate walk, no jitter) a particle's rates are its parent's, so they
    reveal the ancestry; along a lineage the width grows, as eq. 14 says."""
    model, ys, times, log_lik = damage_problem()
    result = run_filter(model, ys, times, log_lik, num_particles=200, seed=1, ess_threshold=0.5)
    assert result.ancestors.shape == (len(times), 200) and result.ancestors.dtype == np.int64
    assert result.resampled.any() and not result.resampled.all()
    identity = np.arange(200)
    for t in range(len(times)):
        if not result.resampled[t]:
            np.testing.assert_array_equal(result.ancestors[t], identity)
        np.testing.assert_array_equal(result.log_likelihood[t],
                                      result.proposal_log_likelihood[t][result.ancestors[t]])
    rates = result.particles["width_rate"]
    for t in range(1, len(times)):
        np.testing.assert_array_equal(rates[t], rates[t - 1][result.ancestors[t]])
    rows = result.lineages(identity)
    np.testing.assert_array_equal(rows[-1], identity)
    path = np.take_along_axis(result.particles["width_um"], rows, axis=1)  # (T, N) trajectories
    assert (np.diff(path, axis=0) >= 0).all()
    assert (np.diff(result.particles["width_um"], axis=0) < 0).any()  # draws by index are not paths


def test_one_step_log_likelihood_log_mean_exp_is_the_evidence_increment():
    model, ys, times, log_lik = damage_problem()
    result = run_filter(model, ys, times, log_lik, num_particles=200, seed=1, ess_threshold=0.5)
    assert result.resampled.any() and not result.resampled.all()  # unequal prior weights occur
    assert not np.allclose(result.log_weights[~result.resampled], -math.log(200))
    per_step = logsumexp(result.one_step_log_likelihood, axis=1) - math.log(200)
    np.testing.assert_allclose(per_step, result.log_evidence_increments, rtol=1e-12, atol=1e-12)


def test_callback_sees_every_snapshot():
    model, ys, times, log_lik = damage_problem()
    seen = []
    result = run_filter(model, ys, times, log_lik, num_particles=20, seed=0, callback=seen.append)
    assert [s.step for s in seen] == list(range(len(times)))
    np.testing.assert_array_equal([s.time_min for s in seen], times)
    np.testing.assert_array_equal([s.ess for s in seen], result.ess)
    np.testing.assert_array_equal([s.log_evidence_increment for s in seen],
                                  result.log_evidence_increments)
    np.testing.assert_array_equal([s.resampled for s in seen], result.resampled)


def test_same_seed_same_numbers_and_global_rng_untouched():
    model, ys, times, log_lik = damage_problem()
    torch.manual_seed(5)
    expected_next = torch.rand(2)
    torch.manual_seed(5)
    a = run_filter(model, ys, times, log_lik, num_particles=50, seed=3)
    assert torch.equal(torch.rand(2), expected_next)
    b = run_filter(model, ys, times, log_lik, num_particles=50, seed=3)
    c = run_filter(model, ys, times, log_lik, num_particles=50, seed=4)
    assert_same(a, b)
    assert not np.array_equal(a.particles["width_um"], c.particles["width_um"])


def test_weight_collapse_names_the_snapshot():
    model, ys, times, log_lik = damage_problem()

    def dies_at_3(state, y, t):
        ll = log_lik(state, y, t)
        return torch.full_like(ll, -math.inf) if t == 3 else ll

    with pytest.raises(CalibrationError, match=r"every particle's log-likelihood is -inf at "
                       r"snapshot 3 \(t = 30 min\).*widen the priors"):
        run_filter(model, ys, times, dies_at_3, num_particles=20, seed=0)


@pytest.mark.parametrize(
    "bad, match",
    [(math.nan, r"NaN or \+inf for 1 of 20 particles at snapshot 2 \(t = 20 min\)"),
     (math.inf, r"NaN or \+inf for 1 of 20 particles at snapshot 2")],
    ids=["nan", "inf"],
)
def test_non_finite_log_likelihood_raises(bad, match):
    model, ys, times, log_lik = damage_problem()

    def broken(state, y, t):
        ll = log_lik(state, y, t)
        if t == 2:
            ll[0] = bad
        return ll

    with pytest.raises(CalibrationError, match=match):
        run_filter(model, ys, times, broken, num_particles=20, seed=0)


def test_wrong_likelihood_shape_raises():
    model, ys, times, _ = damage_problem()
    with pytest.raises(CalibrationError, match=r"returned shape \(3,\) at snapshot 0 .* expected \(20,\)"):
        run_filter(model, ys, times, lambda s, y, t: np.zeros(3), num_particles=20, seed=0)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"num_particles": 1}, r"'num_particles' must be an integer >= 2"),
     ({"ess_threshold": 1.5}, r"'ess_threshold' must lie in \[0, 1\]"),
     ({"observations": [0.0]}, r"got 1 observations for 12 snapshot times"),
     ({"times_min": np.arange(12.0)[::-1]}, r"strictly increasing")],
    ids=["particles", "threshold", "count", "times"],
)
def test_bad_arguments_raise(kwargs, match):
    model, ys, times, log_lik = damage_problem()
    args = {"observations": ys, "times_min": times, "num_particles": 20, **kwargs}
    with pytest.raises(ConfigError, match=match):
        run_filter(model, args.pop("observations"), args.pop("times_min"), log_lik, seed=0, **args)


class Interrupted(Exception):
    """Stands in for a killed process."""


def with_predictions(log_lik):
    """The likelihood, also returning what it "predicted": each particle's width and depth."""

    def log_lik_and_prediction(state, y, t):
        return log_lik(state, y, t), torch.stack([state["width_um"], state["depth_um"]], dim=-1)

    return log_lik_and_prediction


def test_predictions_travel_with_their_particles():
    model, ys, times, log_lik = damage_problem()
    result = run_filter(model, ys, times, with_predictions(log_lik), num_particles=50, seed=0)
    assert result.resampled.any()
    assert result.predicted.shape == (len(times), 50, 2)
    np.testing.assert_array_equal(result.predicted[..., 0], result.particles["width_um"])
    np.testing.assert_array_equal(result.predicted[..., 1], result.particles["depth_um"])
    assert run_filter(model, ys, times, log_lik, num_particles=50, seed=0).predicted is None


@pytest.mark.parametrize(
    "switch_at, match",
    [(0, r"predicted shape \(3,\) at snapshot 0 .* expected \(20, ...\)"),
     (2, r"at snapshot 2 \(t = 20 min\) must return predictions at every snapshot or at none")],
    ids=["shape", "inconsistent"],
)
def test_bad_predictions_raise(switch_at, match):
    model, ys, times, log_lik = damage_problem()

    def likelihood(state, y, t):
        if switch_at == 0:
            return log_lik(state, y, t), np.zeros(3)
        return log_lik(state, y, t) if t >= switch_at else with_predictions(log_lik)(state, y, t)

    with pytest.raises(CalibrationError, match=match):
        run_filter(model, ys, times, likelihood, num_particles=20, seed=0)


@pytest.mark.parametrize("predict", [False, True], ids=["log-lik", "with-predictions"])
def test_resume_after_interrupt_equals_an_uninterrupted_run(tmp_path, predict):
    model, ys, times, log_lik = damage_problem()
    if predict:
        log_lik = with_predictions(log_lik)
    settings = {"num_particles": 50, "seed": 11, "ess_threshold": 0.8}
    uninterrupted = run_filter(model, ys, times, log_lik, **settings)

    calls = []

    def interrupted_at_5(state, y, t):
        calls.append(t)
        if t == 5 and calls.count(5) == 1:
            raise Interrupted
        return log_lik(state, y, t)

    checkpoint = tmp_path / "filter.ckpt"
    with pytest.raises(Interrupted):
        run_filter(model, ys, times, interrupted_at_5, checkpoint_path=checkpoint, **settings)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["filter.ckpt"]  # no temp files

    resumed = run_filter(model, ys, times, interrupted_at_5, checkpoint_path=checkpoint, **settings)
    assert calls == [0, 1, 2, 3, 4, 5] + list(range(5, len(times)))  # 0-4 were not redone
    assert_same(resumed, uninterrupted)
    # a finished checkpoint resumes straight to the finished result
    assert_same(run_filter(model, ys, times, log_lik, checkpoint_path=checkpoint, **settings),
                uninterrupted)


def test_checkpoint_of_another_run_is_refused(tmp_path):
    model, ys, times, log_lik = damage_problem()
    checkpoint = tmp_path / "filter.ckpt"
    run_filter(model, ys[:3], times[:3], log_lik, num_particles=20, seed=0, checkpoint_path=checkpoint)
    with pytest.raises(ConfigError, match=r"different 'seed' \(0 != 1\)"):
        run_filter(model, ys[:3], times[:3], log_lik, num_particles=20, seed=1, checkpoint_path=checkpoint)
    payload = torch.load(checkpoint, weights_only=True)
    torch.save({**payload, "format": "probrul-sir-checkpoint-1"}, checkpoint)
    with pytest.raises(DataError, match=r"format 'probrul-sir-checkpoint-1', this probrul reads "
                       r"'probrul-sir-checkpoint-2'; delete it"):
        run_filter(model, ys[:3], times[:3], log_lik, num_particles=20, seed=0, checkpoint_path=checkpoint)
    checkpoint.write_bytes(b"not a checkpoint")
    with pytest.raises(DataError, match="cannot read filter checkpoint"):
        run_filter(model, ys[:3], times[:3], log_lik, num_particles=20, seed=0, checkpoint_path=checkpoint)


def test_diagnostics_see_a_collapse_that_the_ess_does_not():
    """Issue 17: every particle clamped to the width cap, a likelihood that cannot tell them
    apart. The weight ESS (before resampling) stays N; the distinct values and the bound share
    show the collapse, and the flags name the snapshots."""
    cap = 150.0
    start = {"initial_width_um": {"dist": "Uniform", "low": 10.0, "high": 20.0}}
    model = DamageStateModel(max_width_um=cap, priors=start)
    times = np.arange(0.0, 1000.0, 25.0)
    flat = lambda state, y, t: torch.zeros(len(state["width_um"]), dtype=torch.float64)  # noqa: E731
    result = run_filter(model, [None] * len(times), times, flat, num_particles=50, seed=0)
    np.testing.assert_allclose(result.ess, 50.0)
    assert not result.resampled.any()
    diag = smc.particle_diagnostics(result, model.state_bounds, sites=["width_um", "width_rate"])
    assert diag.sites == ("width_um", "width_rate") and diag.collapse_max == 5
    width = result.particles["width_um"]
    all_capped = (width == cap).all(axis=1)
    assert all_capped[-1] and not all_capped[0]  # the cloud reaches the cap within the run
    np.testing.assert_array_equal(diag.distinct[:, 0] == 1, all_capped)
    np.testing.assert_array_equal(diag.distinct[:, 1], 50)  # the rates stay apart
    np.testing.assert_allclose(diag.bound_fraction[:, 0], (width == cap).mean(axis=1))
    np.testing.assert_array_equal(diag.bound_fraction[:, 1], 0.0)  # no bounds given for rates
    np.testing.assert_array_equal(diag.collapsed, diag.distinct[:, 0] <= 5)
    np.testing.assert_array_equal(diag.at_bound, (width == cap).mean(axis=1) >= 0.5)
    assert diag.collapsed[-1] and diag.at_bound[-1] and not diag.collapsed[0] and not diag.at_bound[0]


def test_diagnostics_count_only_particles_with_weight_and_rows_of_vector_sites():
    model, ys, times, _ = damage_problem()
    flat = lambda state, y, t: torch.zeros(len(state["width_um"]), dtype=torch.float64)  # noqa: E731
    result = run_filter(model, ys, times, flat, num_particles=50, seed=1)
    # one particle keeps all the weight at the last snapshot: a single value, whatever the rest
    log_w = result.log_weights.copy()
    log_w[-1] = -np.inf
    log_w[-1, 7] = 0.0
    lone = dataclasses.replace(result, log_weights=log_w)
    diag = smc.particle_diagnostics(lone, {"width_rate": (0.0, float(result.particles["width_rate"][-1, 7, 1]))})
    assert set(diag.sites) == {"width_um", "depth_um", "width_rate", "depth_rate"}  # stage is an integer
    assert (diag.distinct[-1] == 1).all() and diag.collapsed[-1] and not diag.collapsed[:-1].any()
    j = diag.sites.index("width_rate")
    assert diag.bound_fraction[-1, j] == 1.0 and diag.at_bound[-1]  # any element at a bound counts
    with pytest.raises(ConfigError, match=r"cannot diagnose \['speed'\]"):
        smc.particle_diagnostics(result, {"speed": (0.0, 1.0)})


def test_a_floor_per_site_keeps_only_that_site_spread():
    """``min_log_sd`` as ``{site: floor}``: under a likelihood that collapses both static sites,
    the floored one keeps a spread after each resampling, the other collapses."""

    class TwoStatic:
        def init_particles(self, n):
            return {"a": torch.exp(torch.randn(n, dtype=torch.float64)),
                    "b": torch.exp(torch.randn(n, dtype=torch.float64))}

        def transition(self, state, dt_min, t):
            return dict(state)

    def sharp(state, y, t):
        return -200.0 * (torch.log(state["a"]) ** 2 + torch.log(state["b"]) ** 2)

    result = run_filter(TwoStatic(), [None] * 30, np.arange(30.0), log_likelihood=sharp, num_particles=200,
                        seed=0, ess_threshold=1.0, regularize=("a", "b"), shrinkage=0.95, min_log_sd={"a": 0.2})
    sd = {site: np.log(result.particles[site][-1]).std() for site in ("a", "b")}
    assert sd["a"] > 0.04 and sd["b"] < 0.01, sd
