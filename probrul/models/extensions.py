"""Model extensions for criticism: variants of the base model (eqs. 6-16), each with its own priors.

The base model (``"base"``) is the paper's: a defect on the outer race, the cage turning at the
kinematic speed of eq. 9, the 5-DOF structure of eq. 6, and eq. 14 growth with one rate per
stage. Each extension relaxes one of these, adds static sample sites with their own priors, and
is calibrated by the same SIR filter (the sites become particle states, Liu-West regularized):

=====================  =========================================  ==============================
variant                what changes                               extra sites (default prior)
=====================  =========================================  ==============================
``slip``               cage speed x (1 - s) in eqs. 8-9: BPFO,    ``slip_ratio`` s: Uniform(0,
                       BSF and FTF drop by 1 - s (rolling-element  0.1)
                       slip, or a speed below the nominal one)
``inner_race``         the defect is on the inner race            none
``ball``               the defect is on one rolling element:      none
                       impacts at 2 x BSF, loaded once per cage
                       turn (sidebands at +- FTF)
``extra_resonance``    the sensor reads a housing mode (f_n,      ``resonance_hz``: LogUniform(1e3,
                       zeta) driven by the model's acceleration   1.2e4); ``resonance_damping``:
                                                                  LogUniform(0.01, 0.1), the
                                                                  1-10 % of bolted housing modes
``growth_change``      eq. 14 rates x kappa at change points      ``growth_factor`` kappa of each
                       (after the noise baseline, one expected    change: LogUniform(0.2, 5);
                       per life)                                  change times: a Poisson process
=====================  =========================================  ==============================

Details:

- ``slip``: the cage angle of eq. 8 advances at ``(1 - s) omega_c`` (``cage_speed_factor`` of
  ``probrul.models.dynamics.simulate_batch``). ``jitter`` (a fixed setting, default 0) adds a
  snapshot-to-snapshot random speed deviation: each simulated snapshot draws its factor
  ``1 - s + jitter * N(0, 1)``, which smears the fault lines across snapshots.
- ``extra_resonance``: the accelerometer sits on a part of the housing with a mode of natural
  frequency f_n and damping ratio zeta, base-excited by the simulated acceleration a(t) of each
  channel; it reads the mode's absolute acceleration, the transmissibility
  ``H(s) = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2)`` applied to a (unity below f_n, a
  peak of about 1 / (2 zeta) at f_n, a roll-off above). H is discretised by the bilinear
  transform, prewarped so that the peak stays at f_n, and run as a biquad per snapshot from rest.
- ``growth_change``: the step of eq. 14 from snapshot t-1 to t uses ``K C`` (both rates, both
  stages), K the product of the factors of the changes so far (:class:`GrowthChange`: a single
  static change time is a parameter a particle filter cannot learn, so the change points are a
  jump process). Criticism reads the change time and factor off the tracked width
  (``probrul.inference.criticism.hinge_fit``); times are in the record's minutes.

In a filter (``ExtendedDamageModel(site_walk=...)``) the ``walked`` sites may take a small log
random walk so that a cloud that collapsed before the data carried the effect can still move;
``regularized`` sites join the Liu-West kernel; ``searched`` sites are located by a first,
exploring pass before the scored one (``probrul.inference.criticism.fit_model``).

Variants compose: the truth generator of ``probrul simulate --life --effect`` builds one variant
from several effects with fixed site values (``pyro.poutine.condition``) and runs the same code
the filter runs, so an extension can recover exactly what was hidden.

    >>> variant = get_variant("slip")
    >>> variant.sites, variant.location
    (('slip_ratio',), 'outer')
    >>> sorted(get_variant("growth_change").priors(horizon_min=(0.0, 40.0)))
    ['growth_factor']
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pyro
import pyro.distributions as dist
import torch
from numba import njit, prange

from probrul.errors import ConfigError, SimulationError
from probrul.models.damage import RATE_SITES, DamageStateModel, trajectory
from probrul.models.dynamics import simulate_batch
from probrul.models.priors import Prior, log_uniform, prior_bounds, resolve_priors

F64 = torch.float64


def _uniform(low: float, high: float) -> Prior:
    return dist.Uniform(torch.tensor(low, dtype=F64), torch.tensor(high, dtype=F64))


@dataclass(frozen=True)
class Effect:
    """One departure from the base model; a :class:`ModelVariant` is a tuple of them.

    Subclasses override the hooks they need. ``state`` is a dict of (n,) tensors or arrays, one
    row per simulated particle (or per snapshot of a simulated life).
    """

    name = "effect"
    sites: tuple[str, ...] = ()
    walked: tuple[str, ...] = ()  # sites that may take a log random walk in a filter (site_walk)
    regularized: tuple[str, ...] = ()  # sites the filter's Liu-West kernel may jitter
    searched: tuple[str, ...] = ()  # sites criticism locates by a first, exploring pass
    at_sensor = False  # its postprocess acts on what the sensors read, after a learned rig's path
    # its postprocess is linear and time-invariant on each row from rest (a factor, a filter), so
    # it commutes with a learned rig's path, a convolution (an effect without one does too)
    commutes_with_path = False

    def priors(self, horizon_min: tuple[float, float]) -> dict[str, Prior]:
        """Default priors of the extra sites; ``horizon_min`` = (first, last) snapshot time."""
        return {}

    def location(self) -> str | None:
        """Defect race, or None to keep the configured one."""
        return None

    def cage_speed_factor(self, state: Mapping, rng: np.random.Generator) -> np.ndarray | None:
        """(n,) factors on the cage speed of eq. 9, or None."""
        return None

    def rate_multiplier(self, state: Mapping, time_min: float) -> torch.Tensor | None:
        """(n,) factors on the eq. 14 rates of the step that starts at ``time_min``, or None."""
        return None

    state_sites: tuple[str, ...] = ()  # deterministic state the effect adds (not sample sites)

    def initial(self, like: torch.Tensor) -> dict:
        """Initial values of ``state_sites``, shaped like ``like``."""
        return {}

    def jump(self, state: dict, t: int, times_min: np.ndarray, priors: Mapping[str, Prior], horizon_min) -> dict:
        """Random events at the start of the step from snapshot t-1 to t (sample sites of t)."""
        return state

    def conditioning(self, fixed: Mapping[str, float], times_min: np.ndarray) -> dict:
        """Pyro ``condition`` data that pin this effect to ``fixed`` values (the truth)."""
        return {site: torch.tensor(float(fixed[site]), dtype=F64) for site in self.sites}

    def estimate(self, particles: Mapping[str, np.ndarray], weights: np.ndarray) -> dict:
        """Posterior summary of the effect from the last snapshot's particles (N,) and weights."""
        return {site: float(np.sum(weights * particles[site])) for site in self.sites}

    def postprocess(self, x: np.ndarray, state: Mapping, fs_hz: float, rpm: float | None = None) -> np.ndarray:
        """x (n, ..., 2, n_samples) accelerations (g) -> what the sensor reads; ``rpm``: shaft speed."""
        return x


