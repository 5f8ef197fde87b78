"""Sequential importance resampling (SIR) filter: Algorithm 1 of the paper, model-agnostic.

    prior draws --(transition, eq. 14)--> particles at snapshot t
        --(log_likelihood vs. observation t, eq. 15/16)--> weights --(ESS < threshold N?)-->
        systematic resampling (the inverse-CDF step 4 of Algorithm 1) --> next snapshot

The filter knows nothing of bearings. A model is any object with the two methods of
:class:`ParticleModel` (protocol, not inheritance, like pyro ``infer/smcfilter.py``); the
likelihood is a callable, so the simulator-based likelihood of eqs. 15-16 plugs in unchanged.
Unlike pyro's ``SMCFilter`` it records, per snapshot, the effective sample size, the
log-evidence increment ``log sum_i w_{t-1,i} p(y_t | x_t^i)`` (the log mean of the unnormalised
weights right after a resampling), whether it resampled and each particle's ancestor, so that
lineages (trajectories) can be traced back from the last snapshot; :func:`particle_diagnostics`
counts, per snapshot, what the weight ESS cannot see: distinct particle values and particles at a
bound the model enforces (a cloud clamped to a damage cap keeps an ESS near N). A likelihood
may also return what it predicted for each particle (e.g. simulated summaries); those are
resampled with the particles, so the posterior predictive needs no second simulation.

The likelihood can be the model's own Pyro observation site: a model with an ``observe`` method
(:class:`ObservedParticleModel`) declares ``pyro.factor`` or ``pyro.sample(..., obs=y)`` sites,
and ``run_filter`` without a ``log_likelihood`` weighs with their log-probabilities, read from a
Pyro trace (:func:`observation_log_likelihood`). ``pyro.infer`` tools running the same model
then see the same likelihood; a test runs a toy model under ``pyro.infer.SMCFilter`` too.

Randomness comes from torch's global generator, but inside ``torch.random.fork_rng`` with the
filter's own saved state: the caller's stream is untouched, the same seed gives the same
numbers, and the generator state is part of the checkpoint. A likelihood that draws random
numbers must take them from torch's global generator to stay reproducible.

Checkpoints: with ``checkpoint_path`` the filter writes its state (particles, log-weights,
generator state, history including the ancestry, next snapshot index) atomically after every
snapshot, and a run given an existing checkpoint resumes after its last completed snapshot,
giving the same numbers as an uninterrupted run. A finished run's checkpoint resumes to the
finished result. The caller must pass the same observations; the checkpoint checks times,
particle count, seed and threshold.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple, Protocol

import numpy as np
import pyro.poutine as poutine
import torch

from probrul.atomic import atomic_path
from probrul.errors import CalibrationError, ConfigError, DataError

# 2: the history holds the ancestry and the proposals' log-likelihoods.
_CHECKPOINT_FORMAT = "probrul-sir-checkpoint-2"


class ParticleModel(Protocol):
    """What the filter needs from a state-space model; states are dicts of tensors (N, ...)."""

    def init_particles(self, num_particles: int) -> dict[str, torch.Tensor]:
        """Prior draws of the state at the first snapshot, each tensor of shape (N, ...)."""

    def transition(
        self, state: Mapping[str, torch.Tensor], dt_min: float, t: int
    ) -> dict[str, torch.Tensor]:
        """Propagate every particle from snapshot t-1 to snapshot t, ``dt_min`` minutes later."""


class ObservedParticleModel(ParticleModel, Protocol):
    """A :class:`ParticleModel` whose measurement is a Pyro observation site of the same model."""

    def observe(self, state: Mapping[str, torch.Tensor], observation: Any, t: int) -> Any:
        """Observation sites of snapshot t for every particle: ``pyro.factor`` or
        ``pyro.sample(..., obs=observation)`` with batch shape (N,) or (N, ...). May return what
        it predicted for each particle, (N, ...), or None."""


#: ``log_likelihood(state, observation, step_index) -> (N,)`` log p(y_t | x_t^i), -inf allowed;
#: or ``-> ((N,), (N, ...))``: the log-likelihood and what it predicted for each particle (e.g.
#: simulated summaries), which the filter then keeps, resampled, as ``FilterResult.predicted``.
LogLikelihood = Callable[[Mapping[str, torch.Tensor], Any, int], Any]


class StepSummary(NamedTuple):
    """What the filter passes to ``callback`` after each snapshot."""

    step: int
    time_min: float
    ess: float
    log_evidence_increment: float
    resampled: bool


@dataclass(frozen=True)
class FilterResult:
    """History of one filter run over T snapshots with N particles.

    Attributes:
        times_min: snapshot times (min), shape (T,).
        particles: state name -> values after resampling, shape (T, N, ...).
        log_weights: normalised log-weights of ``particles``, shape (T, N); log(1/N) where
            the step resampled.
        log_likelihood: log p(y_t | particle), aligned with ``particles``, shape (T, N).
        ess: effective sample size 1 / sum w^2 of the updated weights at step t, before that
            step's resampling, shape (T,). It measures the weights alone: a likelihood that
            cannot tell the particles apart gives ESS near N even when every particle holds the
            same state; :func:`particle_diagnostics` counts the distinct values.
        log_evidence_increments: log p(y_t | y_{<t}) estimates, shape (T,).
        resampled: whether step t resampled, shape (T,), bool.
        ancestors: ``particles[t][i]`` descends from ``particles[t - 1][ancestors[t, i]]``,
            shape (T, N), int64: the resampling index of step t, the identity where it did not
            resample. Row 0 indexes the prior draws, which are not kept.
        proposal_log_likelihood: log p(y_t | x~_t^j) of the propagated particles before
            reweighting and resampling, shape (T, N); x~_t^j is the child of
            ``particles[t - 1][j]`` (of prior draw j at t = 0).
        seed, ess_threshold: the run's settings.
        predicted: what the likelihood predicted for ``particles``, shape (T, N, ...), or
            None if it returned log-likelihoods alone.
    """

    times_min: np.ndarray
    particles: dict[str, np.ndarray]
    log_weights: np.ndarray
    log_likelihood: np.ndarray
    ess: np.ndarray
    log_evidence_increments: np.ndarray
    resampled: np.ndarray
    ancestors: np.ndarray
    proposal_log_likelihood: np.ndarray
    seed: int
    ess_threshold: float
    predicted: np.ndarray | None = None

    @property
    def num_particles(self) -> int:
        return self.log_weights.shape[1]

    @property
    def log_evidence(self) -> float:
        """Estimate of log p(y_1, ..., y_T), the sum of the increments."""
        return float(self.log_evidence_increments.sum())

    @property
    def weights(self) -> np.ndarray:
        """Normalised weights of ``particles``, shape (T, N)."""
        return np.exp(self.log_weights)

    @property
    def one_step_log_likelihood(self) -> np.ndarray:
        """Each proposal's share of the one-step-ahead predictive density, shape (T, N).

        ``log p(y_t | x~_t^j) + log(N w_{t-1,j})``, with w_{t-1,j} the weight of the proposal's
        parent (1/N at t = 0): the log-mean-exp over j is ``log_evidence_increments[t]``, the
        estimate of log p(y_t | y_{<t}), to rounding. Not resampled, so j is not ``particles[t]``'s
        row j; -inf for the children of zero-weight parents.
        """
        prior = np.full_like(self.log_weights, -math.log(self.num_particles))
        prior[1:] = self.log_weights[:-1]
        return self.proposal_log_likelihood + prior + math.log(self.num_particles)

    def lineages(self, final: np.ndarray) -> np.ndarray:
        """Row indices (T, M) of the ancestral lineages of ``particles[T - 1][final]``, (M,).

        ``particles[t][lineages[t, m]]`` is lineage m at snapshot t: one trajectory of the
        filter, ending in ``final[m]``.
        """
        rows = np.empty((len(self.times_min), len(final)), dtype=np.int64)
        rows[-1] = final
        for t in range(len(self.times_min) - 1, 0, -1):
            rows[t - 1] = self.ancestors[t][rows[t]]
        return rows

    def weighted_mean(self, name: str) -> np.ndarray:
        """Filtered posterior mean of state ``name`` per snapshot, shape (T, ...)."""
        values = self.particles[name]
        w = self.weights.reshape(self.weights.shape + (1,) * (values.ndim - 2))
        return (w * values).sum(axis=1)


#: A snapshot is flagged ``collapsed`` when some diagnosed site holds at most
#: ``max(1, COLLAPSE_FRACTION * N)`` distinct values among the particles that carry weight.
COLLAPSE_FRACTION = 0.1
#: A snapshot is flagged ``at_bound`` when at least this posterior share of the particles sits at
#: (or beyond) a hard bound of some site: a cap the transition clamps to, or a clamped prior range.
BOUND_FRACTION = 0.5


@dataclass(frozen=True)
class ParticleDiagnostics:
    """How diverse a filter's particle cloud is at each of T snapshots, over S diagnosed sites.

    Attributes:
        sites: the S diagnosed state sites.
        distinct: (T, S) number of distinct values of each site (rows, for a site with trailing
            axes) among the particles with weight > 0, after the step's resampling and jitter:
            what the posterior draws at t are made of. 1: the cloud is one point in that site.
        bound_fraction: (T, S) posterior share (summed weights) of the particles at or beyond
            a bound of ``bounds`` in that site (any element, for a site with trailing axes).
        collapsed: (T,) some site has ``distinct <= collapse_max``.
        at_bound: (T,) some site has ``bound_fraction >= bound_threshold``.
        collapse_max, bound_threshold: the thresholds used.
    """

    sites: tuple[str, ...]
    distinct: np.ndarray
    bound_fraction: np.ndarray
    collapsed: np.ndarray
    at_bound: np.ndarray
    collapse_max: int
    bound_threshold: float


def particle_diagnostics(
    result: FilterResult,
    bounds: Mapping[str, tuple[float, float]] | None = None,
    *,
    sites: Sequence[str] | None = None,
    collapse_fraction: float = COLLAPSE_FRACTION,
    bound_fraction: float = BOUND_FRACTION,
) -> ParticleDiagnostics:
    """Distinct values and bound hits of ``result``'s particles per snapshot (:class:`ParticleDiagnostics`).

    The weight ESS (``result.ess``) cannot see a cloud that collapsed while its weights stayed
    even, e.g. every particle clamped to a damage cap, where the likelihood no longer tells them
    apart. This counts what the weights do not.

    Args:
        result: a finished filter run.
        bounds: site -> (low, high) that the model enforces (caps, clamped prior ranges); a
            value within a relative 1e-9 of a bound, or beyond it, is at the bound. Sites not
            given have none; either end may be +-inf.
        sites: the sites to diagnose; default every floating-point state site. Pass the sites
            that should stay diverse (a filter's jittered sites): a deterministic state that is
            constant by design (a change counter) would read as collapsed.
        collapse_fraction, bound_fraction: the thresholds of the flags (see the module constants).

    Raises:
        ConfigError: a site or bound that is not a state of ``result``.
    """
    if sites is None:
        sites = [name for name, v in result.particles.items() if np.issubdtype(v.dtype, np.floating)]
    sites = tuple(sites)
    bounds = dict(bounds or {})
    unknown = sorted((set(sites) | set(bounds)) - set(result.particles))
    if unknown:
        raise ConfigError(f"cannot diagnose {unknown}: the filter's states are {sorted(result.particles)}")
    weights = result.weights
    n_steps, n = weights.shape
    distinct = np.zeros((n_steps, len(sites)), dtype=np.int64)
    at = np.zeros((n_steps, len(sites)), dtype=np.float64)
    for j, site in enumerate(sites):
        values = result.particles[site].reshape(n_steps, n, -1)
        low, high = bounds.get(site, (-math.inf, math.inf))
        hit = np.zeros((n_steps, n), dtype=bool)
        if math.isfinite(high):
            hit |= (values >= high - 1e-9 * max(1.0, abs(high))).any(axis=-1)
        if math.isfinite(low):
            hit |= (values <= low + 1e-9 * max(1.0, abs(low))).any(axis=-1)
        at[:, j] = np.where(hit, weights, 0.0).sum(axis=1)
        for t in range(n_steps):
            alive = values[t][weights[t] > 0]
            distinct[t, j] = len(np.unique(alive, axis=0))
    collapse_max = max(1, int(collapse_fraction * n))
    return ParticleDiagnostics(
        sites=sites,
        distinct=distinct,
        bound_fraction=at,
        collapsed=(distinct <= collapse_max).any(axis=1),
        at_bound=(at >= bound_fraction).any(axis=1),
        collapse_max=collapse_max,
        bound_threshold=float(bound_fraction),
    )


def systematic_resample(weights: torch.Tensor, u: float) -> torch.Tensor:
    """Ancestor indices (N,) for normalised ``weights`` (N,) and one offset u in [0, 1).

    Inverse-CDF lookup at the N evenly spaced points (u + i) / N, as step 4 of Algorithm 1
    but with one shared uniform, which has lower variance than N independent ones. A
    zero-weight particle is never chosen.
    """
    n = weights.shape[0]
    cdf = torch.cumsum(weights.to(torch.float64), 0)
    cdf = cdf / cdf[-1]  # rounding must not leave the last point beyond the CDF
    points = (u + torch.arange(n, dtype=torch.float64)) / n
    return torch.searchsorted(cdf, points, right=True).clamp_(max=n - 1)


def observation_log_likelihood(model: ObservedParticleModel) -> LogLikelihood:
    """The :data:`LogLikelihood` of ``model.observe``'s observation sites.

    Traces ``model.observe(state, y_t, t)`` with ``pyro.poutine.trace`` and sums, per particle,
    the log-probabilities of its observed sample sites (``pyro.factor`` included,
    ``pyro.deterministic`` not): the filter weighs with what ``pyro.infer`` sees in the model.
    Returns ``(N,)`` log-likelihoods, or those and what ``observe`` returned if not None.

    Raises:
        ConfigError: ``model`` has no ``observe`` method; at call time, ``observe`` declared
            no observation site.
    """
    if not callable(getattr(model, "observe", None)):
        raise ConfigError(
            f"{type(model).__name__} has no 'observe' method; pass a log_likelihood or give the "
            "model its observation site"
        )

    def log_likelihood(state, observation, t):
        trace = poutine.trace(model.observe).get_trace(state, observation, t)
        trace.compute_log_prob(site_filter=lambda name, site: _is_observation(site))
        terms = [_per_particle(site["log_prob"])
                 for site in trace.nodes.values() if _is_observation(site)]
        if not terms:
            raise ConfigError(
                f"{type(model).__name__}.observe declared no observation site at snapshot {t}"
            )
        predicted = trace.nodes["_RETURN"]["value"]
        ll = sum(terms[1:], terms[0])
        return ll if predicted is None else (ll, predicted)

    return log_likelihood


def _is_observation(site: dict) -> bool:
    return (site["type"] == "sample" and site["is_observed"]
            and not site["infer"].get("_deterministic", False))


def _per_particle(log_prob: torch.Tensor) -> torch.Tensor:
    """(N, ...) site log-probabilities summed to (N,), as ``pyro.infer.SMCFilter`` does."""
    return log_prob.reshape(log_prob.shape[0], -1).sum(-1) if log_prob.ndim > 1 else log_prob


def run_filter(
    model: ParticleModel,
    observations: Sequence[Any],
    times_min: Sequence[float],
    log_likelihood: LogLikelihood | None = None,
    *,
    num_particles: int,
    seed: int,
    ess_threshold: float = 0.5,
    checkpoint_path: str | os.PathLike | None = None,
    callback: Callable[[StepSummary], None] | None = None,
    regularize: Sequence[str] = (),
    shrinkage: float = 0.98,
    min_log_sd: float | Mapping[str, float] = 0.0,
) -> FilterResult:
    """Filter ``observations`` (one per snapshot) through ``model``; see the module docstring.

    Args:
        model: a :class:`ParticleModel`, e.g. ``probrul.models.damage.DamageStateModel``; an
            :class:`ObservedParticleModel` if ``log_likelihood`` is None.
        observations: T observations; ``observations[t]`` goes to ``log_likelihood``.
        times_min: the T snapshot times (min), strictly increasing.
        log_likelihood: ``(state, observations[t], t) -> (N,)`` log-likelihoods; default the
            model's observation sites (:func:`observation_log_likelihood`).
        num_particles: N >= 2.
        seed: seeds the filter's random stream.
        ess_threshold: resample when ESS < ``ess_threshold * N``; in [0, 1]. 1 resamples at
            every step with unequal weights, as Algorithm 1; 0 never resamples.
        checkpoint_path: where to checkpoint after each snapshot and resume from.
        callback: called with a :class:`StepSummary` after each snapshot.
        regularize: positive state sites to jitter after each resampling with the kernel
            shrinkage of Liu & West (2001) in log space: ``z <- a z + (1 - a) mean(z) +
            sqrt(1 - a^2) sd(z) eps``, which keeps the cloud's mean and variance while giving
            copies of one ancestor distinct values. Without it a sharp likelihood leaves static
            parameters (growth rates) on a handful of values that nothing moves again.
        shrinkage: a of that kernel, in (0, 1]; 1 switches the jitter off.
        min_log_sd: floor on sd(z) in that kernel, so a cloud that collapsed onto one ancestor
            (ESS near 1) spreads again instead of staying a single point; one number for
            every site of ``regularize``, or ``{site: floor}`` (a site not named: 0).

    Raises:
        ConfigError: bad arguments, no likelihood (neither given nor ``model.observe``), or
            a checkpoint written by a different run.
        DataError: a checkpoint that cannot be read.
        CalibrationError: every weight collapsed, or the likelihood returned NaN, +inf or
            the wrong shape; the message names the snapshot index and time.
    """
    times = _check_arguments(observations, times_min, num_particles, ess_threshold)
    if not 0.0 < shrinkage <= 1.0:
        raise ConfigError(f"'shrinkage' must lie in (0, 1], was {shrinkage!r}")
    if log_likelihood is None:
        log_likelihood = observation_log_likelihood(model)
    fingerprint = {
        "regularize": sorted(regularize),
        "shrinkage": float(shrinkage),
        "min_log_sd": _site_floors(regularize, min_log_sd) if isinstance(min_log_sd, Mapping) else float(min_log_sd),
        "num_particles": int(num_particles),
        "seed": int(seed),
        "ess_threshold": float(ess_threshold),
        "times_min": [float(t) for t in times],
    }
    path = None if checkpoint_path is None else Path(checkpoint_path)
    if path is not None and path.exists():
        run = _load_checkpoint(path, fingerprint)
    else:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            rng_state = torch.get_rng_state()
        run = {"next_step": 0, "state": None, "log_weights": None, "rng_state": rng_state,
               "history": {"particles": {}, "log_weights": [], "log_likelihood": [], "ess": [],
                           "log_evidence_increments": [], "resampled": [], "predicted": [],
                           "ancestors": [], "proposal_log_likelihood": []}}

    n = int(num_particles)
    floors = _site_floors(regularize, min_log_sd)
    state, log_w, hist = run["state"], run["log_weights"], run["history"]
    rng_state = run["rng_state"]
    for k in range(run["next_step"], len(times)):
        with torch.random.fork_rng(devices=[]):
            torch.set_rng_state(rng_state)
            if k == 0:
                state = dict(model.init_particles(n))
                log_w = torch.full((n,), -math.log(n), dtype=torch.float64)
            else:
                state = dict(model.transition(state, float(times[k] - times[k - 1]), k))
            ll, predicted = _checked_log_likelihood(
                log_likelihood(state, observations[k], k), n, k, times[k], hist["predicted"]
            )
            unnormalised = log_w + ll
            increment = torch.logsumexp(unnormalised, 0)
            if not torch.isfinite(increment):
                raise CalibrationError(_collapse_message(ll, k, times[k]))
            log_w = unnormalised - increment
            ess = float(1.0 / torch.exp(2.0 * log_w).sum())
            resampled = ess < ess_threshold * n
            idx = torch.arange(n)  # ancestry of a step that does not resample
            if resampled:
                idx = systematic_resample(torch.exp(log_w), float(torch.rand((), dtype=torch.float64)))
                state = {name: value[idx] for name, value in state.items()}
                state = _liu_west(state, floors, shrinkage)
                predicted = None if predicted is None else predicted[idx]
                log_w = torch.full((n,), -math.log(n), dtype=torch.float64)
            rng_state = torch.get_rng_state()

        for name, value in state.items():
            hist["particles"].setdefault(name, []).append(value.detach().clone())
        hist["log_weights"].append(log_w.clone())
        hist["log_likelihood"].append(ll[idx])
        hist["proposal_log_likelihood"].append(ll.clone())
        hist["ancestors"].append(idx.clone())
        if predicted is not None:
            hist["predicted"].append(predicted.clone())
        hist["ess"].append(ess)
        hist["log_evidence_increments"].append(float(increment))
        hist["resampled"].append(bool(resampled))
        if path is not None:
            _save_checkpoint(path, fingerprint, k + 1, state, log_w, rng_state, hist)
        if callback is not None:
            callback(StepSummary(k, float(times[k]), ess, float(increment), bool(resampled)))

    return FilterResult(
        times_min=times,
        particles={name: torch.stack(v).numpy() for name, v in hist["particles"].items()},
        log_weights=torch.stack(hist["log_weights"]).numpy(),
        log_likelihood=torch.stack(hist["log_likelihood"]).numpy(),
        ess=np.asarray(hist["ess"], dtype=np.float64),
        log_evidence_increments=np.asarray(hist["log_evidence_increments"], dtype=np.float64),
        resampled=np.asarray(hist["resampled"], dtype=bool),
        ancestors=torch.stack(hist["ancestors"]).numpy(),
        proposal_log_likelihood=torch.stack(hist["proposal_log_likelihood"]).numpy(),
        seed=int(seed),
        ess_threshold=float(ess_threshold),
        predicted=torch.stack(hist["predicted"]).numpy() if hist["predicted"] else None,
    )


def _site_floors(sites: Sequence[str], min_sd: float | Mapping[str, float]) -> dict[str, float]:
    """``{site: floor}`` of ``run_filter``'s ``min_log_sd`` over the regularized ``sites``."""
    if isinstance(min_sd, Mapping):
        return {site: float(min_sd.get(site, 0.0)) for site in sites}
    return {site: float(min_sd) for site in sites}


def _liu_west(state: dict, floors: Mapping[str, float], a: float) -> dict:
    """Kernel-shrinkage jitter of the positive sites of ``floors`` ({site: floor of sd}) in log
    space (see ``run_filter``)."""
    out = dict(state)
    for site, floor in floors.items():
        if site not in state:
            raise ConfigError(f"cannot regularize {site!r}: the state has {sorted(state)}")
        z = torch.log(state[site].to(torch.float64))
        mean, sd = z.mean(0, keepdim=True), z.std(0, keepdim=True).clamp(min=floor)
        z = a * z + (1.0 - a) * mean + math.sqrt(1.0 - a * a) * sd * torch.randn_like(z)
        out[site] = torch.exp(z).to(state[site].dtype)
    return out


def _check_arguments(observations, times_min, num_particles, ess_threshold) -> np.ndarray:
    times = np.asarray(times_min, dtype=np.float64)
    if times.ndim != 1 or times.size == 0:
        raise ConfigError(f"'times_min' must be a non-empty 1-D sequence, had shape {times.shape}")
    if not np.isfinite(times).all() or (np.diff(times) <= 0).any():
        raise ConfigError("'times_min' must be finite and strictly increasing (minutes)")
    if len(observations) != times.size:
        raise ConfigError(
            f"got {len(observations)} observations for {times.size} snapshot times; "
            "pass one observation per time"
        )
    if isinstance(num_particles, bool) or not isinstance(num_particles, int) or num_particles < 2:
        raise ConfigError(f"'num_particles' must be an integer >= 2, was {num_particles!r}")
    if not (isinstance(ess_threshold, (int, float)) and 0.0 <= ess_threshold <= 1.0):
        raise ConfigError(f"'ess_threshold' must lie in [0, 1], was {ess_threshold!r}")
    return times


def _checked_log_likelihood(values, n: int, k: int, t: float, earlier: list):
    """(log-likelihood (N,), predictions (N, ...) or None), checked; ``earlier`` predictions."""
    where = f"at snapshot {k} (t = {t:g} min)"
    predicted = None
    if isinstance(values, tuple):
        values, predicted = values
        predicted = torch.as_tensor(predicted, dtype=torch.float64)
        if predicted.ndim == 0 or predicted.shape[0] != n or (
            earlier and predicted.shape != earlier[0].shape
        ):
            expected = tuple(earlier[0].shape) if earlier else f"({n}, ...)"
            raise CalibrationError(
                f"log_likelihood predicted shape {tuple(predicted.shape)} {where}; "
                f"expected {expected}, one row per particle, the same at every snapshot"
            )
    if k > 0 and (predicted is None) == bool(earlier):
        raise CalibrationError(
            f"log_likelihood {where} must return predictions at every snapshot or at none"
        )
    ll = torch.as_tensor(values, dtype=torch.float64)
    if ll.shape != (n,):
        raise CalibrationError(
            f"log_likelihood returned shape {tuple(ll.shape)} {where}; expected ({n},), "
            "one value per particle"
        )
    bad = torch.isnan(ll) | (ll == math.inf)
    if bad.any():
        raise CalibrationError(
            f"log-likelihood is NaN or +inf for {int(bad.sum())} of {n} particles {where}: "
            "the likelihood must return a finite number or -inf for every particle"
        )
    return ll, predicted


def _collapse_message(ll: torch.Tensor, k: int, t: float) -> str:
    where = f"at snapshot {k} (t = {t:g} min)"
    if bool(torch.isneginf(ll).all()):
        who = "every particle's log-likelihood is -inf"
    else:
        who = "every particle that still carries weight has log-likelihood -inf"
    return (
        f"{who} {where}: the observation lies outside every simulated band; "
        "widen the priors or the model-form variance (eq. 16)"
    )


def _save_checkpoint(path, fingerprint, next_step, state, log_w, rng_state, hist) -> None:
    payload = {
        "format": _CHECKPOINT_FORMAT,
        "fingerprint": fingerprint,
        "next_step": next_step,
        "state": state,
        "log_weights": log_w,
        "rng_state": rng_state,
        "history": hist,
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def _load_checkpoint(path: Path, fingerprint: dict) -> dict:
    try:
        payload = torch.load(path, weights_only=True)
    except Exception as err:  # torch raises several types for truncated or foreign files
        raise DataError(
            f"cannot read filter checkpoint {path}: {err}; delete it to start afresh"
        ) from None
    stored_format = payload.get("format") if isinstance(payload, dict) else None
    if stored_format != _CHECKPOINT_FORMAT:
        if isinstance(stored_format, str) and stored_format.startswith("probrul-sir-checkpoint-"):
            raise DataError(
                f"{path} is a filter checkpoint of format {stored_format!r}, this probrul reads "
                f"{_CHECKPOINT_FORMAT!r}; delete it to start afresh"
            )
        raise DataError(f"{path} is not a probrul filter checkpoint; delete it or pass another path")
    for key, value in fingerprint.items():
        stored = payload["fingerprint"].get(key)
        if stored != value:
            shown = "" if key == "times_min" else f" ({stored!r} != {value!r})"
            raise ConfigError(
                f"checkpoint {path} was written by a run with a different {key!r}{shown}; "
                "pass another checkpoint path or delete it"
            )
    return payload
