"""Physics RUL: the calibrated damage posterior simulated forward until the simulated vibration
crosses a failure criterion (progpy-style prognosis, no network).

::

    calibration posterior at "now" (the filtering marginal: causal) ──N particles (width, depth,
        stage, rates)──> eq. 14 (the calibration's own DamageStateModel, its noise, rate walk and
        spall jumps), one step per calibration cadence, up to ``horizon_min``
    each state ──FailureResponse: the peak |acceleration| (g, either channel) the calibration's
        own observation model gives that damage (5-DOF, its rig, its measurement noise), on a
        (stage, log width, log depth) grid simulated once──> the observable along each path
    first passage of each path over every threshold of CRITERION_GRID_G, and when the defect
        reaches its caps (``probrul.bearings.damage_caps_um``: the race has failed) ──> Passage
    Passage.rul(criterion per path) ──> failure time; RUL = failure time - now; a path that fails
        neither by the horizon is censored there (``PhysicsRul.censored`` counts them)

Why a grid of thresholds: the criterion is learnt from whichever source bearings a prediction
has (``probrul.pipeline.prognosis``: each path's threshold is one source's simulated peak at its
end of life, :func:`end_of_life_peak_g`), so one forward run must serve every set of sources.
The simulator's peak is not the measured one: on the paper's rig the calibrated simulated peak
of the shared PRONOSTIA bearings ends its lives at 3-19 g, below the rig's 20 g, while their
measured peaks end at 7-48 g (reports/fpt.md: only 3 of 11 records end within 5 min of first
passing 20 g). A criterion in the simulator's own units, taken from the sources' ends, asks the
simulation the question its calibration can answer: when does this bearing's damage look like
the others' did when they failed?

Why a response grid: the 5-DOF peak amplitude is not monotone in the width (a spall much wider
than the ball's footprint lets the ball fall less abruptly, reports/criticism.md), so the crossing
is looked up along each path, not solved for once; interpolating a few hundred simulations costs
far less than simulating every particle at every future step. Interpolation is linear in log peak
over (log width, log depth) within each stage; states beyond the grid are clipped to its edge.
"""

from __future__ import annotations

from contextlib import contextmanager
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
#: How much of a source's record's end (min) its end-of-life peak is the largest over.
END_WINDOW_MIN = 5.0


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


@dataclass(frozen=True)
class Passage:
    """Paths of eq. 14 run forward from one time: when each first exceeded each threshold of a
    grid and when it reached the damage caps (min after that time; NaN: not within the horizon).

    Attributes:
        thresholds_g: (G,) increasing thresholds on the simulated peak (g).
        crossing_min: (M, G) first passage of each path over each threshold.
        caps_min: (M,) when each path reached the caps.
        horizon_min: how far the paths ran.
    """

    thresholds_g: np.ndarray
    crossing_min: np.ndarray
    caps_min: np.ndarray
    horizon_min: float

    def aged(self, age_min: float) -> "Passage":
        """The same paths seen ``age_min`` later: every time shortened by it, floored at 0."""
        return Passage(self.thresholds_g, np.maximum(self.crossing_min - age_min, 0.0),
                       np.maximum(self.caps_min - age_min, 0.0), self.horizon_min)

    def crossing_at(self, threshold_g: np.ndarray) -> np.ndarray:
        """(M,) first passage of path i over ``threshold_g[i]`` (g), interpolated linearly in log
        threshold between the grid's neighbours (exact for exponential growth through a response
        that is a power of the size), a threshold outside the grid at its nearest end; NaN where
        the upper neighbour was not passed, and for an infinite threshold (no criterion)."""
        threshold_g = np.asarray(threshold_g, dtype=float)
        log_grid = np.log(self.thresholds_g)
        if log_grid.size == 0:
            return np.full(self.caps_min.shape, np.nan)
        if log_grid.size == 1:
            return np.where(np.isinf(threshold_g), np.nan, self.crossing_min[:, 0])
        x = np.clip(np.log(threshold_g), log_grid[0], log_grid[-1])
        i = np.clip(np.searchsorted(log_grid, x, side="right") - 1, 0, log_grid.size - 2)
        frac = (x - log_grid[i]) / (log_grid[i + 1] - log_grid[i])
        rows = np.arange(self.crossing_min.shape[0])
        lo, hi = self.crossing_min[rows, i], self.crossing_min[rows, i + 1]
        return np.where(np.isinf(threshold_g), np.nan, np.where(frac <= 0.0, lo, lo + frac * (hi - lo)))

    def rul(self, threshold_g) -> PhysicsRul:
        """:class:`PhysicsRul` of these paths failing at ``threshold_g`` (g; scalar or (M,), one
        per path) or at the caps, whichever comes first; censored at the horizon."""
        threshold = np.broadcast_to(np.asarray(threshold_g, dtype=float), self.caps_min.shape)
        crossing = self.crossing_at(threshold)
        by_caps = np.isfinite(self.caps_min) & ~(crossing <= self.caps_min)
        failed = np.fmin(crossing, self.caps_min)
        censored = np.isnan(failed)
        return PhysicsRul(np.where(censored, self.horizon_min, failed), int((np.isfinite(crossing) & ~by_caps).sum()),
                          int(by_caps.sum()), int(censored.sum()), float(self.horizon_min))


#: The thresholds (g) each forward run records its passage over: from 0.1 to 100 g, 12 % apart,
#: so that one run serves any criterion, among them one learnt from whichever sources predict.
CRITERION_GRID_G = np.geomspace(0.1, 100.0, 61)