@dataclass(frozen=True)
class Slip(Effect):
    """Rolling-element slip: cage speed x (1 - ``slip_ratio``), optional per-snapshot jitter."""

    name = "slip"
    sites: tuple[str, ...] = ("slip_ratio",)
    walked: tuple[str, ...] = ("slip_ratio",)
    regularized: tuple[str, ...] = ("slip_ratio",)
    jitter: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.jitter) and 0 <= self.jitter < 0.2):
            raise ConfigError(f"slip jitter must lie in [0, 0.2), was {self.jitter!r}")

    def priors(self, horizon_min):
        return {"slip_ratio": _uniform(0.0, 0.1)}

    def cage_speed_factor(self, state, rng):
        s = _numpy(state["slip_ratio"])
        factor = 1.0 - s
        if self.jitter > 0:
            factor = factor + self.jitter * rng.standard_normal(factor.shape)
        return np.clip(factor, 0.5, 1.5)


@dataclass(frozen=True)
class InnerRace(Effect):
    """The defect is on the inner race (it turns with the shaft; eqs. 11-13 on ``D_i``)."""

    name = "inner_race"

    def location(self):
        return "inner"


@dataclass(frozen=True)
class BallDefect(Effect):
    """The defect is on one rolling element: it meets a race twice per spin (impacts at 2 x BSF)
    and crosses the load zone with the cage (modulated at FTF); ``location="ball"`` of
    ``probrul.models.dynamics``. Its width is capped at pi d / 8 (``probrul.bearings.damage_caps_um``)."""

    name = "ball"

    def location(self):
        return "ball"


@dataclass(frozen=True)
class ExtraResonance(Effect):
    """A base-excited housing mode between the structure of eq. 6 and the sensor."""

    name = "extra_resonance"
    sites: tuple[str, ...] = ("resonance_hz", "resonance_damping")
    walked: tuple[str, ...] = ("resonance_hz", "resonance_damping")
    regularized: tuple[str, ...] = ("resonance_hz", "resonance_damping")
    # A weak early signal lets a larger defect mimic a mode, so the filter must search f_n.
    searched: tuple[str, ...] = ("resonance_hz", "resonance_damping")
    commutes_with_path = True

    def priors(self, horizon_min):
        return {"resonance_hz": log_uniform(1000.0, 12000.0), "resonance_damping": log_uniform(0.01, 0.1)}

    def postprocess(self, x, state, fs_hz, rpm=None):
        f = _numpy(state["resonance_hz"])
        zeta = _numpy(state["resonance_damping"])
        return base_excited_response(x, f, zeta, fs_hz)


@dataclass(frozen=True)
class GrowthChange(Effect):
    """Change points of the eq. 14 growth rates: at random times they multiply by a factor.

    A filter cannot learn a single change time as a static parameter: its particles drift
    onto one early change (paid for by a slightly lower initial rate) and have no change left
    when the data show one. So the variant is a jump process: at each step after the noise
    baseline, with probability ``1 - exp(-h dt)``, the rates multiply by a factor drawn from
    the ``growth_factor`` prior; h is ``changes_per_life`` over the horizon (default one change
    expected). The state carries the cumulative ``growth_multiplier`` and the time and factor
    of the largest change so far (``change_time_min``, ``change_factor``; inf and 1 before any).
    The estimate is the largest change: its time and (geometric mean) factor over the particles
    that made one, the share of those particles, and the mean cumulative multiplier.
    The truth of ``--effect growth_change=TAU,K`` conditions this process on one change, at the
    first step that starts at or after TAU, by K.
    """

    name = "growth_change"
    state_sites: tuple[str, ...] = ("growth_multiplier", "change_time_min", "change_factor")
    changes_per_life: float = 1.0

    def priors(self, horizon_min):
        return {"growth_factor": log_uniform(0.2, 5.0)}

    def initial(self, like: torch.Tensor) -> dict:
        return {
            "growth_multiplier": torch.ones_like(like),
            "change_time_min": torch.full_like(like, math.inf),
            "change_factor": torch.ones_like(like),
        }

    def jump(self, state, t, times_min, priors, horizon_min) -> dict:
        """The change (or not) at the start of the step from snapshot t-1 to t."""
        start, p = _event_probability(times_min, t, horizon_min, self.changes_per_life)
        mult = state["growth_multiplier"]
        changed = pyro.sample(f"growth_change_{t}", dist.Bernoulli(torch.full_like(mult, p))) > 0
        factor = pyro.sample(f"growth_factor_{t}", priors["growth_factor"].expand(mult.shape))
        larger = changed & (factor.log().abs() > state["change_factor"].log().abs())
        return {
            **state,
            "growth_multiplier": torch.where(changed, mult * factor, mult),
            "change_time_min": torch.where(larger, torch.full_like(mult, start), state["change_time_min"]),
            "change_factor": torch.where(larger, factor, state["change_factor"]),
        }

    def rate_multiplier(self, state, time_min):
        return state["growth_multiplier"]

    def conditioning(self, fixed: Mapping[str, float], times_min: np.ndarray) -> dict:
        """Sites that pin one change at TAU by K (``fixed`` holds change_time_min, growth_factor)."""
        out = _one_event(times_min, fixed["change_time_min"], "growth_change")
        for t in range(1, len(times_min)):
            out[f"growth_factor_{t}"] = torch.tensor(float(fixed["growth_factor"]), dtype=F64)
        return out

    def estimate(self, particles: Mapping[str, np.ndarray], weights: np.ndarray) -> dict:
        changed = np.isfinite(particles["change_time_min"])
        share = float(np.sum(weights[changed]))
        tau = float(np.sum(weights[changed] * particles["change_time_min"][changed]) / share) if share > 0 else math.nan
        factor = float(np.exp(np.sum(weights[changed] * np.log(particles["change_factor"][changed])) / share)) if share > 0 else 1.0
        return {
            "change_time_min": tau,
            "growth_factor": factor,
            "growth_multiplier": float(np.sum(weights * particles["growth_multiplier"])),
            "changed_share": share,
        }


