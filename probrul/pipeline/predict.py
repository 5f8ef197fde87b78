"""The predict story, ``probrul predict BEARING --task TASK.toml [--at MINUTES]``: a bearing in
service, its record up to now, and how long it has left.

::

    BEARING's record ──first snapshots up to --at only──> FPT by the task's rule
    FPT fired, training bearings usable:
        task's source bearings (labelled) + BEARING's record so far (unlabelled: adaptation)
            ──prepare_task / fit_bddn (the task's settings)──> normalised RUL draws r at now
        r ──RUL = (t_w - t_FPT) r / (1 - r) + (t_w + dt - now)──> RUL draws (min)
    no FPT yet (the record shows no degradation):
        the source bearings' lives ──ISO 281 + Weibull (probrul.inference.life)──> life model
            ──conditioned on survival to now──> RUL draws (min)
    --method physics | trend | life | onset | stack instead: probrul.pipeline.prognosis at now, nothing trained
    draws ──Bayes action under --loss (probrul.inference.decision)──> point; 90 % central interval
    ──probrul.reports.predict──> OUT/prediction.json, OUT/rul.png (health indicator and forecast)

Nothing after ``--at`` is read: the record is cut before its FPT, inputs and calibration are
looked at (the calibration of the whole record, when cached, is read only at snapshots before
the cut: the filter is causal). The bearing is never one of its own training bearings: if the
task lists it as a source it is left out of them, and the prediction says so.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probrul.config import BearingRef, Task, require_task_data
from probrul.data.fpt import detect_fpt
from probrul.errors import ConfigError, DataError
from probrul.inference.decision import Loss
from probrul.inference.phm2012 import rul_seconds
from probrul.metrics import interval_from_samples
from probrul.pipeline.fit import predict_test_bearing, prepare_task, train_prepared
from probrul.pipeline.paths import default_cache_dir
from probrul.pipeline.prognosis import METHODS, PredictorPool
from probrul.reports.predict import write_prediction

NUM_SAMPLES = 200
LEVEL = 0.9


@dataclass(frozen=True)
class RulPrediction:
    """The RUL of one bearing at one time, as a distribution and a decision (minutes).

    Attributes:
        bearing: ``dataset:BearingC_N``.
        now_min: the end of the last snapshot read (min from the record's first).
        given: snapshots read.
        method: "bddn <variant>" or "life given survival".
        draws_min: (num_samples,) predictive RUL draws (min).
        point_min: the Bayes action of the draws under ``loss``.
        interval_min: the central ``level`` interval of the draws.
        fpt_min: the FPT found in the record so far, None if none yet.
        sources: the training bearings used.
        history_min, history_rms: (given,) the health indicator read: time and horizontal RMS (g).
    """

    bearing: str
    now_min: float
    given: int
    method: str
    loss: str
    point_min: float
    median_min: float
    interval_min: tuple[float, float]
    level: float
    fpt_min: float | None
    sources: tuple[str, ...]
    note: str | None
    draws_min: np.ndarray = field(repr=False)
    history_min: np.ndarray = field(repr=False)
    history_rms: np.ndarray = field(repr=False)

    def row(self) -> dict:
        """The JSON summary (no arrays)."""
        return {
            "bearing": self.bearing, "now_min": self.now_min, "given_snapshots": self.given, "method": self.method,
            "loss": self.loss, "rul_min": self.point_min, "median_min": self.median_min,
            "interval_min": list(self.interval_min), "level": self.level, "fpt_min": self.fpt_min,
            "sources": list(self.sources), "note": self.note,
        }


def snapshots_until(record, at_min: float | None) -> int:
    """How many snapshots of ``record`` lie wholly before ``at_min`` (all of them for None).

    As in the PHM 2012 data, a snapshot covers the interval to the next (10 s of PRONOSTIA), so
    snapshot i is read when ``t_i + dt <= at``; "now" is then the end of the last one read.

    Raises:
        ConfigError: ``at_min`` before the first snapshot's end or after the record's end.
    """
    dt_min = record.snapshot_interval_s / 60.0
    ends = np.asarray(record.t_s, dtype=float) / 60.0 + dt_min
    if at_min is None:
        return int(ends.size)
    if not (np.isfinite(at_min) and ends[0] <= at_min + 1e-9 and at_min <= ends[-1] + 1e-9):
        raise ConfigError(f"--at {at_min:g} min lies outside the record of {record.bearing} "
                          f"(its first snapshot ends at {ends[0]:g} min, its last at {ends[-1]:g}); give a time within it")
    return int(np.searchsorted(ends, at_min + 1e-9, side="right"))


def predict_bearing(
    task: Task,
    bearing: BearingRef,
    *,
    at_min: float | None = None,
    loss: Loss = Loss("symmetric"),
    num_samples: int = NUM_SAMPLES,
    cache_dir: str | os.PathLike | None = None,
    progress: bool = True,
    life_sources: tuple[BearingRef, ...] | None = None,
    inputs_cache: dict | None = None,
    method: str = "bddn",
) -> RulPrediction:
    """The RUL of ``bearing`` at ``at_min`` (default: the end of its record); module docstring.

    ``method``: "bddn" (the task's network, or the life given survival before FPT), or one of
    ``probrul.pipeline.prognosis.METHODS``: "physics", "trend", "life", "onset", "level" or "stack", at any time.

    ``life_sources``: the bearings whose whole lives make the life model (default the task's
    sources); ISO 281 scales them to the bearing's condition, so they may come from any condition.
    ``inputs_cache``: passed to ``prepare_task`` (features kept across calls with one task's settings).

    Raises:
        DataError: the bearing or a training bearing is missing, or fewer snapshots than a window.
        ConfigError: ``at_min`` outside the record; the task has no other source bearing.
    """
    sources = tuple(ref for ref in task.source if ref != bearing)
    notes = [f"{bearing} is a source bearing of {task.name}; left out of its training"] if len(sources) < len(
        task.source) else []
    if not sources:
        raise ConfigError(f"{task.path}: [task] source has no bearing besides {bearing} to learn from")
    service = dataclasses.replace(task, name=f"predict-{bearing.bearing}", source=sources, adaptation=(bearing,),
                                  test=(bearing,))
    paths = require_task_data(service)
    life_sources = tuple(ref for ref in (life_sources or sources) if ref != bearing)
    paths.update(require_task_data(dataclasses.replace(service, source=life_sources)))
    record = task.load_record(paths[bearing])  # its [data] layout, [bearing] rig and failure criterion
    given = snapshots_until(record, at_min)
    window = task.network.seq_len
    selected = record.head(given)
    if given < window:
        raise DataError(f"{paths[bearing]}: {given} snapshot(s) up to --at, fewer than a window of {window} "
                        "([network] seq_len); predict later in the record")
    now_min = float(record.t_s[given - 1] + record.snapshot_interval_s) / 60.0
    history_min = np.asarray(selected.t_s, dtype=float) / 60.0
    history_rms = np.sqrt(np.mean(np.asarray(selected.h, dtype=float) ** 2, axis=1))
    if method != "bddn":
        if method not in METHODS:
            raise ConfigError(f"--method must be bddn or one of {', '.join(METHODS)}, was {method!r}")
        fixed = task.fpt.fixed(bearing)
        fpt_min = fixed if fixed is not None or not task.fpt.rule.can_judge(given) else detect_fpt(
            selected, task.fpt.rule).fpt_min
        del record, selected
        draws, extra = _pool_prediction(task, method, bearing, now_min, sources, life_sources, paths,
                                        num_samples=num_samples, cache_dir=cache_dir, progress=progress)
        notes += extra
        return _prediction(task, bearing, now_min, given, method, loss, draws, fpt_min, sources, notes,
                           history_min, history_rms)
    del record, selected

    fpt_min, draws = None, None
    if task.fpt.fixed(bearing) is None and not task.fpt.rule.can_judge(given):
        notes.append(f"{given} snapshots are too few for the FPT rule's healthy baseline, so no degradation can "
                     "show yet: the RUL comes from the training bearings' lives given survival to now")
    else:
        prepared = prepare_task(service, cache_dir=cache_dir, progress=progress, truncate={bearing: given},
                                inputs_cache=inputs_cache)
        test, fpt_min = prepared.test, prepared.test.fpt_min
        if fpt_min is not None and prepared.trainable:
            fitted = train_prepared(prepared, service, progress=progress)
            r = predict_test_bearing(prepared, service, fitted, num_samples=num_samples, progress=progress)[0][:, -1]
            draws = rul_seconds(r, t_window_s=60.0 * float(test.t_min[-1]), t_fpt_s=60.0 * fpt_min,
                                t_now_s=60.0 * now_min, dt_s=60.0 * (now_min - history_min[-1])) / 60.0
            method = f"bddn {task.variant.name}"
        elif fpt_min is None:
            notes.append("no FPT yet: the record shows no degradation, so the RUL comes from the training "
                         "bearings' lives given survival to now")
        else:
            notes.append("; ".join(prepared.report["degenerate_reasons"]) or "nothing to train")
    if draws is None:
        pool = PredictorPool(task, paths, cache_dir=cache_dir or default_cache_dir(), num_samples=num_samples,
                             progress=progress)
        draws = pool.life(bearing, np.array([now_min]), life_sources)[:, 0]
        method = "life given survival"
    return _prediction(task, bearing, now_min, given, method, loss, draws, fpt_min, sources, notes, history_min,
                       history_rms)


def _prediction(task, bearing, now_min, given, method, loss, draws, fpt_min, sources, notes, history_min,
                history_rms) -> RulPrediction:
    lo, hi = interval_from_samples(draws[:, None], LEVEL)
    return RulPrediction(
        bearing=str(bearing), now_min=now_min, given=given, method=method, loss=str(loss),
        point_min=loss.action(draws), median_min=float(np.median(draws)), interval_min=(float(lo[0]), float(hi[0])),
        level=LEVEL, fpt_min=fpt_min, sources=tuple(map(str, sources)), note="; ".join(notes) or None,
        draws_min=draws, history_min=history_min, history_rms=history_rms,
    )


def _pool_prediction(task, method, bearing, now_min, sources, life_sources, paths, *, num_samples, cache_dir,
                     progress) -> tuple[np.ndarray, list[str]]:
    """Draws (min) and notes of physics, trend, life, onset, level or stack (``probrul.pipeline.prognosis``) at now."""
    pool = PredictorPool(task, paths, cache_dir=default_cache_dir() if cache_dir is None else cache_dir,
                         num_samples=num_samples, progress=progress)
    nows = np.array([now_min])
    if method == "physics":
        criterion, what = pool.physics_criterion(bearing, life_sources)
        run = pool.physics_runs(bearing, nows)[0].rul(criterion)
        return run.draws_min, [f"physics: {run.note()}; {what}"]
    if method == "life":
        return pool.life(bearing, nows, life_sources)[:, 0], []
    if method in ("onset", "trend", "level"):
        fpt = pool.fpt_by(bearing, now_min)
        note = [] if fpt is not None else [f"{method}: no FPT in the record so far, so the life given survival"]
        return pool.predict(method, bearing, nows, life_sources)[:, 0], note
    stacked = pool.stack(bearing, nows, sources)
    weights = ", ".join(f"{k} {v:.1f}" for k, v in stacked.weights.items())
    if stacked.conformal is not None:
        held = f"conformal on {stacked.conformal.bearings} held-out source bearing(s)"
    elif stacked.conformal_scores is not None:
        held = "no conformal step: it did not lower the held-out CRPS ({:.3f} without, {:.3f} with)".format(
            *stacked.conformal_scores)
    else:
        held = "no conformal step ([stack] interval = \"mixture\")"
    return stacked.draws_min[:, 0], [f"stack weights {weights} (chosen on the sources held out in turn); {held}"]


def predict(task: Task, bearing: BearingRef, out: str | os.PathLike, **kwargs) -> tuple[RulPrediction, Path, Path]:
    """:func:`predict_bearing`, then OUT/prediction.json and OUT/rul.png (``probrul.reports.predict``)."""
    prediction = predict_bearing(task, bearing, **kwargs)
    json_path, figure = write_prediction(prediction, Path(out))
    return prediction, json_path, figure
