"""Physics RUL: the calibrated damage posterior simulated forward until the simulated vibration
crosses the rig's failure criterion (progpy-style prognosis, no network).

::

    calibration posterior at "now" (the filtering marginal: causal) ──N particles (width, depth,
        stage, rates)──> eq. 14 (the calibration's own DamageStateModel, its noise, rate walk and
        spall jumps), one step per calibration cadence, up to ``horizon_min``
    each state ──FailureResponse: the peak |acceleration| (g, either channel) the calibration's
        own observation model gives that damage (5-DOF, its rig, its measurement noise), on a
        (stage, log width, log depth) grid simulated once──> the observable along each path
    first step where the observable exceeds the criterion (PRONOSTIA: 20 g), or where the defect
        reaches its caps (``probrul.bearings.damage_caps_um``: the race has failed)
        ──> failure time; RUL = failure time - now; a path that fails neither by the horizon is
        censored there (``PhysicsRul.censored`` counts them)

Why a grid: the 5-DOF peak amplitude is not monotone in the width (a spall much wider than the
ball's footprint lets the ball fall less abruptly, reports/criticism.md), so the crossing is looked
up along each path, not solved for once; interpolating a few hundred simulations costs far less
than simulating every particle at every future step. Interpolation is linear in log peak over
(log width, log depth) within each stage; states beyond the grid are clipped to its edge.

The criterion is the rig's (``[bearing] failure_threshold_g``). A rig without one (XJTU-SY, whose
criterion is relative) has only the damage caps to fail at, which the RUL then says.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from scipy.interpolate import RegularGridInterpolator

from probrul.errors import ConfigError
from probrul.models.damage import CRACK, SPALL, DamageStateModel

N_WIDTHS = 20
N_DEPTHS = 10
MIN_WIDTH_UM = 5.0
MIN_DEPTH_UM = 0.5


@dataclass(frozen=True)
class FailureResponse:
    """Peak |acceleration| (g) of the observation model over a damage grid, per stage.

    Attributes:
        log_width, log_depth: (W,), (D,) grid of log width and log depth (um).
        log_peak: (2, W, D) log of the median peak (g) over the ensemble members, crack then spall.
    """

    log_width: np.ndarray
    log_depth: np.ndarray
    log_peak: np.ndarray

    def __post_init__(self):
        if self.log_peak.shape != (2, self.log_width.size, self.log_depth.size):
            raise ConfigError(f"log_peak must be (2, {self.log_width.size}, {self.log_depth.size}), "
                              f"was {self.log_peak.shape}")
        grids = (self.log_width, self.log_depth)
        object.__setattr__(self, "_interpolators", [RegularGridInterpolator(grids, p) for p in self.log_peak])

    def peak_g(self, width_um: np.ndarray, depth_um: np.ndarray, stage: np.ndarray) -> np.ndarray:
        """Peak (g) at each state (arrays of one shape), clipped to the grid's range."""
        lw = np.clip(np.log(np.maximum(width_um, 1e-12)), self.log_width[0], self.log_width[-1])
        ld = np.clip(np.log(np.maximum(depth_um, 1e-12)), self.log_depth[0], self.log_depth[-1])
        out = np.empty(np.shape(width_um))
        for s in (CRACK, SPALL):
            mask = stage == s
            if mask.any():
                out[mask] = self._interpolators[s](np.stack([lw[mask], ld[mask]], axis=-1))
        return np.exp(out)


def failure_response(simulate, caps_um: tuple[float, float], *, n_widths: int = N_WIDTHS,
                     n_depths: int = N_DEPTHS) -> FailureResponse:
    """Simulate the grid once.

    Args:
        simulate: ``simulate(state, t)`` -> (N, T, 2, n_samples) noisy snapshots (g) of the states
            ``{"width_um", "depth_um", "stage"}`` (torch, (N,)): the calibration's observation model,
            ``probrul.inference.calibrate.SimulatorLikelihood.simulate``.
        caps_um: (width, depth) caps of the damage (um): the grid's upper ends.
    """
    lw = np.linspace(np.log(MIN_WIDTH_UM), np.log(caps_um[0]), n_widths)
    ld = np.linspace(np.log(MIN_DEPTH_UM), np.log(caps_um[1]), n_depths)
    w, d = np.meshgrid(np.exp(lw), np.exp(ld), indexing="ij")
    states = {
        "width_um": torch.as_tensor(np.tile(w.ravel(), 2)),
        "depth_um": torch.as_tensor(np.tile(d.ravel(), 2)),
        "stage": torch.as_tensor(np.repeat([CRACK, SPALL], w.size)),
    }
    x = simulate(states, 0)
    peak = np.abs(x).max(axis=-1).max(axis=-1)  # (N, T): either channel
    log_peak = np.log(np.median(peak, axis=1)).reshape(2, n_widths, n_depths)
    return FailureResponse(lw, ld, log_peak)


