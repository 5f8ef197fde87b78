"""Damage state model of the particle-filter calibration: eq. 14 of the paper as a Pyro model.

The state of one bearing defect is its circumferential width L (``width_um``, um) and its depth
h (``depth_um``, um). Eq. 14 grows both exponentially,

    theta_t = theta_{t-1} + C_{t-1} * theta_{t-1} * m_{t-1} * dt,   theta = L, h       (eq. 14)

read here as follows (the paper leaves the units and m undefined):

- ``dt`` is the time between snapshots in minutes.
- ``C_{t-1} = rate / reference_um`` (1/min), where ``rate`` (um/min) is the growth speed a defect
  of ``reference_um`` (default 1000 um = 1 mm) would have. This makes the Section IV-B ranges,
  given in um/min, usable in a dimensionally consistent exponential law: a crack rate of
  5-60 um/min is a relative rate of 0.005-0.06 /min, i.e. an e-folding time of 17-200 min.
- ``m_{t-1} ~ LogNormal(-s^2/2, s)``, mean 1, is multiplicative process noise, drawn afresh for
  each step and each of L and h (``noise_scale`` = s, per step). m > 0 and rate > 0, so every
  trajectory is positive and increasing.
- The subscript t-1 on C is the stage: each of ``width_rate`` and ``depth_rate`` holds one
  rate per stage, ``[crack, spall]``, and the step from t-1 to t uses the stage at t-1.

Stage switch rule (crack -> spall). Eq. 12 gives the depth a ball of diameter d sinks into a
defect of width L, H_max = d/2 - sqrt((d/2)^2 - (L/2)^2). While H_max < h the ball rides over
the crack (eq. 11); once H_max >= h it touches the bottom, which is the spall of eq. 13.
Solving H_max = h for L gives the switch width (:func:`crack_to_spall_width_um`)

    L_switch(h) = 2 sqrt(h (d - h))   for h < d/2,   and d otherwise,

and a defect is a spall from the first state with ``width_um >= L_switch(depth_um)`` on, for
good: material once spalled does not grow back, so the stage never returns to crack. The stage
is therefore a deterministic function of the path, not a sample site. A particle whose initial
width already exceeds L_switch starts as a spall.

Priors (Section IV-B, "initial damage width and the initial damage depth are set as 0-200 and
1.3-13 um, ... degradation rates of crack and spall are set to 5-60 and 25-600 um/min"):

=====================  ==============================  ======  =========================
site                   default prior                   unit    shape
=====================  ==============================  ======  =========================
``initial_width_um``   Uniform(0, 200)                 um      ()
``initial_depth_um``   Uniform(1.3, 13)                um      ()
``width_rate``         LogUniform([5, 25], [60, 600])  um/min  (2,) = (crack, spall)
``depth_rate``         LogUniform([5, 25], [60, 600])  um/min  (2,) = (crack, spall)
=====================  ==============================  ======  =========================

The paper gives one range per stage for the defect as a whole; both width and depth take it.
LogUniform, not Uniform, because each range spans more than a decade and nothing favours
rates near the top. A scalar prior for a rate site applies to both stages (independent draws).

The class follows pyro ``contrib/epidemiology/compartmental.py``: :meth:`global_model` samples
the rates, :meth:`initial_state` the initial defect, :meth:`transition` one step of eq. 14. The
same methods run as one Pyro model over a trajectory (:meth:`model`, :meth:`sample_trajectory`)
and vectorised over particles for the filter (:meth:`init_particles`, :meth:`transition` on
states of shape ``(n_particles,)``), which is the protocol of ``probrul.inference.smc``.
:class:`ObservedDamageModel` adds the measurement as a Pyro observation site of the same model
(``pyro.factor`` of the vibration log-likelihood, eqs. 15-16), so one Pyro trace holds the prior,
the transitions and the observations, and the filter weighs with that site.

    >>> import pyro.distributions as dist
    >>> model = DamageStateModel(priors={"width_rate": dist.LogNormal(3.0, 0.5)})
    >>> model.ball_diameter_um
    3500.0
    >>> model.priors["width_rate"].loc.dtype  # every prior is float64, however it was given
    torch.float64
    >>> traj = model.sample_trajectory([0.0, 10.0, 20.0], seed=0)
    >>> traj["width_um"].shape, traj["width_rate"].shape
    ((3,), (2,))
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import pyro
import pyro.distributions as dist
import torch

from probrul.bearings import get_bearing
from probrul.errors import ConfigError
from probrul.models.priors import Prior, log_uniform, prior_from_spec, resolve_priors

CRACK, SPALL = 0, 1
STAGES = ("crack", "spall")
RATE_SITES = ("width_rate", "depth_rate")


def default_priors() -> dict[str, Prior]:
    """The Section IV-B priors, one per site (see the module docstring), in float64."""
    f64 = torch.float64
    rate = log_uniform([5.0, 25.0], [60.0, 600.0])
    return {
        "initial_width_um": dist.Uniform(torch.tensor(0.0, dtype=f64), torch.tensor(200.0, dtype=f64)),
        "initial_depth_um": dist.Uniform(torch.tensor(1.3, dtype=f64), torch.tensor(13.0, dtype=f64)),
        "width_rate": rate,
        "depth_rate": rate,
    }


def crack_to_spall_width_um(depth_um, ball_diameter_um: float) -> torch.Tensor:
    """Width (um) at which a ball of ``ball_diameter_um`` reaches the bottom of a defect.

    Inverse of eq. 12 at H_max = depth: ``2 sqrt(h (d - h))`` for h < d/2, else d. Same shape
    as ``depth_um``.
    """
    d = float(ball_diameter_um)
    h = torch.clamp(torch.as_tensor(depth_um), max=0.5 * d)
    return 2.0 * torch.sqrt(h * (d - h))


class DamageStateModel:
    """Crack-then-spall exponential growth of defect width and depth (eq. 14).

    Args:
        priors: site name -> pyro distribution or spec dict (``{"dist": "LogNormal", "loc": 3.0,
            "scale": 0.5}``, see ``probrul.models.priors``), overriding :func:`default_priors`.
            Sites: ``initial_width_um``, ``initial_depth_um`` (um, scalar priors) and
            ``width_rate``, ``depth_rate`` (um/min, scalar or one per stage, shape (2,)).
        noise_scale: s, the per-step log-sd of the multiplicative noise m of eq. 14 (> 0).
        reference_um: size (um) at which a rate in um/min is the growth speed (> 0).
        ball_diameter_um: d of eq. 12 (um) for the switch rule; default the PRONOSTIA ball of
            Table III (3.5 mm).
        rate_walk: log-sd per sqrt(minute) of a random walk on the rates (eq. 14 indexes C by
            time). 0 keeps the rates fixed; a filter needs a little (e.g. 0.02) or its particles
            collapse onto a few rate values, since nothing else moves the rates.
        jump_rate: rate (1/min) of sudden damage events, e.g. a piece of the race breaking out:
            at each step, with probability 1 - exp(-jump_rate dt), the width grows by a
            LogUniform(``jump_width_um``) increment and the depth by a LogUniform(``jump_depth_um``)
            one. 0 (default) is eq. 14 alone. Real PRONOSTIA lives end with RMS jumps of 4x
            within a minute, faster than the Section IV-B rates let a crack of a few hundred um
            grow, and a healthy stretch leaves the particles no way to know the defect's size.
        jump_width_um, jump_depth_um: (low, high) bounds of the jump increments (um).
        max_width_um, max_depth_um: sizes at which growth stops (a failed race); default none.
        stage_switch: False keeps every defect a crack, growing at the crack rates throughout
            (for a likelihood in which the stage changes nothing but the rates, such as the
            linear response of ``probrul.inference.calibrate``: there the switch is only a
            rate jump that the spall rates, unseen until then, make arbitrary).

    Raises:
        ConfigError: unknown site, bad prior, prior with negative support or wrong shape,
            non-positive ``noise_scale``, ``reference_um`` or ``ball_diameter_um``.
    """

    def __init__(
        self,
        priors: Mapping[str, Prior | Mapping] | None = None,
        *,
        noise_scale: float = 0.1,
        reference_um: float = 1000.0,
        ball_diameter_um: float | None = None,
        rate_walk: float = 0.0,
        jump_rate: float = 0.0,
        jump_width_um: tuple[float, float] = (50.0, 2000.0),
        jump_depth_um: tuple[float, float] = (1.0, 50.0),
        max_width_um: float = float("inf"),
        max_depth_um: float = float("inf"),
        stage_switch: bool = True,
    ) -> None:
        if ball_diameter_um is None:
            ball_diameter_um = round(get_bearing("femto").ball_diameter * 1e6, 6)
        for name, value in (
            ("noise_scale", noise_scale),
            ("reference_um", reference_um),
            ("ball_diameter_um", ball_diameter_um),
        ):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ConfigError(f"{name!r} must be a positive number, was {value!r}")
        if not (isinstance(rate_walk, (int, float)) and np.isfinite(rate_walk) and rate_walk >= 0):
            raise ConfigError(f"'rate_walk' must be a number >= 0, was {rate_walk!r}")
        self.rate_walk = float(rate_walk)
        if not (isinstance(jump_rate, (int, float)) and np.isfinite(jump_rate) and jump_rate >= 0):
            raise ConfigError(f"'jump_rate' must be a number >= 0, was {jump_rate!r}")
        self.jump_rate = float(jump_rate)
        if not (max_width_um > 0 and max_depth_um > 0):
            raise ConfigError(f"max_width_um and max_depth_um must be > 0, were {max_width_um!r}, {max_depth_um!r}")
        self.max_um = {"width": float(max_width_um), "depth": float(max_depth_um)}
        self._jumps = {}
        for name, bounds in (("width_um", jump_width_um), ("depth_um", jump_depth_um)):
            self._jumps[name] = prior_from_spec(f"jump_{name}", {"dist": "LogUniform", "low": bounds[0], "high": bounds[1]})
        self.noise_scale = float(noise_scale)
        self.stage_switch = bool(stage_switch)
        self.reference_um = float(reference_um)
        self.ball_diameter_um = float(ball_diameter_um)
        self._priors = resolve_priors(default_priors(), priors, nonnegative=True)
        for site, prior in self._priors.items():
            allowed = [(), (len(STAGES),)] if site in RATE_SITES else [()]
            if prior.event_shape != () or tuple(prior.batch_shape) not in allowed:
                raise ConfigError(
                    f"prior {site!r} has batch shape {tuple(prior.batch_shape)} and event shape "
                    f"{tuple(prior.event_shape)}; it must be scalar"
                    + (f" or one value per stage {STAGES}" if site in RATE_SITES else "")
                )

    @property
    def dims(self) -> dict[str, list[str]]:
        """ArviZ names of the states' trailing axes, for ``probrul.inference.posterior.to_inference_data``."""
        return {site: ["rate_stage"] for site in RATE_SITES}

    @property
    def coords(self) -> dict[str, list[str]]:
        """ArviZ coordinates of :attr:`dims`: the stages, ``["crack", "spall"]``."""
        return {"rate_stage": list(STAGES)}

    @property
    def priors(self) -> dict[str, Prior]:
        """Site name -> prior in use (a copy), in float64 (``probrul.models.priors``)."""
        return dict(self._priors)

    @property
    def state_bounds(self) -> dict[str, tuple[float, float]]:
        """State -> (low, high) that :meth:`transition` clamps to: the finite ``max_width_um``,
        ``max_depth_um`` caps, for ``probrul.inference.smc.particle_diagnostics``."""
        return {f"{name}_um": (-float("inf"), cap) for name, cap in self.max_um.items() if np.isfinite(cap)}

    def global_model(self) -> dict[str, torch.Tensor]:
        """Sample the growth rates ``width_rate``, ``depth_rate`` (um/min), shape (..., 2)."""
        n_stages = torch.Size([len(STAGES)])
        return {
            site: pyro.sample(site, self._priors[site].expand(n_stages).to_event(1))
            for site in RATE_SITES
        }

    def initial_state(self, params: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Sample the initial defect and attach the rates: the state at the first snapshot.

        Returns ``width_um``, ``depth_um`` (um, shape (...)), ``stage`` (int64, 0 crack or
        1 spall, shape (...)) and the rates of ``params`` (um/min, shape (..., 2)).
        """
        width = pyro.sample("initial_width_um", self._priors["initial_width_um"])
        depth = pyro.sample("initial_depth_um", self._priors["initial_depth_um"])
        stage = self.stage_of(width, depth)
        pyro.deterministic("stage_0", stage)
        return {"width_um": width, "depth_um": depth, "stage": stage, **params}

    def transition(
        self, state: Mapping[str, torch.Tensor], dt_min: float, t: int
    ) -> dict[str, torch.Tensor]:
        """One step of eq. 14 from snapshot t-1 to snapshot t, ``dt_min`` minutes later.

        ``state`` holds tensors of shape (...) (one trajectory) or (n_particles,); the rates
        carry a trailing stage axis. Sample sites ``width_noise_{t}``, ``depth_noise_{t}``
        (m of eq. 14) and deterministic sites ``width_um_{t}``, ``depth_um_{t}``, ``stage_{t}``.
        """
        if not (np.isfinite(dt_min) and dt_min > 0):
            raise ConfigError(f"'dt_min' must be a positive number of minutes, was {dt_min!r}")
        spall = state["stage"] == SPALL
        width, depth = state["width_um"], state["depth_um"]
        if self.jump_rate > 0:
            p_jump = torch.full(width.shape, 1.0 - float(np.exp(-self.jump_rate * dt_min)), dtype=width.dtype)
            jumped = pyro.sample(f"jump_{t}", dist.Bernoulli(p_jump))
            width = width + jumped * pyro.sample(f"jump_width_um_{t}", self._jumps["width_um"].expand(width.shape))
            depth = depth + jumped * pyro.sample(f"jump_depth_um_{t}", self._jumps["depth_um"].expand(depth.shape))
        s = self.noise_scale
        noise = dist.LogNormal(torch.tensor(-0.5 * s * s, dtype=width.dtype), s)
        new = {}
        for name, rate_site, size in (("width", "width_rate", width), ("depth", "depth_rate", depth)):
            rates = state[rate_site]
            c = torch.where(spall, rates[..., SPALL], rates[..., CRACK]) / self.reference_um
            m = pyro.sample(f"{name}_noise_{t}", noise.expand(size.shape))
            grown = torch.clamp(size + c * size * m * dt_min, max=self.max_um[name])  # eq. 14
            new[name] = pyro.deterministic(f"{name}_um_{t}", grown)
        # Spalling is irreversible: the stage only moves forward.
        stage = torch.maximum(state["stage"], self.stage_of(new["width"], new["depth"]))
        pyro.deterministic(f"stage_{t}", stage)
        rates = {site: state[site] for site in RATE_SITES}
        if self.rate_walk > 0:
            walk = dist.LogNormal(torch.tensor(0.0, dtype=width.dtype), self.rate_walk * float(np.sqrt(dt_min)))
            for site in RATE_SITES:
                step = pyro.sample(f"{site}_walk_{t}", walk.expand(rates[site].shape).to_event(1))
                rates[site] = rates[site] * step
        return {
            **state,
            **rates,
            "width_um": new["width"],
            "depth_um": new["depth"],
            "stage": stage,
        }

    def stage_of(self, width_um: torch.Tensor, depth_um: torch.Tensor) -> torch.Tensor:
        """Switch rule without history: SPALL where ``width >= L_switch(depth)``, else CRACK
        (always CRACK without ``stage_switch``)."""
        reached = width_um >= crack_to_spall_width_um(depth_um, self.ball_diameter_um)
        if not self.stage_switch:
            reached = torch.zeros_like(reached)
        return reached.to(torch.int64)

    def init_particles(self, num_particles: int) -> dict[str, torch.Tensor]:
        """Filter protocol: ``num_particles`` prior draws of the state, each of shape (N,) or (N, 2)."""
        with pyro.plate("particles", num_particles):
            return self.initial_state(self.global_model())

    def model(self, times_min: Sequence[float]) -> dict[str, torch.Tensor]:
        """Pyro model of one trajectory at snapshot times ``times_min`` (min, shape (T,)).

        Returns ``width_um``, ``depth_um``, ``stage`` of shape (T,) and the rates, shape (2,).
        """
        path = trajectory(self, _check_times(times_min))
        out = {k: torch.stack([s[k] for s in path]) for k in ("width_um", "depth_um", "stage")}
        out.update({site: path[-1][site] for site in RATE_SITES})
        return out

    def sample_trajectory(self, times_min: Sequence[float], seed: int) -> dict[str, np.ndarray]:
        """One prior trajectory as numpy arrays, plus ``times_min``; same seed, same numbers.

        The global torch generator is seeded inside ``torch.random.fork_rng`` and restored
        afterwards, so callers' random streams are untouched.
        """
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            out = self.model(times_min)
        arrays = {k: v.detach().numpy() for k, v in out.items()}
        arrays["times_min"] = _check_times(times_min)
        return arrays


class ObservedDamageModel:
    """A damage-state model with its measurement as a Pyro observation site.

    ``observe(state, y_t, t)`` declares ``pyro.factor(f"{site}_{t}", log_lik)``, with
    ``log_lik`` (N,) from ``likelihood(state, y_t, t)`` (e.g.
    ``probrul.inference.calibrate.SimulatorLikelihood``, eqs. 15-16), and
    ``pyro.deterministic(f"{site}_predicted_{t}", ...)`` for what it predicted per particle.
    ``probrul.inference.smc.run_filter`` without a likelihood reads the factor back from a trace,
    so the filter and ``pyro.infer`` see one likelihood.

    Args:
        states: the state model, ``DamageStateModel`` or ``ExtendedDamageModel``.
        likelihood: ``(state, y_t, t) -> (N,)`` log-likelihoods, or ``((N,), (N, ...))`` with
            what it predicted for each particle.
        site: prefix of the observation sites' names.
    """

    def __init__(self, states, likelihood, *, site: str = "vibration") -> None:
        self.states = states
        self.likelihood = likelihood
        self.site = site

    @property
    def dims(self) -> dict[str, list[str]]:
        return self.states.dims

    @property
    def coords(self) -> dict[str, list[str]]:
        return self.states.coords

    def init_particles(self, num_particles: int) -> dict[str, torch.Tensor]:
        return self.states.init_particles(num_particles)

    def transition(
        self, state: Mapping[str, torch.Tensor], dt_min: float, t: int
    ) -> dict[str, torch.Tensor]:
        return self.states.transition(state, dt_min, t)

    def observe(self, state: Mapping[str, torch.Tensor], observation, t: int) -> torch.Tensor | None:
        """Observation site of snapshot t; returns the predictions (N, ...) or None."""
        values = self.likelihood(state, observation, t)
        ll, predicted = values if isinstance(values, tuple) else (values, None)
        # Unvalidated: a NaN must reach the filter's own check, whose error names the snapshot.
        with pyro.validation_enabled(False):
            pyro.factor(f"{self.site}_{t}", torch.as_tensor(ll, dtype=torch.float64))
        if predicted is None:
            return None
        return pyro.deterministic(f"{self.site}_predicted_{t}", torch.as_tensor(predicted))

    def model(
        self, times_min: Sequence[float], observations: Sequence, num_particles: int = 1
    ) -> dict[str, torch.Tensor]:
        """Pyro model of ``num_particles`` independent trajectories and their observation
        sites at ``times_min`` (min, (T,)); returns each state, shape (N, T, ...)."""
        times = _check_times(times_min)
        if len(observations) != len(times):
            raise ConfigError(
                f"got {len(observations)} observations for {len(times)} snapshot times"
            )
        path = []
        for t in range(len(times)):
            if t == 0:
                state = self.init_particles(num_particles)
            else:
                state = self.transition(state, float(times[t] - times[t - 1]), t)
            self.observe(state, observations[t], t)
            path.append(state)
        return {k: torch.stack([s[k] for s in path], dim=1) for k in path[0]}


def trajectory(model, times: np.ndarray) -> list[dict[str, torch.Tensor]]:
    """The state of ``model`` at each of ``times`` (min), drawn as one Pyro trace: its global
    sites, its initial state, then one ``transition`` per step (the filter protocol that
    ``DamageStateModel`` and its extensions share)."""
    path = [model.initial_state(model.global_model())]
    for t in pyro.markov(range(1, len(times))):
        path.append(model.transition(path[-1], float(times[t] - times[t - 1]), t))
    return path


def _check_times(times_min: Sequence[float]) -> np.ndarray:
    times = np.asarray(times_min, dtype=np.float64)
    if times.ndim != 1 or times.size == 0:
        raise ConfigError(f"'times_min' must be a non-empty 1-D sequence, had shape {times.shape}")
    if not np.isfinite(times).all() or (np.diff(times) <= 0).any():
        raise ConfigError("'times_min' must be finite and strictly increasing (minutes)")
    return times