def _event_probability(times_min: np.ndarray, t: int, horizon_min, per_life: float) -> tuple[float, float]:
    """(start, p): the step from snapshot t-1 to t starts at ``start`` (min) and holds an event
    of a Poisson process of ``per_life`` events over the horizon with probability p (0 outside)."""
    start, dt = float(times_min[t - 1]), float(times_min[t] - times_min[t - 1])
    first, last = horizon_min
    rate = per_life / max(last - first, 1e-9)
    return start, (1.0 - math.exp(-rate * dt) if first <= start < last else 0.0)


def _one_event(times_min: np.ndarray, tau: float, site: str) -> dict:
    """Bernoulli sites ``<site>_<t>`` of a jump process pinned to one event, at the first step
    that starts at or after ``tau`` (min)."""
    first = int(np.searchsorted(times_min[:-1], tau - 1e-9))
    return {f"{site}_{t}": torch.tensor(float(t - 1 == first), dtype=F64) for t in range(1, len(times_min))}


@dataclass(frozen=True)
class DormantOnset(Effect):
    """No defect until an initiation time, then eq. 14 growth from the initial state.

    Real lives run flat for most of their length and then rise, which an exponential law from
    the first snapshot can only follow with rates too slow for the rise. Here the defect is
    dormant (it neither grows nor sends a signal) until it initiates; the onset is a jump
    process like :class:`GrowthChange`'s, one expected over the horizon after the noise
    baseline. Dormant particles grow at ``DORMANT`` times their rates and their simulated
    defect response is zero (on a learned rig the sensors then read the measured background
    alone; on the paper's rig, white noise alone). State: ``active`` (0/1) and
    ``onset_time_min`` (inf while dormant). The estimate is the onset time over the particles
    that initiated, and their share.
    """

    name = "dormant_onset"
    state_sites: tuple[str, ...] = ("active", "onset_time_min")
    commutes_with_path = True
    onsets_per_life: float = 1.0

    def initial(self, like: torch.Tensor) -> dict:
        return {"active": torch.zeros_like(like), "onset_time_min": torch.full_like(like, math.inf)}

    def jump(self, state, t, times_min, priors, horizon_min) -> dict:
        start, p = _event_probability(times_min, t, horizon_min, self.onsets_per_life)
        active = state["active"]
        onset = pyro.sample(f"onset_{t}", dist.Bernoulli(torch.full_like(active, p))) > 0
        new = onset & (active < 0.5)
        return {
            **state,
            "active": torch.where(new, torch.ones_like(active), active),
            "onset_time_min": torch.where(new, torch.full_like(active, start), state["onset_time_min"]),
        }

    def rate_multiplier(self, state, time_min):
        return torch.where(state["active"] > 0.5, torch.ones_like(state["active"]), torch.full_like(state["active"], DORMANT))

    def postprocess(self, x, state, fs_hz, rpm=None):
        active = _numpy(state["active"]).reshape((-1,) + (1,) * (x.ndim - 1))
        return x * active

    def conditioning(self, fixed, times_min):
        return _one_event(times_min, fixed["onset_time_min"], "onset")

    def estimate(self, particles, weights):
        on = np.isfinite(particles["onset_time_min"])
        share = float(np.sum(weights[on]))
        tau = float(np.sum(weights[on] * particles["onset_time_min"][on]) / share) if share > 0 else math.nan
        return {"onset_time_min": tau, "active_share": share}


DORMANT = 1e-6  # rate factor of a dormant defect: not 0, as the filter divides the rates back out


@dataclass(frozen=True)
class ShaftModulation(Effect):
    """Shaft-synchronous vibration: 1x and 2x lines of unbalance, misalignment or looseness.

    Adds ``shaft_scale (shaft_1x_g sin(2 pi f_r t + phi_1) + shaft_2x_g sin(4 pi f_r t + phi_2))``
    (g) to what the vertical sensor reads, ``shaft_gain_h`` times that to the horizontal one, with f_r the
    shaft rate; phases per row from ``SHAFT_PHASE_SEED`` (the lines' phase is not a summary's
    business). At the sensors, not through a learned rig's defect path (``at_sensor``): that
    path is identified from the impacts' ringing above the shaft harmonics, and its gain at 1x
    and 2x says nothing of how an unbalance force reaches the sensors. The amplitudes at the
    first snapshot are sites, LogUniform(1e-3, 2) g; they grow as exp(``shaft_growth_per_min``
    t) (the state ``shaft_scale``), the looseness a wearing bearing develops (eq. 14's law, on
    the lines), Uniform(0, ln 1000 / the record's span): at most a thousandfold over the
    record, 0 a steady unbalance. The start amplitudes are walked too, so a line that departs
    from that law can still be followed; a walk alone (log-sd 0.03 per sqrt(min)) cannot
    follow a line that grows tenfold in half an hour, and the filter then settles on no line
    at all. The horizontal share is LogUniform(0.1, 10), a decade either way (the sensors are
    off the force's axis).
    """

    name = "shaft_modulation"
    sites: tuple[str, ...] = ("shaft_1x_g", "shaft_2x_g", "shaft_gain_h", "shaft_growth_per_min")
    walked: tuple[str, ...] = ("shaft_1x_g", "shaft_2x_g")
    regularized: tuple[str, ...] = ("shaft_1x_g", "shaft_2x_g", "shaft_gain_h", "shaft_growth_per_min")
    state_sites: tuple[str, ...] = ("shaft_scale",)
    at_sensor = True

    def priors(self, horizon_min):
        span = max(float(horizon_min[1] - horizon_min[0]), 1.0)
        return {"shaft_1x_g": log_uniform(1e-3, 2.0), "shaft_2x_g": log_uniform(1e-3, 2.0),
                "shaft_gain_h": log_uniform(0.1, 10.0), "shaft_growth_per_min": _uniform(0.0, math.log(1e3) / span)}

    def initial(self, like):
        return {"shaft_scale": torch.ones_like(like)}

    def jump(self, state, t, times_min, priors, horizon_min) -> dict:
        """The lines' growth over the step from snapshot t-1 to t."""
        grow = torch.exp(state["shaft_growth_per_min"] * float(times_min[t] - times_min[t - 1]))
        return {**state, "shaft_scale": state["shaft_scale"] * grow}

    def estimate(self, particles, weights):
        out = super().estimate(particles, weights)
        for site, final in (("shaft_1x_g", "shaft_1x_final_g"), ("shaft_2x_g", "shaft_2x_final_g")):
            out[final] = float(np.sum(weights * particles[site] * particles["shaft_scale"]))  # at the last snapshot
        return out

    def postprocess(self, x, state, fs_hz, rpm=None):
        if rpm is None:
            raise SimulationError("shaft_modulation needs the shaft speed (rpm)")
        n = x.shape[-1]
        t = np.arange(n) / fs_hz
        rows = x.shape[0]
        phase = np.random.default_rng(SHAFT_PHASE_SEED).uniform(0, 2 * np.pi, size=(2, rows))
        fr = rpm / 60.0
        scale = _numpy(state["shaft_scale"]) if "shaft_scale" in state else 1.0
        # sin(w t + phi) = cos(phi) sin(w t) + sin(phi) cos(w t): two sines of t, not one per row
        tone = np.zeros((rows, n))
        for harmonic, site in ((1, "shaft_1x_g"), (2, "shaft_2x_g")):
            amp, wt = _numpy(state[site]) * scale, 2 * np.pi * harmonic * fr * t
            tone += np.outer(amp * np.cos(phase[harmonic - 1]), np.sin(wt))
            tone += np.outer(amp * np.sin(phase[harmonic - 1]), np.cos(wt))
        tone = tone.reshape((rows,) + (1,) * (x.ndim - 2) + (n,))
        share = np.ones((rows,) + (1,) * (x.ndim - 3) + (2, 1))
        share[..., 0, :] = _numpy(state["shaft_gain_h"]).reshape((rows,) + (1,) * (x.ndim - 3) + (1,))
        return x + share * tone