@dataclass(frozen=True)
class PhysicsRul:
    """RUL draws of the physics prognosis (min) and how they ended.

    Attributes:
        draws_min: (num_samples,) remaining lives (min).
        by_criterion, by_caps, censored: how many draws ended by the observable crossing the
            criterion, by the damage reaching its caps, and at the horizon.
        horizon_min: the horizon.
    """

    draws_min: np.ndarray
    by_criterion: int
    by_caps: int
    censored: int
    horizon_min: float

    def note(self) -> str:
        n = self.draws_min.size
        text = f"{self.by_criterion} of {n} simulated paths failed by the criterion, {self.by_caps} at the damage caps"
        if self.censored:
            text += f", {self.censored} did neither within {self.horizon_min:g} min (RUL set to the horizon)"
        return text


CRITERION, CAPS = 1, 2


def failure_times(
    state: dict[str, np.ndarray],
    damage: DamageStateModel,
    response: FailureResponse,
    *,
    threshold_g: float | None,
    dt_min: float,
    horizon_min: float,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Run eq. 14 forward from the states ``state`` until each path fails.

    Args:
        state: M starting states: ``width_um``, ``depth_um``, ``stage`` (M,) and the rates
            ``width_rate``, ``depth_rate`` (M, 2) (um, um/min); each is one path with its own noise.
        damage: the calibration's damage model (its transition, noise, jumps and caps).
        response: the observable over the damage (:func:`failure_response`).
        threshold_g: the failure criterion on the peak (g), or None (the caps alone).
        dt_min: step (min), the calibration's cadence, so that eq. 14's per-step noise means
            what it meant in the filter.
        horizon_min: how far to simulate (min).
        seed: torch seed of the forward noise (the caller's stream is untouched).

    Returns:
        (M,) failure times after the start (min; NaN: not failed within the horizon) and (M,)
        codes (``CRITERION``, ``CAPS``, 0 for none). A state already over the criterion or at
        the caps fails at 0.
    """
    if not (dt_min > 0 and horizon_min > 0):
        raise ConfigError(f"failure_times needs dt_min and horizon_min > 0, was {dt_min!r}, {horizon_min!r}")
    s = {k: torch.as_tensor(np.asarray(v)) for k, v in state.items()}
    s["stage"] = s["stage"].to(torch.int64)
    m = len(s["width_um"])
    caps = (damage.max_um["width"], damage.max_um["depth"])
    failed_at = np.full(m, np.nan)
    how = np.zeros(m, dtype=np.int8)
    alive = np.ones(m, dtype=bool)

    def judge(step: int, current) -> None:
        w, d = current["width_um"].numpy()[alive], current["depth_um"].numpy()[alive]
        at_caps = (w >= caps[0] * (1 - 1e-9)) & (d >= caps[1] * (1 - 1e-9))
        over = np.zeros(w.size, dtype=bool)
        if threshold_g is not None:
            over = response.peak_g(w, d, current["stage"].numpy()[alive]) > threshold_g
        idx = np.flatnonzero(alive)
        for flag, code in ((over, CRITERION), (at_caps & ~over, CAPS)):
            failed_at[idx[flag]] = step * dt_min
            how[idx[flag]] = code
        alive[idx[over | at_caps]] = False

    steps = int(np.ceil(horizon_min / dt_min))
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        judge(0, s)
        for step in range(1, steps + 1):
            if not alive.any():
                break
            s = damage.transition(s, dt_min, step)
            judge(step, s)
    return failed_at, how


def physics_rul(failed_at: np.ndarray, how: np.ndarray, horizon_min: float) -> PhysicsRul:
    """:class:`PhysicsRul` of paths' failure times (:func:`failure_times`); censored ones at the horizon."""
    censored = np.isnan(failed_at)
    draws = np.where(censored, horizon_min, failed_at)
    return PhysicsRul(draws, int((how == CRITERION).sum()), int((how == CAPS).sum()), int(censored.sum()),
                      float(horizon_min))


def posterior_state(idata, index: int) -> dict[str, np.ndarray]:
    """The posterior draws of a calibration (``probrul.inference.posterior``) at time index
    ``index``, chains pooled: ``width_um``, ``depth_um``, ``stage`` (N,), rates (N, 2)."""
    post = idata.posterior.isel(time_min=index)
    out = {}
    for name in ("width_um", "depth_um", "stage", "width_rate", "depth_rate"):
        if name not in post:
            raise ConfigError(f"the calibration has no posterior {name!r}: physics RUL needs the base damage model's states")
        v = post[name].values
        out[name] = v.reshape(-1, *v.shape[2:])
    return out