def passage_times(
    state: dict[str, np.ndarray],
    damage: DamageStateModel,
    response: FailureResponse,
    *,
    thresholds_g=CRITERION_GRID_G,
    dt_min: float,
    horizon_min: float,
    seed: int = 0,
) -> Passage:
    """Run eq. 14 forward from the states ``state`` and record each path's passages.

    Args:
        state: M starting states: ``width_um``, ``depth_um``, ``stage`` (M,) and the rates
            ``width_rate``, ``depth_rate`` (M, 2) (um, um/min); each is one path with its own noise.
        damage: the calibration's damage model (its transition, noise, jumps and caps).
        response: the observable over the damage (:func:`failure_response`).
        thresholds_g: (G,) increasing thresholds on the peak (g); empty: the caps alone.
        dt_min: step (min), the calibration's cadence, so that eq. 14's per-step noise means
            what it meant in the filter.
        horizon_min: how far to simulate (min); a path stops once it is at the caps (past the
            last threshold it runs on, for a criterion of none: the caps alone).
        seed: torch seed of the forward noise (the caller's stream is untouched).

    Returns:
        :class:`Passage`; a state already over a threshold or at the caps passes it at 0.
    """
    if not (dt_min > 0 and horizon_min > 0):
        raise ConfigError(f"passage_times needs dt_min and horizon_min > 0, was {dt_min!r}, {horizon_min!r}")
    grid = np.asarray(thresholds_g, dtype=float).reshape(-1)
    if grid.size and not (np.all(grid > 0) and np.all(np.diff(grid) > 0)):
        raise ConfigError(f"thresholds_g must be positive and increasing, was {grid!r}")
    s = {k: torch.as_tensor(np.asarray(v)) for k, v in state.items()}
    s["stage"] = s["stage"].to(torch.int64)
    m = len(s["width_um"])
    caps = (damage.max_um["width"], damage.max_um["depth"])
    crossing = np.full((m, grid.size), np.nan)
    caps_at = np.full(m, np.nan)
    alive = np.ones(m, dtype=bool)
    # Thresholds increase, so a path has passed exactly those below its running maximum peak:
    # a step only looks up where the peak now stands (O(paths), not O(paths x thresholds)).
    passed = np.zeros(m, dtype=np.int64)

    def judge(step: int, current) -> None:
        idx = np.flatnonzero(alive)
        w, d = current["width_um"].numpy()[idx], current["depth_um"].numpy()[idx]
        at_caps = (w >= caps[0] * (1 - 1e-9)) & (d >= caps[1] * (1 - 1e-9))
        caps_at[idx[at_caps]] = step * dt_min
        if grid.size:
            now_passed = np.searchsorted(grid, response.peak_g(w, d, current["stage"].numpy()[idx]), side="left")
            moved = now_passed > passed[idx]
            rows, lo, hi = idx[moved], passed[idx[moved]], now_passed[moved]
            cols = np.arange(grid.size)
            block = crossing[rows]
            block[(cols >= lo[:, None]) & (cols < hi[:, None])] = step * dt_min
            crossing[rows] = block
            passed[rows] = hi
        alive[idx[at_caps]] = False

    steps = int(np.ceil(horizon_min / dt_min))
    with torch.random.fork_rng(devices=[]), _one_torch_thread():
        torch.manual_seed(seed)
        judge(0, s)
        for step in range(1, steps + 1):
            if not alive.any():
                break
            s = damage.transition(s, dt_min, step)
            judge(step, s)
    return Passage(grid, crossing, caps_at, float(horizon_min))


@contextmanager
def _one_torch_thread():
    """torch on one intra-op thread for the block, the caller's count restored after it.

    A forward run is thousands of eq. 14 steps on a few hundred paths, each op microseconds of
    work: a second OpenMP thread gains nothing, and where another process holds a core it waits
    for it (benchmarks/bench_physics_rul.py: on 2 cores the steps took 1.0-1.1x as long at 2 threads
    as at 1 on a quiet machine, 3.8x beside one busy process).
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def end_of_life_peak_g(peak_g: np.ndarray, times_min: np.ndarray, *, window_min: float = END_WINDOW_MIN) -> float:
    """A run-to-failure source's criterion in the simulator's units: the largest of its filtered
    simulated peaks (g, (T,) at the calibrated start times ``times_min``) over the last
    ``window_min`` of its record, so that one snapshot's filter noise does not set it alone."""
    peak_g, times_min = np.asarray(peak_g, dtype=float), np.asarray(times_min, dtype=float)
    if peak_g.size == 0 or peak_g.shape != times_min.shape:
        raise ConfigError(f"end_of_life_peak_g needs matching non-empty peaks and times, got {peak_g.shape} and "
                          f"{times_min.shape}")
    return float(peak_g[times_min >= times_min[-1] - window_min].max())


def filtered_peak_g(idata, response: FailureResponse, indices=None) -> np.ndarray:
    """The simulated peak (g) of the calibration's filtering posterior at the calibrated
    snapshots ``indices`` (default: all T): the median over its draws of the response at each
    draw's damage."""
    out = []
    for k in range(idata.posterior.sizes["time_min"]) if indices is None else indices:
        s = posterior_state(idata, k)
        out.append(float(np.median(response.peak_g(s["width_um"], s["depth_um"], s["stage"]))))
    return np.array(out)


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
