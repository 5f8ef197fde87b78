"""Leave-one-bearing-out evaluation, ``probrul results --protocol lobo TEMPLATE.toml``: every bearing
of the data root predicted from all the others, causally.

::

    each bearing b of the root with an FPT (its whole record, hindsight, for the truth only):
        t_FPT, end of life t_EOL; scored at every calibrated snapshot after FPT (one a
        [calibration] cadence) and at the 25, 50 and 75 % checkpoints t_FPT + c (t_EOL - t_FPT)
        physics, life, stack (probrul.pipeline.prognosis): every snapshot, one run each, since
            they train nothing on b; the stack's weights and conformal fit come from the other
            bearings held out in turn, never from b
        bddn (``--methods`` bddn): at the three checkpoints only, by
            probrul.pipeline.predict.predict_bearing (a training per checkpoint, with b's record
            up to then as the unlabelled target: a training per snapshot would cost hours)
        truth: t_EOL - now; normalised by b's post-FPT life (for CRPS and intervals on [0, 1])
    beside two trivial predictors at the same times: the constant 0.5 and the mean-life rule (the
    other bearings' mean post-FPT life minus the time since b's FPT)
    ──probrul.reports.lobo──> reports/lobo.md and its reliability diagram

The costly parts are units of probrul.pipeline.executor (``--scheduler``), their outputs kept in
``<cache>/lobo/<key>/`` (:func:`lobo_dir`): per bearing, its calibration and its physics runs
at every post-FPT snapshot and at its held-out ones (``physics/<bearing>.npz``); per bearing and
checkpoint, a bddn training (``bddn/<bearing>-<percent>.npz``). Life, trend, onset and the stack
are fitted in the calling process from those (seconds).

Nothing after now enters a prediction: physics reads b's calibration (a causal filter) at now,
life conditions on b having survived to now, bddn reads b's record up to now. b's FPT and end of
life only place the scored times and score them. The constant 0.5 is exact at the 50 %
checkpoint by construction: on the normalised scale it knows b's life, which no predictor does.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probrul.atomic import atomic_path
from probrul.config import BearingRef, Task, require_task_data
from probrul.data.readers import data_info
from probrul.errors import ConfigError, ProbrulError
from probrul.metrics import crps_from_samples
from probrul.pipeline.calibrate import data_fingerprint, source_fingerprint
from probrul.pipeline.executor import Unit, run_units
from probrul.pipeline.paths import default_cache_dir
from probrul.pipeline.predict import predict_bearing
from probrul.pipeline.prognosis import METHODS, PredictorPool
from probrul.reports.lobo import write_lobo

CHECKPOINTS = (0.25, 0.5, 0.75)
LEVELS = (0.5, 0.8, 0.9, 0.95)
CONSTANT = 0.5
LOBO_METHODS = (*METHODS, "bddn")
DEFAULT_METHODS = METHODS
LOBO_ENTRY = "probrul.pipeline.lobo"  # the module whose import closure makes a LOBO unit's output


@dataclass(frozen=True)
class MethodScores:
    """One method's predictions of one bearing at its scored times (arrays (n,), minutes).

    ``crps``, ``width`` and the ``r_*`` arrays are on the normalised scale (RUL over the bearing's
    post-FPT life): ``r_true`` the truth, ``r_median`` the median prediction, ``r_mean_life`` the
    mean-life rule's; ``crps_constant`` and ``crps_mean_life`` score the trivial predictors at the
    same times (point predictions: their CRPS is their absolute error; ``r_constant`` is the
    constant's prediction); ``checkpoints`` maps each checkpoint fraction to the index of its
    scored time.
    """

    method: str
    now_min: np.ndarray
    true_min: np.ndarray
    median_min: np.ndarray
    crps: np.ndarray
    crps_constant: np.ndarray
    crps_mean_life: np.ndarray
    covered: dict  # nominal level -> (n,) truth inside the central interval
    width: dict  # nominal level -> (n,) interval width, normalised
    lower_min: np.ndarray  # the central 90 % interval
    upper_min: np.ndarray
    checkpoints: dict
    r_true: np.ndarray
    r_median: np.ndarray
    r_mean_life: np.ndarray
    note: str | None = None

    def mean(self, name: str) -> float:
        return float(np.mean(getattr(self, name)))

    @property
    def r_constant(self) -> np.ndarray:
        """The constant rule's prediction at the scored times, normalised."""
        return np.full_like(self.r_true, CONSTANT)

    @property
    def relative_error(self) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            return np.where(self.true_min > 0, np.abs(self.median_min - self.true_min) / self.true_min, np.nan)


@dataclass(frozen=True)
class LoboBearing:
    """Every method's scores of one held-out bearing, or why it was not scored."""

    bearing: str
    fpt_min: float | None
    end_min: float
    methods: dict = field(default_factory=dict)  # method -> MethodScores
    weights: dict | None = None  # the stack's, chosen on the other bearings
    conformal_scores: tuple[float, float] | None = None  # the stack's held-out CRPS without and with conformal
    conformal_used: bool = False
    note: str | None = None


def lobo(template: Task, *, methods: tuple[str, ...] = DEFAULT_METHODS, num_samples: int = 200,
         cache_dir: str | os.PathLike | None = None, progress: bool = True, **job) -> list[LoboBearing]:
    """Leave each bearing of ``template``'s data root out in turn (module docstring); ``template``
    gives the dataset, data root and every setting, its own bearings are ignored.

    The costly parts run first as units of ``probrul.pipeline.executor`` (``job``: the options of
    ``run_units``, default a local cluster): each bearing's calibration and physics runs, and each
    bddn training. Their outputs are kept under :func:`lobo_dir`, so a rerun with the same
    settings, data and code skips what is done; the scoring then reads them in this process.

    Raises:
        ProbrulError: some units failed (each named on stderr as it failed); the others are kept.
    """
    unknown = [m for m in methods if m not in LOBO_METHODS]
    if unknown or not methods:
        raise ConfigError(f"--methods takes some of {', '.join(LOBO_METHODS)}, got {', '.join(methods) or 'none'}")
    dataset = template.source[0].dataset
    root = template.data_root()
    names = sorted({row["bearing"] for row in data_info(root, check=False)})
    refs = [BearingRef(dataset, n) for n in names]
    if len(refs) < 3:
        raise ConfigError(f"{root}: leave-one-bearing-out needs at least 3 bearings, found {len(refs)}")
    paths = require_task_data(dataclasses.replace(template, source=tuple(refs), adaptation=(), test=(refs[0],)))
    cache_dir = default_cache_dir() if cache_dir is None else cache_dir
    pool = PredictorPool(template, paths, cache_dir=cache_dir, num_samples=num_samples, progress=progress)
    store = lobo_dir(template, paths, num_samples, cache_dir)
    units = _units(template, pool, refs, methods, num_samples, cache_dir, store)
    if units:
        summary = run_units(list(units.values()), desc="lobo", progress=progress, **job)
        if summary.failed:
            raise ProbrulError(f"{len(summary.failed)} of {len(units)} lobo unit(s) failed "
                               f"({', '.join(summary.failed)}); the others are kept in {store}: mend the cause and "
                               "run it again")
    for key, unit in units.items():
        if key[0] == "physics":
            pool.load_physics(key[1], unit.out)
    out = []
    for ref in refs:
        facts = pool.facts(ref)
        if facts.fpt_min is None:
            out.append(LoboBearing(str(ref), None, facts.life_min, note="the FPT rule never fires on its whole record"))
            continue
        others = tuple(r for r in refs if r != ref)
        with_fpt = [pool.facts(r) for r in others if pool.facts(r).fpt_min is not None]
        mean_life = float(np.mean([f.life_min - f.fpt_min for f in with_fpt]))
        span = facts.life_min - facts.fpt_min
        nows = facts.post_fpt_nows()
        scored, weights, stacked = {}, None, None
        for method in methods:
            if method == "bddn":
                preds = [np.load(units["bddn", ref, c].out) for c in CHECKPOINTS]
                times = np.array([float(p["now_min"]) for p in preds])
                draws = np.stack([p["draws_min"] for p in preds], axis=1)
                marks = dict(zip(CHECKPOINTS, range(len(CHECKPOINTS))))
                kinds = sorted({str(p["method"]) for p in preds})
                note = None if kinds == [f"bddn {template.variant.name}"] else "by " + ", ".join(kinds)
            else:
                if nows.size == 0:
                    continue
                times, note = nows, None
                if method == "stack":
                    stacked = pool.stack(ref, nows, others)
                    draws, weights = stacked.draws_min, stacked.weights
                else:
                    draws = pool.predict(method, ref, nows, others)
                marks = {c: int(np.argmin(np.abs(nows - (facts.fpt_min + c * span)))) for c in CHECKPOINTS}
            scored[method] = _scores(method, times, draws, facts.life_min, facts.fpt_min, mean_life, marks, note)
        out.append(LoboBearing(str(ref), facts.fpt_min, facts.life_min, scored, weights,
                               None if stacked is None else stacked.conformal_scores,
                               stacked is not None and stacked.conformal is not None,
                               None if scored else "no calibrated snapshot after its FPT"))
    return out


def lobo_dir(template: Task, paths: dict[BearingRef, Path], num_samples: int, cache_dir: str | os.PathLike) -> Path:
    """``<cache_dir>/lobo/<key>``: the units' outputs of one leave-one-bearing-out setting. The key
    is 16 hex digits over the template's settings (not its name, file or bearings, which no unit
    reads, nor [stack], which only the scoring in this process reads), ``num_samples``, every
    bearing's data and the code, so that changing any of them starts afresh."""
    settings = {f.name: repr(getattr(template, f.name)) for f in dataclasses.fields(template)
                if f.name not in ("name", "path", "source", "adaptation", "test", "stack")}
    blob = json.dumps({"settings": settings, "num_samples": num_samples,
                       "data": {str(ref): data_fingerprint(path) for ref, path in sorted(paths.items(), key=str)},
                       "code": source_fingerprint(LOBO_ENTRY)}, sort_keys=True)
    return Path(cache_dir) / "lobo" / hashlib.sha256(blob.encode()).hexdigest()[:16]


def _check_code(planned: str) -> None:
    """Refuse to run a unit with other code than the command that planned it (its outputs would
    carry the planned key)."""
    if source_fingerprint(LOBO_ENTRY) != planned:
        raise ConfigError("this worker's probrul code differs from where the command ran, so its output would be "
                          "filed under the wrong key; install the same probrul on every worker (and leave the files "
                          "alone while it runs), then run it again")


def _units(template: Task, pool: PredictorPool, refs: list[BearingRef], methods: tuple[str, ...], num_samples: int,
           cache_dir: str | os.PathLike, store: Path) -> dict[tuple, Unit]:
    """The executor's units, by (kind, bearing[, checkpoint]): a bearing's physics runs wherever
    physics or the stack (which holds every other bearing out) asks for them, and the bddn
    trainings at each checkpoint of every bearing with an FPT."""
    units, code = {}, source_fingerprint(LOBO_ENTRY)
    for ref in refs:
        facts = pool.facts(ref)
        if facts.fpt_min is None:
            continue
        if {"physics", "stack"} & set(methods) and facts.degrades:
            units["physics", ref] = Unit(f"{ref.bearing} physics", physics_unit,
                                         (template, ref, pool.paths[ref], num_samples, cache_dir, code),
                                         store / "physics" / f"{ref.bearing}.npz")
        if "bddn" in methods:
            task = dataclasses.replace(template, name=f"lobo-{ref.bearing}",
                                       source=tuple(r for r in refs if r != ref), adaptation=(ref,), test=(ref,))
            span = facts.life_min - facts.fpt_min
            for c in CHECKPOINTS:
                units["bddn", ref, c] = Unit(f"{ref.bearing} bddn at {c:.0%}", bddn_unit,
                                             (task, ref, facts.fpt_min + span * c, num_samples, cache_dir, code),
                                             store / "bddn" / f"{ref.bearing}-{round(100 * c)}.npz")
    return units


def physics_unit(template: Task, ref: BearingRef, path: Path, num_samples: int, cache_dir: str | os.PathLike,
                 code: str, out: Path) -> None:
    """One bearing's calibration (into the cache, if missing) and its physics runs at the times
    LOBO asks for (``PredictorPool.save_physics``): an executor unit, run where a worker is.
    ``code``: the planning command's source fingerprint (ConfigError if this worker's differs)."""
    _check_code(code)
    pool = PredictorPool(template, {ref: path}, cache_dir=cache_dir, num_samples=num_samples, progress=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    pool.save_physics(ref, out)


# Each bearing's measured network inputs, kept across the bddn units one process runs (keyed by
# file, snapshots, image size and channel: see probrul.pipeline.fit.prepare_task).
_INPUTS: dict = {}


def bddn_unit(task: Task, ref: BearingRef, at_min: float, num_samples: int, cache_dir: str | os.PathLike,
              code: str, out: Path) -> None:
    """One bddn training and prediction of ``ref`` at ``at_min`` (``predict_bearing``), its
    draws written to ``out`` (npz): an executor unit, run where a worker is (``code``: as
    :func:`physics_unit`'s)."""
    _check_code(code)
    p = predict_bearing(task, ref, at_min=at_min, num_samples=num_samples, cache_dir=cache_dir, progress=False,
                        inputs_cache=_INPUTS)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(out) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, now_min=p.now_min, draws_min=p.draws_min, method=p.method)


def results_lobo(template: Task, out: str | os.PathLike, *, command: str, **kwargs) -> tuple[list[LoboBearing], Path]:
    """:func:`lobo`, then the report at ``out`` (``probrul.reports.lobo``)."""
    rows = lobo(template, **kwargs)
    return rows, write_lobo(rows, Path(out), command=command, template=template, levels=LEVELS)


def _scores(method: str, now_min: np.ndarray, draws_min: np.ndarray, end_min: float, fpt_min: float,
            mean_life_min: float, checkpoints: dict, note: str | None) -> MethodScores:
    span = end_min - fpt_min
    true = np.maximum(end_min - now_min, 0.0)
    r_true, r = true / span, draws_min / span
    covered, width = {}, {}
    for level in LEVELS:
        lo, hi = np.quantile(r, [(1 - level) / 2, (1 + level) / 2], axis=0)
        covered[level] = (lo <= r_true) & (r_true <= hi)
        width[level] = hi - lo
    lo90, hi90 = np.quantile(draws_min, [0.05, 0.95], axis=0)
    mean_life_rul = np.maximum(mean_life_min - (now_min - fpt_min), 0.0) / span
    return MethodScores(
        method=method, now_min=now_min, true_min=true, median_min=np.median(draws_min, axis=0),
        crps=crps_from_samples(r, r_true), crps_constant=np.abs(CONSTANT - r_true),
        crps_mean_life=np.abs(mean_life_rul - r_true), covered=covered, width=width, lower_min=lo90, upper_min=hi90,
        checkpoints=checkpoints, r_true=r_true, r_median=np.median(r, axis=0), r_mean_life=mean_life_rul, note=note,
    )
