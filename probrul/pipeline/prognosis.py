"""Predictors that need no training per prediction, for ``probrul predict --method`` and the
leave-one-bearing-out protocol: physics RUL, the vibration peak's trend, life given survival
(since the start or since the FPT), and their stack.

::

    physics  the bearing's calibration run forward (probrul.pipeline.physics) until its
             simulated peak reaches a training bearing's simulated peak at that bearing's end
             of life (the criterion in the simulator's units, probrul.inference.physics_rul)
    trend    the log peak since the bearing's FPT found so far, a line with a prior from the
             training bearings' post-FPT records, to the rig's failure criterion
             (probrul.inference.trend); life where no FPT is found yet
    life     the training bearings' whole lives, ISO 281 + Weibull, given survival to now
             (probrul.inference.life)
    onset    the training bearings' lives after their FPT, ISO 281 + Weibull, given survival
             since the bearing's FPT found in its record so far; life where none is found yet
    level    how long the training bearings lasted once their vibration peak had reached the
             level this bearing's has reached now (probrul.inference.level); life where no FPT
             is found yet
    stack    a mixture of physics, trend, life, onset and level, weights chosen on held-out
             source bearings (probrul.inference.stacking), then a conformal distribution
             calibrated on the same held-out bearings (probrul.inference.conformal) where that
             lowers the held-out CRPS (each held-out bearing predicted by a conformal fit to the
             others; ``[stack] interval = "auto"``), always ("conformal") or never ("mixture")

Held out, for a target bearing b and its sources S: each source k in S is predicted at its
post-FPT snapshots (at most ``PER_BEARING``, evenly spaced) as b is, by physics (k's own
calibration, failing at the criterion of S minus k) and by trend, life, onset and level from S
minus k. Its FPT and end of life
are known (it is labelled); b's are never read. The same held-out predictions choose the stack's
weights and fit its conformal distribution, so both see only the sources.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from probrul.atomic import atomic_path
from probrul.config import BearingRef, Task
from probrul.config.bearing import dataset_rig
from probrul.data.fpt import detect_fpt
from probrul.errors import ConfigError
from probrul.inference.calibrate import select_snapshots
from probrul.inference.conformal import PER_BEARING, ConformalRul, evenly_spaced, fit_conformal
from probrul.inference.level import (WINDOW_MIN, LevelError, LevelReference, degradation_level, fit_level_reference,
                                     level_rul)
from probrul.inference.life import LifeModel, LifeModelError, equivalent_life, fit_life_model
from probrul.inference.physics_rul import Passage
from probrul.inference.stacking import choose_conformal, mixture, stack_weights
from probrul.inference.trend import TrendError, TrendPrior, fit_trend_prior, log_peak, trend_rul
from probrul.pipeline.physics import HORIZON_MIN, PhysicsPrognosis

METHODS = ("physics", "trend", "life", "onset", "level", "stack")
COMPONENTS = ("physics", "trend", "life", "onset", "level")


def failure_threshold_g(task: Task, record) -> float | None:
    """The failure criterion (g) of ``record``'s rig: the task's [bearing] table, else the
    catalogued rig of its dataset, else None (the trend's
    criterion is then learnt from the sources' ends)."""
    if task.bearing is not None:
        return task.bearing.failure_threshold_g
    rig = dataset_rig(record.dataset)
    return None if rig is None else rig.failure_threshold_g



@dataclass(frozen=True)
class BearingFacts:
    """What the pool knows of one bearing: its condition, life and FPT (hindsight, for sources)."""

    ref: BearingRef
    path: Path
    rpm: float
    load_n: float
    life_min: float
    fpt_min: float | None
    snapshot_min: float
    calibrated_min: np.ndarray  # start times (min) of the snapshots at the calibration cadence
    fpt_known_min: float | None = None  # when the FPT rule, run on the record so far, first fires
    exact_after_min: float = 0.0  # from then on a record so far has the whole record's baseline
    threshold_g: float | None = None  # its rig's failure criterion (failure_threshold_g)

    @property
    def degrades(self) -> bool:
        """Whether the record degrades: an FPT with calibrated snapshots after it."""
        return self.post_fpt_nows().size > 0

    def post_fpt_nows(self) -> np.ndarray:
        """Times (min) at which each calibrated snapshot from FPT on has been read, before the end."""
        if self.fpt_min is None:
            return np.zeros(0)
        ends = self.calibrated_min + self.snapshot_min
        return ends[(self.calibrated_min >= self.fpt_min - 1e-9) & (ends < self.life_min - 1e-9)]


@dataclass(frozen=True)
class StackedPrediction:
    """The stack at some times: draws (num_samples, n) (min), its weights, their held-out score
    (``probrul.inference.stacking.held_out_score``), the conformal fit (None where it was not
    used) and the held-out scores without and with it (None where not tried)."""

    draws_min: np.ndarray
    weights: dict
    held_out_crps: float
    conformal: ConformalRul | None
    conformal_scores: tuple[float, float] | None = None


class PredictorPool:
    """Physics, life and stacked RUL draws for the bearings of one task's data (module docstring).

    Args:
        task: settings ([calibration], [fpt], [stack], the rig); ``paths`` every bearing it may
            predict or learn from.
    """

    def __init__(self, task: Task, paths: dict[BearingRef, Path], *, cache_dir: str | os.PathLike,
                 num_samples: int = 200, progress: bool = True):
        self.task, self.paths, self.cache_dir = task, paths, cache_dir
        self.num_samples, self.progress = num_samples, progress
        self._facts: dict[BearingRef, BearingFacts] = {}
        self._physics: dict[BearingRef, PhysicsPrognosis] = {}
        self._physics_runs: dict = {}
        self._end_peaks: dict[BearingRef, float] = {}
        self._held_out: dict = {}
        self._life_models: dict = {}
        self._peaks: dict[BearingRef, tuple[np.ndarray, np.ndarray]] = {}
        self._trend_priors: dict = {}
        self._level_refs: dict = {}
        self._record_levels: dict[BearingRef, np.ndarray] = {}

    def facts(self, ref: BearingRef) -> BearingFacts:
        if ref not in self._facts:
            record = self.task.load_record(self.paths[ref])
            rule, fixed = self.task.fpt.rule, self.task.fpt.fixed(ref)
            dt_min = record.snapshot_interval_s / 60.0
            t_min = np.asarray(record.t_s, dtype=float) / 60.0
            if fixed is not None:
                fpt, known, exact = fixed, fixed, 0.0
            else:
                # The rule is causal once the record so far has the whole record's healthy baseline
                # (B = min(baseline_snapshots, fraction x n) snapshots): its first run of
                # run_length outside-band snapshots is then found as soon as the run is complete.
                found = detect_fpt(record, rule)
                fpt = found.fpt_min
                known = None if fpt is None else float(t_min[found.fpt_snapshot + rule.run_length - 1] + dt_min)
                n_exact = int(np.ceil(found.baseline_snapshots / rule.baseline_max_fraction))
                exact = float(t_min[min(n_exact, record.n_snapshots) - 1] + dt_min)
            idx = select_snapshots(record, self.task.calibration.cadence_s)
            threshold = failure_threshold_g(self.task, record)
            self._facts[ref] = BearingFacts(ref, self.paths[ref], float(record.rpm), float(record.load_n),
                                            float(record.life_min), fpt, dt_min, t_min[idx], known, exact, threshold)
            # The trend's inputs come from the same read of the record.
            self._peaks[ref] = (t_min + dt_min, log_peak(record.h, record.v))
        return self._facts[ref]

    def fpt_by(self, ref: BearingRef, now: float) -> float | None:
        """The FPT (min) the task's rule finds in ``ref``'s record up to ``now``, None if none yet."""
        facts = self.facts(ref)
        if now + 1e-9 >= facts.exact_after_min:
            return facts.fpt_min if facts.fpt_known_min is not None and facts.fpt_known_min <= now + 1e-9 else None
        record = self.task.load_record(self.paths[ref])  # a short record so far: its own, smaller baseline
        given = int(np.searchsorted(np.asarray(record.t_s) / 60.0 + facts.snapshot_min, now + 1e-9, side="right"))
        if not self.task.fpt.rule.can_judge(given):
            return None
        return detect_fpt(record.head(given), self.task.fpt.rule).fpt_min

    def _prognosis(self, ref: BearingRef) -> PhysicsPrognosis:
        if ref not in self._physics:
            self._physics[ref] = PhysicsPrognosis(self.task, ref, self.paths[ref], cache_dir=self.cache_dir,
                                                  progress=self.progress)
        return self._physics[ref]

    def physics_runs(self, ref: BearingRef, nows: np.ndarray) -> list[Passage]:
        """The forward paths of ``ref``'s calibration from each of ``nows`` (kept: the held-out
        sources of every target ask for the same ones)."""
        key = (ref, np.asarray(nows, dtype=float).tobytes())
        if key not in self._physics_runs:
            self._physics_runs[key] = self._prognosis(ref).passages(nows, self.num_samples)
        return self._physics_runs[key]

    def end_peak_g(self, ref: BearingRef) -> float:
        """``ref`` as a source of physics' criterion: its simulated peak (g) at its end of life."""
        if ref not in self._end_peaks:
            self._end_peaks[ref] = self._prognosis(ref).end_peak_g()
        return self._end_peaks[ref]

    def physics_criterion(self, ref: BearingRef, sources: tuple[BearingRef, ...]) -> tuple[np.ndarray, str]:
        """(num_samples,) each physics path's failure criterion (g) for ``ref``, and what it is.

        The simulated end-of-life peak of one of ``sources`` whose record degrades
        (``BearingFacts.degrades``: those that physics and the stack calibrate anyway), each
        on an equal share of the paths, in an order drawn from the task's seed. Where none
        degrades, ``ref``'s rig's own criterion (measured units, so only as good as the
        simulator's amplitude), else none: the damage caps alone (as trend and level fall back
        to the life where the sources make no reference).
        """
        degrading = [r for r in sorted(sources, key=str) if self.facts(r).degrades]
        if degrading:
            ends = np.array([self.end_peak_g(r) for r in degrading])
            order = np.random.default_rng([self.task.seed, 13]).permutation(self.num_samples)
            return ends[order % ends.size], (f"the criterion, {ends.min():.1f}-{ends.max():.1f} g of simulated peak, "
                                             f"from the ends of life of {len(degrading)} source(s)")
        rig = self.facts(ref).threshold_g
        what = "no source degrades, so " + ("the damage caps alone" if rig is None else f"the rig's criterion of {rig:g} g")
        return np.full(self.num_samples, np.inf if rig is None else rig), what

    def physics_nows(self, ref: BearingRef) -> list[np.ndarray]:
        """The times (min) at which predicting ``ref`` or holding it out asks for its physics:
        every post-FPT snapshot and the held-out ones (:meth:`held_out_nows`); none without an FPT."""
        nows = self.facts(ref).post_fpt_nows()
        return [nows, self.held_out_nows(ref)] if nows.size else []

    def save_physics(self, ref: BearingRef, out: Path) -> None:
        """Run ``ref``'s physics at :meth:`physics_nows`, and its end-of-life peak, and write
        them to ``out`` (npz, atomically), for :meth:`load_physics` in another process."""
        arrays = {"end_peak_g": np.array(self.end_peak_g(ref))}
        for i, nows in enumerate(self.physics_nows(ref)):
            runs = self.physics_runs(ref, nows)
            arrays[f"nows{i}"] = nows
            arrays[f"thresholds{i}"] = runs[0].thresholds_g
            arrays[f"crossing{i}"] = np.stack([r.crossing_min for r in runs])
            arrays[f"caps{i}"] = np.stack([r.caps_min for r in runs])
            arrays[f"horizon{i}"] = np.array([r.horizon_min for r in runs])
        with atomic_path(out) as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **arrays)

    def load_physics(self, ref: BearingRef, path: Path) -> None:
        """Keep what :meth:`save_physics` wrote, so :meth:`physics_runs` at those times and
        :meth:`end_peak_g` read it."""
        with np.load(path) as f:
            self._end_peaks[ref] = float(f["end_peak_g"])
            for i in range(sum(name.startswith("nows") for name in f.files)):
                runs = [Passage(f[f"thresholds{i}"], c, k, float(h))
                        for c, k, h in zip(f[f"crossing{i}"], f[f"caps{i}"], f[f"horizon{i}"])]
                self._physics_runs[(ref, np.asarray(f[f"nows{i}"], dtype=float).tobytes())] = runs

    def physics(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> np.ndarray:
        """(num_samples, n) physics RUL draws (min) of ``ref`` at ``nows``, failing at the
        criterion learnt from ``sources`` (:meth:`physics_criterion`)."""
        criterion, _ = self.physics_criterion(ref, sources)
        return np.stack([p.rul(criterion).draws_min for p in self.physics_runs(ref, nows)], axis=1)

    def life_model(self, target: BearingRef, sources: tuple[BearingRef, ...]) -> LifeModel:
        """The Weibull life model of ``sources``' lives, referred to ``target``'s condition."""
        key = (target, frozenset(sources))
        if key not in self._life_models:
            rows = [self.facts(r) for r in sources]
            me = self.facts(target)
            self._life_models[key] = fit_life_model([60.0 * r.life_min for r in rows], [r.rpm for r in rows],
                                                    [r.load_n for r in rows], rpm_ref=me.rpm, load_ref_n=me.load_n,
                                                    seed=self.task.seed)
        return self._life_models[key]

    def life(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> np.ndarray:
        """(num_samples, n) life-given-survival RUL draws (min) of ``ref`` at ``nows``."""
        model, me = self.life_model(ref, sources), self.facts(ref)
        rng = np.random.default_rng([self.task.seed, 5])
        return np.stack([model.rul_draws(60.0 * t, me.rpm, me.load_n, self.num_samples, rng) / 60.0 for t in nows],
                        axis=1)

    def onset_model(self, target: BearingRef, sources: tuple[BearingRef, ...]) -> LifeModel:
        """The Weibull life model of ``sources``' lives after their FPT, at ``target``'s condition."""
        key = ("onset", target, frozenset(sources))
        if key not in self._life_models:
            rows = [f for f in map(self.facts, sources) if f.fpt_min is not None]
            me = self.facts(target)
            self._life_models[key] = fit_life_model([60.0 * (f.life_min - f.fpt_min) for f in rows],
                                                    [f.rpm for f in rows], [f.load_n for f in rows], rpm_ref=me.rpm,
                                                    load_ref_n=me.load_n, seed=self.task.seed)
        return self._life_models[key]

    def onset(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> np.ndarray:
        """(num_samples, n) RUL draws (min): the sources' lives after FPT given survival since
        ``ref``'s FPT, where the record so far has one; the life given survival where not yet, or
        where fewer than two sources with an FPT make no onset model."""
        out = self.life(ref, nows, sources)
        try:
            model = self.onset_model(ref, sources)
        except LifeModelError:
            return out
        me = self.facts(ref)
        rng = np.random.default_rng([self.task.seed, 6])
        for j, now in enumerate(nows):
            fpt = self.fpt_by(ref, float(now))
            if fpt is not None:
                out[:, j] = model.rul_draws(60.0 * (now - fpt), me.rpm, me.load_n, self.num_samples, rng) / 60.0
        return out

    def peaks(self, ref: BearingRef) -> tuple[np.ndarray, np.ndarray]:
        """``ref``'s snapshot end times (min) and their log peaks (log g)."""
        self.facts(ref)
        return self._peaks[ref]

    def _post_fpt_sources(self, target: BearingRef, sources: tuple[BearingRef, ...]):
        """Per source with an FPT: (its facts, the mask of its snapshots from the FPT on, the ISO 281
        factor that carries its time to ``target``'s condition)."""
        me = self.facts(target)
        for f in map(self.facts, sources):
            if f.fpt_min is not None:
                ends = self.peaks(f.ref)[0]
                yield (f, ends - f.snapshot_min >= f.fpt_min - 1e-9,
                       float(equivalent_life(1.0, f.rpm, f.load_n, rpm_ref=me.rpm, load_ref_n=me.load_n)))

    def trend_prior(self, target: BearingRef, sources: tuple[BearingRef, ...]) -> tuple[TrendPrior, float]:
        """The line prior of the sources' post-FPT peaks in ``target``'s time (ISO 281), and the
        criterion (log g): the rig's, else the sources' median log peak at their end."""
        key = (target, frozenset(sources))
        if key not in self._trend_priors:
            taus, ys, ends = [], [], []
            for f, post, scale in self._post_fpt_sources(target, sources):
                t, y = self.peaks(f.ref)
                taus.append((t[post] - f.snapshot_min - f.fpt_min) * scale)
                ys.append(y[post])
                ends.append(y[-1])
            threshold = self.facts(target).threshold_g
            prior = fit_trend_prior(taus, ys)
            self._trend_priors[key] = (prior, float(np.median(ends)) if threshold is None else float(np.log(threshold)))
        return self._trend_priors[key]

    def trend(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> np.ndarray:
        """(num_samples, n) RUL draws (min): the peak's trend since ``ref``'s FPT found so far; the
        life given survival where none is found yet, or where the sources make no trend prior."""
        out = self.life(ref, nows, sources)
        try:
            prior, threshold = self.trend_prior(ref, sources)
        except TrendError:
            return out
        ends, y = self.peaks(ref)
        snapshot = self.facts(ref).snapshot_min
        rng = np.random.default_rng([self.task.seed, 8])
        for j, now in enumerate(nows):
            fpt = self.fpt_by(ref, float(now))
            if fpt is None:
                continue
            seen = (ends <= now + 1e-9) & (ends - snapshot >= fpt - 1e-9)
            tau = ends[seen] - snapshot - fpt
            out[:, j] = trend_rul(tau, y[seen], float(now) - fpt, prior, log_threshold_g=threshold,
                                  num_samples=self.num_samples, rng=rng, horizon_min=HORIZON_MIN)
        return out

    def level_at(self, ref: BearingRef, now: float) -> float:
        """``ref``'s degradation level (log g above healthy) from its record up to ``now`` alone, its
        healthy baseline the FPT rule's on that record."""
        y = self.peaks(ref)[1]
        seen = max(int(np.searchsorted(self.peaks(ref)[0], now + 1e-9, side="right")), 1)
        baseline = max(1, self.task.fpt.rule.baseline(seen))
        if baseline == max(1, self.task.fpt.rule.baseline(y.size)):
            # the same baseline as the whole record's: its level at now read nothing after now
            return float(self._levels(ref)[seen - 1])
        return float(degradation_level(y[:seen], baseline_snapshots=baseline,
                                       window_snapshots=self._level_window(ref))[-1])

    def _level_window(self, ref: BearingRef) -> int:
        return max(1, round(WINDOW_MIN / self.facts(ref).snapshot_min))

    def _levels(self, ref: BearingRef) -> np.ndarray:
        """The level of each snapshot of ``ref``'s whole record (kept: every target's reference reads it)."""
        if ref not in self._record_levels:
            y = self.peaks(ref)[1]
            baseline = max(1, self.task.fpt.rule.baseline(y.size))
            self._record_levels[ref] = degradation_level(y, baseline_snapshots=baseline,
                                                         window_snapshots=self._level_window(ref))
        return self._record_levels[ref]

    def level_reference(self, target: BearingRef, sources: tuple[BearingRef, ...]) -> LevelReference:
        """The sources' levels and RULs from their FPT on, in ``target``'s time (ISO 281)."""
        key = (target, frozenset(sources))
        if key not in self._level_refs:
            levels, ruls = [], []
            for f, post, scale in self._post_fpt_sources(target, sources):
                levels.append(self._levels(f.ref)[post])
                ruls.append((f.life_min - self.peaks(f.ref)[0][post]) * scale)
            self._level_refs[key] = fit_level_reference(levels, ruls)
        return self._level_refs[key]

    def level(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> np.ndarray:
        """(num_samples, n) RUL draws (min): the sources' RULs at the level ``ref`` has reached by
        each now; the life given survival where no FPT is found yet, or where the sources make no
        level reference."""
        out = self.life(ref, nows, sources)
        try:
            reference = self.level_reference(ref, sources)
        except LevelError:
            return out
        rng = np.random.default_rng([self.task.seed, 9])
        for j, now in enumerate(nows):
            if self.fpt_by(ref, float(now)) is not None:
                out[:, j] = level_rul(reference, self.level_at(ref, float(now)), self.num_samples, rng)
        return out

    def components(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> list[np.ndarray]:
        """Draws of each of :data:`COMPONENTS` at ``nows``."""
        return [self.physics(ref, nows, sources), self.trend(ref, nows, sources), self.life(ref, nows, sources),
                self.onset(ref, nows, sources), self.level(ref, nows, sources)]

    def held_out_nows(self, ref: BearingRef) -> np.ndarray:
        """The post-FPT times (min) at which ``ref`` is predicted when held out: at most
        ``PER_BEARING``, evenly spaced."""
        nows = self.facts(ref).post_fpt_nows()
        return nows[evenly_spaced(nows.size, PER_BEARING)]

    def held_out(self, sources: tuple[BearingRef, ...]):
        """Per source with an FPT: (components at its post-FPT snapshots, truths, post-FPT life)."""
        key = frozenset(sources)
        if key not in self._held_out:
            rows = []
            for k in sources:
                facts = self.facts(k)
                nows = self.held_out_nows(k)
                if nows.size == 0:
                    continue
                others = tuple(r for r in sources if r != k)
                try:
                    components = self.components(k, nows, others)
                except LifeModelError:  # the others' lives make no life model (too few, or all equal)
                    continue
                rows.append((components, facts.life_min - nows, facts.life_min - facts.fpt_min))
            if not rows:
                raise ConfigError(f"{self.task.path}: no source bearing has an FPT and a life model of the others, so "
                                  "nothing can weigh the stack; add source bearings")
            self._held_out[key] = rows
        return self._held_out[key]

    def stack(self, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> StackedPrediction:
        """The stacked prediction of ``ref`` at ``nows`` from ``sources`` (module docstring)."""
        if len(sources) < 3:
            raise ConfigError(f"{self.task.path}: stacking holds each source out in turn and fits a life model to "
                              f"the others, so it needs at least 3 source bearings, got {len(sources)}; add sources to "
                              "[task] source (any condition: ISO 281 scales their lives)")
        rows = self.held_out(sources)
        weights, score = stack_weights([r[0] for r in rows], [r[1] for r in rows], [r[2] for r in rows],
                                       num_samples=self.num_samples, seed=self.task.seed)
        rng = np.random.default_rng([self.task.seed, 7])
        draws = mixture(self.components(ref, nows, sources), weights, self.num_samples, rng)
        conformal, tried, interval = None, None, self.task.stack.interval
        if interval != "mixture":
            held = [mixture(r[0], weights, self.num_samples, rng) for r in rows]
            offset = self.facts(ref).snapshot_min
            if interval == "auto":
                conformal, *scores = choose_conformal([r[1] for r in rows], held, [r[2] for r in rows],
                                                      offset_min=offset, num_samples=self.num_samples)
                tried = tuple(scores)
            else:
                conformal = fit_conformal([r[1] for r in rows], held, offset_min=offset)
            if conformal is not None:
                draws = np.stack([conformal.draws(draws[:, j], self.num_samples) for j in range(draws.shape[1])],
                                 axis=1)
        return StackedPrediction(draws, dict(zip(COMPONENTS, map(float, weights))), score, conformal, tried)

    def predict(self, method: str, ref: BearingRef, nows: np.ndarray, sources: tuple[BearingRef, ...]) -> np.ndarray:
        """(num_samples, n) draws (min) of ``method`` (one of :data:`METHODS`)."""
        if method == "physics":
            return self.physics(ref, nows, sources)
        if method == "trend":
            return self.trend(ref, nows, sources)
        if method == "life":
            return self.life(ref, nows, sources)
        if method == "onset":
            return self.onset(ref, nows, sources)
        if method == "level":
            return self.level(ref, nows, sources)
        if method == "stack":
            return self.stack(ref, nows, sources).draws_min
        raise ConfigError(f"method must be one of {', '.join(METHODS)}, was {method!r}")