SHAFT_PHASE_SEED = 11


EFFECTS: dict[str, type[Effect]] = {
    cls.name: cls
    for cls in (Slip, InnerRace, BallDefect, ExtraResonance, GrowthChange, DormantOnset, ShaftModulation)
}


@dataclass(frozen=True)
class ModelVariant:
    """A named model: the base model plus ``effects`` (none for ``"base"``)."""

    name: str
    effects: tuple[Effect, ...] = ()
    description: str = ""

    @property
    def sites(self) -> tuple[str, ...]:
        """The extra static sample sites, in effect order."""
        return tuple(s for e in self.effects for s in e.sites)

    @property
    def state_sites(self) -> tuple[str, ...]:
        """Deterministic state the effects add (e.g. the growth multiplier)."""
        return tuple(s for e in self.effects for s in e.state_sites)

    def estimate(self, particles: Mapping[str, np.ndarray], weights: np.ndarray) -> dict:
        out: dict = {}
        for e in self.effects:
            out.update(e.estimate(particles, weights))
        return out

    @property
    def walked(self) -> tuple[str, ...]:
        """The extra sites a filter may move by a random walk."""
        return tuple(s for e in self.effects for s in e.walked)

    @property
    def regularized(self) -> tuple[str, ...]:
        """The extra sites the filter's Liu-West kernel may jitter."""
        return tuple(s for e in self.effects for s in e.regularized)

    @property
    def searched(self) -> tuple[str, ...]:
        """The extra sites criticism locates by an exploring first pass."""
        return tuple(s for e in self.effects for s in e.searched)

    @property
    def location(self) -> str:
        """The defect race this variant imposes ("outer" unless an effect moves it)."""
        return next((e.location() for e in self.effects if e.location() is not None), "outer")

    def priors(self, horizon_min: tuple[float, float]) -> dict[str, Prior]:
        out: dict[str, Prior] = {}
        for e in self.effects:
            out.update(e.priors(horizon_min))
        return out

    def cage_speed_factor(self, state: Mapping, rng: np.random.Generator) -> np.ndarray | None:
        factors = [f for e in self.effects if (f := e.cage_speed_factor(state, rng)) is not None]
        return None if not factors else np.prod(np.stack(factors), axis=0)

    def rate_multiplier(self, state: Mapping, time_min: float) -> torch.Tensor | None:
        mults = [m for e in self.effects if (m := e.rate_multiplier(state, time_min)) is not None]
        return None if not mults else torch.stack(mults).prod(0)

    def postprocess(self, x: np.ndarray, state: Mapping, fs_hz: float, rpm: float | None = None) -> np.ndarray:
        for e in self.effects:
            x = e.postprocess(x, state, fs_hz, rpm)
        return x

    def race(self, default: str) -> str:
        """The defect race simulated: the one an effect imposes, else ``default`` (the base
        model's ``location`` setting)."""
        return next((e.location() for e in self.effects if e.location() is not None), default)

    def on_rig(self, rig) -> ModelVariant:
        """This variant seen through a learned rig (``probrul.models.rig.LearnedRig``): its
        effects, :class:`LearnedPath` to the sensors, then the effects that act there."""
        # A defect path identified from the record's excess spectrum carries each channel's
        # level already; only the healthy modes' path leaves the horizontal gain to the data.
        path = LearnedPath(rig=rig) if rig.defect_taps is None else LearnedPath(rig=rig, sites=(), walked=(), regularized=())
        inside = tuple(e for e in self.effects if not e.at_sensor)
        return ModelVariant(self.name, (*inside, path, *(e for e in self.effects if e.at_sensor)), self.description)

    @property
    def kinematic(self) -> bool:
        """Whether an effect changes the fault kinematics per row (``cage_speed_factor``), so
        that one defect's response cannot stand for every particle's."""
        return any(type(e).cage_speed_factor is not Effect.cage_speed_factor for e in self.effects)

    def simulate(self, geometry, state: Mapping, *, location: str, rng: np.random.Generator, fs_hz: float,
                 reference: np.ndarray | None = None, gain: np.ndarray | None = None,
                 response: np.ndarray | None = None, **simulate_kwargs) -> np.ndarray:
        """(N, 2, n_samples) noise-free snapshots in g through this variant: ``simulate_batch`` on
        the variant's race and cage speed, then its sensor path.

        Args:
            state: the variant's extra sites (``sites``), (N,) arrays, one row per snapshot.
            location: the base model's race (see :meth:`race`).
            rng: the stream of the snapshot-to-snapshot speed jitter of ``slip``.
            reference: (T, 2, n_samples) defect-free runs to subtract before the sensor path,
                which then carries the defect response alone (``probrul.models.rig``); row i
                of the batch has reference i mod T (rows run particle-major, T members each).
            gain: (N,) factors on the defect response (needs ``reference``): the linear
                response of ``probrul.inference.calibrate`` (``response = "linear"``).
            response: (T, 2, n_samples) a defect response already simulated and less its
                reference, which then replaces the 5-DOF run; row i takes response i mod T. A
                :attr:`kinematic` variant scales each row's time by its cage speed factor
                (:func:`time_scaled`): the impacts come at the slipped rate, in the same waveform.
            simulate_kwargs: ``simulate_batch``'s damage state, operating point, sampling, sensor.
        """
        if response is not None:
            rows = len(gain) if gain is not None else len(next(iter(state.values())))
            path = None if self.kinematic else self._path_after_commuting()
            if path is not None:
                return self._through_path_once(path, response, rows, gain, state, fs_hz, simulate_kwargs.get("rpm"))
            if self.kinematic:  # row i plays response i mod T at its own speed, read in place
                x = time_scaled(response, np.broadcast_to(self.cage_speed_factor(state, rng), (rows,)))
            else:
                x = np.tile(response, (rows // len(response), 1, 1))
        else:
            factor = self.cage_speed_factor(state, rng) if self.sites else None
            x = simulate_batch(geometry, location=self.race(location), fs_hz=fs_hz, cage_speed_factor=factor,
                               **simulate_kwargs)
            if reference is not None:
                x = (x.reshape(-1, *reference.shape) - reference).reshape(x.shape)
        if gain is not None:
            if reference is None and response is None:
                raise SimulationError("a gain on the defect response needs the defect-free reference runs")
            x *= np.asarray(gain, dtype=x.dtype)[:, None, None]
        return self.postprocess(x, state, fs_hz, simulate_kwargs.get("rpm")) if self.effects else x

    def _path_after_commuting(self) -> int | None:
        """Index of the :class:`LearnedPath` if every effect before it commutes with it, else None."""
        for i, e in enumerate(self.effects):
            if isinstance(e, LearnedPath):
                return i
            if not (e.commutes_with_path or type(e).postprocess is Effect.postprocess):
                return None
        return None

    def _through_path_once(self, at: int, response, rows: int, gain, state, fs_hz, rpm) -> np.ndarray:
        """:meth:`simulate` of a response whose rows differ by a gain and by effects that
        commute with the learned path: the path, the same for every row, carries the T
        responses once (not once per particle: most of an update's time), then the rows get
        their gains and those effects, the same numbers to rounding."""
        path = self.effects[at]
        y = path.through(response)
        if gain is None:
            y = np.tile(y, (rows // len(y), 1, 1))
        else:
            y = (np.asarray(gain, dtype=y.dtype).reshape(-1, len(y), 1, 1) * y).reshape(rows, *y.shape[1:])
        for e in self.effects[:at]:
            y = e.postprocess(y, state, fs_hz, rpm)
        y = path.channel_gains(y, state)
        for e in self.effects[at + 1:]:
            y = e.postprocess(y, state, fs_hz, rpm)
        return y


@dataclass(frozen=True, eq=False)
class LearnedPath(Effect):
    """The learned rig's path from the pedestal to the sensors (``probrul.models.rig.transmit``).

    Healthy data show the path's shape but not how strongly a defect couples into each channel
    (the sensors are off the model's axes), so on the healthy modes' path the horizontal
    channel's gain relative to the vertical is a site, ``channel_gain_h``, LogUniform(0.1, 10) by
    default: a decade either way of the healthy RMS ratio the path already carries. A defect path
    identified from the record's excess spectrum (``rig.defect_taps``) carries each channel's
    level itself and has no site. The simulation must be run with
    ``sensor="pedestal"``; the vertical pedestal acceleration (channel 1) drives both channels.
    """

    name = "learned_path"
    rig: object = None
    sites: tuple[str, ...] = ("channel_gain_h",)
    walked: tuple[str, ...] = ("channel_gain_h",)
    regularized: tuple[str, ...] = ("channel_gain_h",)

    def priors(self, horizon_min):
        return {"channel_gain_h": log_uniform(0.1, 10.0)}

    def postprocess(self, x, state, fs_hz, rpm=None):
        return self.channel_gains(self.through(x), state)

    def through(self, x: np.ndarray) -> np.ndarray:
        """x (..., 2, n_samples) pedestal accelerations -> (..., 2, n_samples) at the sensors."""
        from probrul.models.rig import transmit

        return transmit(x[..., 1, :], self.rig)

    def channel_gains(self, y: np.ndarray, state) -> np.ndarray:
        """y (n, 2, n_samples) with each row's horizontal gain ``channel_gain_h``, if a site."""
        if self.sites:
            y[..., 0, :] *= _numpy(state["channel_gain_h"]).reshape((-1,) + (1,) * (y.ndim - 2))
        return y


VARIANTS: dict[str, ModelVariant] = {
    "base": ModelVariant("base", (), "the paper's model: outer-race defect, eq. 9 kinematics, eq. 14 growth"),
    "slip": ModelVariant("slip", (Slip(),), "rolling-element slip / speed deviation: cage speed x (1 - s)"),
    "inner_race": ModelVariant("inner_race", (InnerRace(),), "the defect on the inner race instead of the outer"),
    "ball": ModelVariant("ball", (BallDefect(),), "a defect on a rolling element: 2 x BSF, modulated at the cage rate"),
    "extra_resonance": ModelVariant(
        "extra_resonance", (ExtraResonance(),), "an extra structural resonance (f_n, zeta) before the sensor"
    ),
    "growth_change": ModelVariant(
        "growth_change", (GrowthChange(),), "a change point tau after which the growth rates multiply by kappa"
    ),
    "dormant_onset": ModelVariant(
        "dormant_onset", (DormantOnset(),), "no defect until an initiation time, then eq. 14 growth"
    ),
    "shaft_modulation": ModelVariant(
        "shaft_modulation", (ShaftModulation(),), "1x and 2x shaft lines: unbalance, misalignment, looseness"
    ),
}
EXTENSIONS = tuple(name for name in VARIANTS if name != "base")


def get_variant(name: str) -> ModelVariant:
    """The registered model variant ``name`` (``"base"`` or one of :data:`EXTENSIONS`), or a
    combination of extensions joined by ``+`` (``"slip+growth_change"``: their effects in turn).

    >>> get_variant("slip+extra_resonance").sites
    ('slip_ratio', 'resonance_hz', 'resonance_damping')
    """
    parts = name.split("+") if isinstance(name, str) else [name]
    for part in parts:
        if part not in VARIANTS:
            raise ConfigError(f"unknown model {part!r}; choose one of {', '.join(VARIANTS)}, or extensions joined by '+'")
    if len(parts) == 1:
        return VARIANTS[name]
    if "base" in parts or len(set(parts)) < len(parts):
        raise ConfigError(f"a combined model joins distinct extensions, not 'base': {name!r}")
    effects = tuple(e for part in parts for e in VARIANTS[part].effects)
    races = {e.location() for e in effects if e.location() is not None}
    if len(races) > 1:
        raise ConfigError(f"{name!r} puts the defect on two races ({', '.join(sorted(races))})")
    return ModelVariant(name, effects, " + ".join(VARIANTS[p].description for p in parts))


def variant_priors(name: str, horizon_min: tuple[float, float] = (0.0, 1000.0)) -> dict[str, Prior]:
    """Default priors of every site of model ``name``: the damage model's and the extension's."""
    from probrul.models.damage import default_priors

    return {**default_priors(), **get_variant(name).priors(horizon_min)}


class ExtendedDamageModel:
    """Eq. 14 (``DamageStateModel``) with a variant's static sites and rate hook.

    Same protocol as ``DamageStateModel`` (``init_particles``, ``transition``, ``model``), so
    the filter and ``simulate_life`` use it unchanged. ``times_min`` are the snapshot times the
    filter will step through (the growth change needs the absolute time of each step); they
    also set the default change-time prior.

    Args:
        variant: a :class:`ModelVariant` or its registered name.
        times_min: (T,) snapshot times (min).
        priors: overrides by site name, for the damage model's sites and the extension's.
        site_walk: log-sd per sqrt(minute) of a random walk on the variant's ``walked`` sites
            (artificial parameter evolution, Liu & West 2001): a filter whose particles
            collapsed onto wrong values before the data carried the effect can still move them.
            0 (default, and what ``simulate_life`` uses) keeps them static, as the prior says.
        held: walked sites that do not walk all the same (a prior placed outside the filter
            holds them).
        filtering: kept for the filter's callers; the effects behave the same either way.
        horizon_min: (first, last) minute of the change-time prior; default the first and last
            of ``times_min``.
        **damage_kwargs: ``noise_scale``, ``rate_walk``, ``ball_diameter_um``, ... of
            ``DamageStateModel``.
    """

    def __init__(
        self,
        variant: ModelVariant | str,
        times_min: Sequence[float],
        priors: Mapping | None = None,
        *,
        site_walk: float = 0.0,
        held: Sequence[str] = (),
        filtering: bool = False,
        horizon_min: tuple[float, float] | None = None,
        **damage_kwargs,
    ) -> None:
        self.filtering = bool(filtering)
        if not (isinstance(site_walk, (int, float)) and math.isfinite(site_walk) and site_walk >= 0):
            raise ConfigError(f"'site_walk' must be a number >= 0, was {site_walk!r}")
        self.site_walk = float(site_walk)
        self.variant = get_variant(variant) if isinstance(variant, str) else variant
        self.walked = tuple(site for site in self.variant.walked if site not in held)
        self.times_min = np.asarray(times_min, dtype=float)
        if self.times_min.ndim != 1 or self.times_min.size == 0:
            raise ConfigError("times_min must be a non-empty 1-D sequence of minutes")
        priors = dict(priors or {})
        own = set(self.variant.priors((0.0, 1.0)))
        extra = {k: priors.pop(k) for k in list(priors) if k in own}
        self.base = DamageStateModel(priors, **damage_kwargs)
        horizon = (float(self.times_min[0]), float(self.times_min[-1])) if horizon_min is None else horizon_min
        self.horizon_min = (float(horizon[0]), float(horizon[1]))
        self._extra_priors = resolve_priors(self.variant.priors(self.horizon_min), extra, nonnegative=True)
        for site, prior in self._extra_priors.items():
            if prior.event_shape != () or tuple(prior.batch_shape) != ():
                raise ConfigError(f"prior {site!r} must be scalar, had batch shape {tuple(prior.batch_shape)}")
        self._bounds = {site: b for site, prior in self.variant.priors(self.horizon_min).items()
                        if site in self.variant.sites and (b := prior_bounds(prior)) is not None}


    @property
    def dims(self) -> dict[str, list[str]]:
        return self.base.dims

    @property
    def coords(self) -> dict[str, list[str]]:
        return self.base.coords

    @property
    def priors(self) -> dict[str, Prior]:
        return {**self.base.priors, **self._extra_priors}

    @property
    def state_bounds(self) -> dict[str, tuple[float, float]]:
        """State -> (low, high) that :meth:`transition` clamps to: the damage caps and the
        default prior ranges of the extra sites."""
        return {**self.base.state_bounds, **self._bounds}

    def global_model(self) -> dict[str, torch.Tensor]:
        params = self.base.global_model()
        for site in self.variant.sites:
            params[site] = pyro.sample(site, self._extra_priors[site])
        return params

    def initial_state(self, params):
        state = self.base.initial_state(params)
        for effect in self.variant.effects:
            state.update(effect.initial(state["width_um"]))
        return state

    def init_particles(self, num_particles: int) -> dict[str, torch.Tensor]:
        with pyro.plate("particles", num_particles):
            return self.initial_state(self.global_model())

    def transition(self, state, dt_min: float, t: int):
        for effect in self.variant.effects:
            state = effect.jump(dict(state), t, self.times_min, self._extra_priors, self.horizon_min)
        mult = self.variant.rate_multiplier(state, float(self.times_min[t - 1]))
        if mult is None:
            out = self.base.transition(state, dt_min, t)
        else:
            scaled = {**state, **{site: state[site] * mult[..., None] for site in RATE_SITES}}
            out = self.base.transition(scaled, dt_min, t)
            out = {**out, **{site: out[site] / mult[..., None] for site in RATE_SITES}}
        if self.site_walk > 0:
            for site in self.walked:
                value = out[site]
                walk = dist.LogNormal(torch.zeros((), dtype=value.dtype), self.site_walk * math.sqrt(dt_min))
                out[site] = value * pyro.sample(f"{site}_walk_{t}", walk.expand(value.shape))
        # The walk and the filter's Liu-West jitter may carry a site out of the range the
        # simulator is built for (a damping ratio above 1 has no meaning): keep each extra site
        # inside the variant's default prior range. Not inside a narrower prior a caller gave
        # (criticism's empirical-Bayes pass): the jitter may still correct a range set too tight.
        for site, bounds in self._bounds.items():
            out[site] = out[site].clamp(*bounds)
        return out

    def model(self, times_min: Sequence[float]) -> dict[str, torch.Tensor]:
        """Pyro model of one trajectory (see ``DamageStateModel.model``), plus the extra sites."""
        times = np.asarray(times_min, dtype=float)
        if times.shape != self.times_min.shape or not np.allclose(times, self.times_min):
            raise ConfigError("ExtendedDamageModel.model must be run at the times it was built with")
        path = trajectory(self, times)
        out = {k: torch.stack([s[k] for s in path]) for k in ("width_um", "depth_um", "stage")}
        out.update({site: path[-1][site] for site in (*RATE_SITES, *self.variant.sites)})
        out.update({site: torch.stack([s[site] for s in path]) for site in self.variant.state_sites})
        return out


# --------------------------------------------------------------------------- effect values


@dataclass(frozen=True)
class EffectSpec:
    """A hidden effect for ``probrul simulate --life --effect``: the variant and its fixed sites."""

    effects: tuple[Effect, ...] = ()
    fixed: dict[str, float] = field(default_factory=dict)

    @property
    def variant(self) -> ModelVariant:
        return ModelVariant("+".join(e.name for e in self.effects) or "base", self.effects)

    def conditioning(self, times_min: np.ndarray) -> dict:
        """Pyro ``condition`` data for every effect's fixed values at these snapshot times."""
        out = {}
        for e in self.effects:
            out.update(e.conditioning(self.fixed, np.asarray(times_min, dtype=float)))
        return out


def parse_effects(items: Sequence[str]) -> EffectSpec:
    """``["slip=0.03", "growth_change=20,3"]`` -> :class:`EffectSpec`; ConfigError naming the item.

    ``slip=S[,J]`` (slip ratio in [0, 0.5), optional per-snapshot jitter sd), ``inner_race=1``
    and ``ball=1`` (0: no effect; not both), ``extra_resonance=F,Z`` (Hz >= 100, damping ratio in
    (0, 0.5)), ``growth_change=TAU,K`` (minute >= 0, factor > 0), ``shaft_modulation=A1,A2[,H[,G]]``
    (g >= 0 at the start; H > 0 the horizontal share, 1 by default; G >= 0 their growth per
    minute, 0 by default); ``probrul simulate --help``
    shows the same.
    """
    effects: list[Effect] = []
    fixed: dict[str, float] = {}
    seen = set()
    for item in items:
        name, sep, text = str(item).partition("=")
        name = name.strip()
        if not sep or name not in EFFECTS:
            raise ConfigError(
                f"--effect {item!r}: write NAME=VALUE with NAME one of {', '.join(EFFECTS)}, e.g. slip=0.03"
            )
        if name in seen:
            raise ConfigError(f"--effect {name} is given twice; give each effect once")
        seen.add(name)
        try:
            values = [float(v) for v in text.split(",") if v.strip()]
        except ValueError:
            raise ConfigError(f"--effect {item!r}: values must be comma-separated numbers") from None
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f"--effect {item!r}: values must be finite")
        want = {"slip": (1, 2), "inner_race": (1, 1), "ball": (1, 1), "extra_resonance": (2, 2),
                "growth_change": (2, 2), "dormant_onset": (1, 1), "shaft_modulation": (2, 4)}[name]
        if not want[0] <= len(values) <= want[1]:
            raise ConfigError(f"--effect {item!r}: {name} takes {want[0]}{'-' + str(want[1]) if want[1] > want[0] else ''} value(s); see --help")
        if name == "slip":
            s, jitter = values[0], (values[1] if len(values) > 1 else 0.0)
            if not 0 <= s < 0.5:
                raise ConfigError(f"--effect {item!r}: the slip ratio must lie in [0, 0.5), was {s:g}")
            effects.append(Slip(jitter=jitter))
            fixed["slip_ratio"] = s
        elif name in ("inner_race", "ball"):
            if values[0] not in (0.0, 1.0):
                where = "the inner race" if name == "inner_race" else "a ball"
                raise ConfigError(f"--effect {item!r}: {name} takes 1 (defect on {where}) or 0 (no effect)")
            if values[0] == 1.0:
                effects.append(InnerRace() if name == "inner_race" else BallDefect())
        elif name == "extra_resonance":
            f, zeta = values
            if not (f >= 100 and 0 < zeta < 0.5):
                raise ConfigError(f"--effect {item!r}: need F >= 100 Hz and 0 < Z < 0.5, were {f:g}, {zeta:g}")
            effects.append(ExtraResonance())
            fixed.update(resonance_hz=f, resonance_damping=zeta)
        elif name == "dormant_onset":
            if not values[0] >= 0:
                raise ConfigError(f"--effect {item!r}: the onset time must be >= 0 min, was {values[0]:g}")
            effects.append(DormantOnset())
            fixed["onset_time_min"] = values[0]
        elif name == "shaft_modulation":
            a1, a2, share, growth = [*values, *(1.0, 0.0)[len(values) - 2:]]
            if not (a1 >= 0 and a2 >= 0 and share > 0 and growth >= 0):
                raise ConfigError(f"--effect {item!r}: the 1x and 2x amplitudes must be >= 0 g, the horizontal "
                                  f"share > 0 and the growth >= 0 per minute, were {values}")
            effects.append(ShaftModulation())
            fixed.update(shaft_1x_g=a1, shaft_2x_g=a2, shaft_gain_h=share, shaft_growth_per_min=growth)
        else:
            tau, kappa = values
            if not (tau >= 0 and kappa > 0):
                raise ConfigError(f"--effect {item!r}: need TAU >= 0 min and K > 0, were {tau:g}, {kappa:g}")
            effects.append(GrowthChange())
            fixed.update(change_time_min=tau, growth_factor=kappa)
    races = sorted({e.location() for e in effects if e.location() is not None})
    if len(races) > 1:
        raise ConfigError(f"--effect puts the defect in two places ({', '.join(races)}); give one of them")
    order = list(EFFECTS)
    effects.sort(key=lambda e: order.index(e.name))
    return EffectSpec(tuple(effects), fixed)


# --------------------------------------------------------------------------- resonance filter


def time_scaled(x: np.ndarray, factor: np.ndarray) -> np.ndarray:
    """(N, ..., n) rows of ``x`` (N, ..., n) played at ``factor`` (N,) times their speed:
    ``y_i(t) = x_i(factor_i t)``, band-limited (:func:`_interpolation_kernels`), so every rate in
    row i (the defect's impacts) is scaled by factor_i and the spectrum keeps its level: a
    linear interpolation would take 26-50 % of the power between 5 and 9 kHz at 25.6 kHz, where
    a rig's modes ring, for any factor but 1. A slip of 1-2 % also scales the 5-DOF
    excitation's own resonance by as much, well inside a mode's half-power band; past the end
    of a row (a factor above 1) it wraps around, as a steady train does. ``x`` may also have
    fewer rows, T, that stand for N // T repeats each: row i is then played from row i mod T."""
    x = np.asarray(x)
    n = x.shape[-1]
    factor = np.ascontiguousarray(factor, dtype=float)
    if factor.ndim != 1 or factor.shape[0] % x.shape[0]:
        raise SimulationError(f"time_scaled: {factor.shape} factors for {x.shape[0]} rows; give one a row, or a "
                              "multiple of the rows")
    rows = np.ascontiguousarray(x.reshape(x.shape[0], -1, n), dtype=float)
    out = _time_scaled_rows(rows, factor, _INTERPOLATION_KERNELS)
    return out.reshape(factor.shape[0], *x.shape[1:]).astype(x.dtype, copy=False)


def _interpolation_kernels(half_width: int = 16, beta: float = 8.0, phases: int = 512) -> np.ndarray:
    """(phases + 1, 2 half_width) Kaiser-windowed sinc weights of samples ``floor(t) - half_width
    + 1 .. floor(t) + half_width`` for a point a fraction p / phases past ``floor(t)``, each row
    summing to 1. At 32 taps (half-width 16) and beta 8 a tone at 0.31 fs comes back within 5e-5 of its
    amplitude; frequencies scaled up past Nyquist (factors above 1) alias, where a defect
    response carries next to nothing."""
    taps = np.arange(-half_width + 1, half_width + 1)
    u = taps[None, :] - (np.arange(phases + 1) / phases)[:, None]
    window = np.i0(beta * np.sqrt(np.clip(1.0 - (u / half_width) ** 2, 0.0, None))) / np.i0(beta)
    kernels = np.sinc(u) * window
    kernels /= kernels.sum(axis=1, keepdims=True)
    kernels[[0, -1]] = 0.0  # on a sample, that sample: exactly, not to rounding
    kernels[0, half_width - 1] = kernels[-1, half_width] = 1.0
    return kernels


_INTERPOLATION_KERNELS = _interpolation_kernels()


@njit(cache=True, parallel=True)
def _time_scaled_rows(x, factor, kernels):
    """x (T, m, n), factor (N,), N a multiple of T: row i mod T read at ``k factor_i`` (mod n)
    through ``kernels`` (:func:`_interpolation_kernels`), the weights of a point between two
    tabulated phases interpolated linearly (an error near 1e-5 of the weight)."""
    out = np.empty((factor.shape[0], x.shape[1], x.shape[2]))
    n = x.shape[2]
    phases = kernels.shape[0] - 1
    taps = kernels.shape[1]
    first = 1 - taps // 2
    for i in prange(factor.shape[0]):
        row = x[i % x.shape[0]]
        w = np.empty(taps)
        for k in range(n):
            at = k * factor[i]
            at -= n * np.floor(at / n)
            below = int(at)
            phase = (at - below) * phases
            p = min(int(phase), phases - 1)
            e = phase - p
            for j in range(taps):
                w[j] = kernels[p, j] + e * (kernels[p + 1, j] - kernels[p, j])
            start = below + first
            inside = start >= 0 and start + taps <= n
            for r in range(x.shape[1]):
                acc = 0.0
                if inside:
                    for j in range(taps):
                        acc += w[j] * row[r, start + j]
                else:  # the kernel reaches over the row's end: it wraps
                    for j in range(taps):
                        acc += w[j] * row[r, (start + j) % n]
                out[i, r, k] = acc
    return out


def base_excited_response(x: np.ndarray, f_hz, zeta, fs_hz: float) -> np.ndarray:
    """Absolute acceleration of a base-excited SDOF (f_n, zeta) driven by ``x`` (n, ..., n_samples).

    ``f_hz`` and ``zeta`` are scalars or (n,) arrays, one per leading row. Bilinear transform
    prewarped at f_n; the filter starts from rest. Raises SimulationError for f_n at or above
    0.49 fs (the prewarp needs it below Nyquist) or zeta outside (0, 1).
    """
    x = np.asarray(x, dtype=float)
    n = x.shape[0]
    f = np.broadcast_to(np.asarray(f_hz, dtype=float), (n,))
    z = np.broadcast_to(np.asarray(zeta, dtype=float), (n,))
    if not (np.all(np.isfinite(f)) and np.all(f > 0)):
        raise SimulationError(f"resonance frequency must be positive, got {f.min():g}..{f.max():g} Hz")
    # Liu-West jitter may step past the prior's top; clip below Nyquist rather than fail.
    f = np.minimum(f, 0.45 * fs_hz)
    if not (np.all(z > 0) and np.all(z < 1)):
        raise SimulationError(f"resonance damping ratio must lie in (0, 1), got {z.min():g}..{z.max():g}")
    k = 2.0 * fs_hz
    w = k * np.tan(np.pi * f / fs_hz)  # prewarped: the digital peak sits at f
    a1, a0 = 2.0 * z * w, w * w
    den0 = k * k + a1 * k + a0
    b = np.stack([(a0 + a1 * k), 2 * a0, (a0 - a1 * k)], axis=1) / den0[:, None]
    a = np.stack([np.ones(n), (2 * a0 - 2 * k * k) / den0, (k * k - a1 * k + a0) / den0], axis=1)
    flat = x.reshape(n, -1, x.shape[-1])
    out = _biquad_rows(np.ascontiguousarray(flat), b, a)
    return out.reshape(x.shape)


@njit(cache=True, parallel=True)
def _biquad_rows(x, b, a):
    """Direct-form II transposed biquad; x (n, m, L), coefficients b, a (n, 3) per leading row."""
    out = np.empty_like(x)
    for i in prange(x.shape[0]):
        b0, b1, b2 = b[i, 0], b[i, 1], b[i, 2]
        a1, a2 = a[i, 1], a[i, 2]
        for j in range(x.shape[1]):
            s1 = 0.0
            s2 = 0.0
            for t in range(x.shape[2]):
                xt = x[i, j, t]
                yt = b0 * xt + s1
                s1 = b1 * xt - a1 * yt + s2
                s2 = b2 * xt - a2 * yt
                out[i, j, t] = yt
    return out


def _numpy(value) -> np.ndarray:
    if isinstance(value, torch.Tensor):
        return value.detach().cpu().numpy().astype(float)
    return np.asarray(value, dtype=float)
