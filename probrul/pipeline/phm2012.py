"""The PHM 2012 story, ``probrul phm2012``: the IEEE PHM 2012 challenge protocol (``shared/phm2012-protocol.md``).

::

    each test bearing of the protocol found in the data ──first `given` snapshots only──>
        FPT by the task's rule on those snapshots
    learning bearings of the same operating condition (labelled) + the truncated test bearing
        (unlabelled: adaptation) ──prepare_task / fit_bddn (the template task's settings)──>
        posterior predictive r of the normalised RUL at the last window before truncation
    r ──RUL_s = (t_w - t_FPT) r / (1 - r) + (t_w + dt - t_now)──> RUL draws in seconds
        ──Bayes action under the challenge's accuracy A──> one prediction per bearing
    beside the mean-life rule (absolute): mean post-FPT life of the same learning bearings minus
        the time since the test FPT (no FPT yet: mean life minus the time so far)
    ──phm2012_score──> reports/phm2012.md
    beside each prediction, the rise of the RMS (FPT rule's channel) by truncation over its healthy baseline:
        about 1 where the given snapshots show no degradation, so no model can read its RUL there

Choices the protocol leaves open (probrul's):

- The normalised label of a fit is linear from FPT to end of life, so a predicted r at time t_w
  since FPT t_FPT means end of life at t_w + (t_w - t_FPT) r / (1 - r); r is clipped to
  [0.01, 0.99] so that the conversion stays finite.
- The point prediction is the Bayes action: the RUL that maximises the posterior expected
  accuracy A of the challenge (late predictions cost four times as much per percent), found
  among the draws' own values. The median is reported beside it.
- Learning bearings come from the test bearing's own condition (the challenge's sets per
  condition). A bearing without an FPT before truncation, or a condition without a usable
  learning bearing, gets the mean-life rule, and the report says so.
- Times follow the data README: a snapshot covers 10 s, so "now" is the end of the last given
  snapshot, ``given x 10 s`` from the first, and the actual RUL counts from there.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from probrul.config import BearingRef, Task, check_task_data, require_task_data
from probrul.data.readers import load_bearing
from probrul.inference.decision import Loss
from probrul.inference.phm2012 import LEARNING_SET, PROTOCOL, rms_rise, rul_seconds
from probrul.metrics import interval_from_samples
from probrul.pipeline.fit import predict_test_bearing, prepare_task, train_prepared
from probrul.reports.phm2012 import write_report

NUM_SAMPLES = 200

@dataclass(frozen=True)
class Prediction:
    bearing: str
    given: int
    t_now_s: float
    actual_s: float
    fpt_s: float | None
    learning: tuple[str, ...]
    method: str  # "bddn <variant>" or "mean-life rule"
    predicted_s: float
    median_s: float | None
    interval_s: tuple[float, float] | None
    mean_life_s: float
    rms_rise: float
    note: str | None = None


def predict_protocol(
    template: Task,
    *,
    protocol: Mapping[str, tuple[int | None, float]] = PROTOCOL,
    learning_set: Sequence[str] = LEARNING_SET,
    cache_dir=None,
    progress: bool = True,
) -> list[Prediction]:
    """One prediction per protocol test bearing present under the template's data root.

    ``template`` gives the dataset, data root and every setting (FPT rule, calibration,
    network, variant, seed); its bearings are replaced by the protocol's.
    """
    def ref(name: str) -> BearingRef:
        return BearingRef(template.source[0].dataset, name)

    def present(names):
        return [n for n in names if not check_task_data(_with(template, [ref(n)], [], [ref(n)]))]

    out = []
    for name in present(protocol):
        given, actual = protocol[name]
        condition = name.split("_")[0]
        learning = present([b for b in learning_set if b.split("_")[0] == condition])
        record = load_bearing(_path(template, ref(name)))
        given = record.n_snapshots if given is None else int(given)
        dt = record.snapshot_interval_s
        t_now = float(record.t_s[given - 1]) + dt
        task = _with(template, [ref(b) for b in learning], [ref(name)], [ref(name)], name=f"PHM2012-{name}")
        prepared = prepare_task(task, cache_dir=cache_dir, progress=progress, truncate={ref(name): given}) if learning else None
        lives = prepared.lives if prepared else []
        test = lives[-1] if lives else None
        fpt_s = None if test is None or test.fpt_min is None else 60.0 * test.fpt_min
        sources = [life for life in lives if life.role == "source" and life.used]
        mean_life = _mean_life_rule(sources, learning, template, fpt_s, t_now)
        notes = []
        implied = given + round(actual / dt) if dt > 0 else None
        if record.n_snapshots > given and implied is not None and record.n_snapshots != implied:
            notes.append(f"the record has {record.n_snapshots} snapshots, the protocol's {given} given plus its actual "
                         f"RUL make {implied}: scored against the protocol's actual RUL")
        kw = dict(bearing=name, given=given, t_now_s=t_now, actual_s=actual, fpt_s=fpt_s, learning=tuple(learning),
                  mean_life_s=mean_life, rms_rise=rms_rise(record, given, template.fpt.rule))
        if prepared is None or not prepared.trainable:
            notes.append("no learning bearing of this condition in the data" if not learning else "; ".join(
                prepared.report["degenerate_reasons"]) or "nothing to train")
            out.append(Prediction(method="mean-life rule", predicted_s=mean_life, median_s=None, interval_s=None,
                                  note="; ".join(notes), **kw))
            continue
        fitted = train_prepared(prepared, task, progress=progress)
        r = predict_test_bearing(prepared, task, fitted, num_samples=NUM_SAMPLES, progress=progress)[0][:, -1]
        draws = rul_seconds(r, t_window_s=60.0 * float(test.t_min[-1]), t_fpt_s=fpt_s, t_now_s=t_now, dt_s=dt)
        lo, hi = interval_from_samples(draws[:, None], 0.9)
        out.append(Prediction(method=f"bddn {task.variant.name}", predicted_s=Loss("phm2012").action(draws),
                              median_s=float(np.median(draws)), interval_s=(float(lo[0]), float(hi[0])),
                              note="; ".join(notes) or None, **kw))
    return out


def _path(task: Task, ref: BearingRef) -> Path:
    return require_task_data(_with(task, [ref], [], [ref]))[ref]


def _with(template: Task, source, adaptation, test, name: str | None = None) -> Task:
    # dataclasses.replace skips load_task's checks on purpose: in this protocol the truncated
    # test bearing is both the unlabelled adaptation data and the bearing scored.
    return dataclasses.replace(template, source=tuple(source), adaptation=tuple(adaptation), test=tuple(test),
                               name=name or template.name)


def _mean_life_rule(sources, learning: Sequence[str], template: Task, fpt_s, t_now: float) -> float:
    """Mean-life rule in seconds; without an FPT (or sources with one), mean whole life minus now."""
    if sources and fpt_s is not None:
        post_fpt = np.mean([60.0 * (s.life_min - s.fpt_min) for s in sources])
        return float(max(post_fpt - (t_now - fpt_s), 0.0))
    lives = [60.0 * load_bearing(_path(template, BearingRef(template.source[0].dataset, b))).life_min
             for b in learning]
    return float(max(np.mean(lives) - t_now, 0.0)) if lives else 0.0


def phm2012(template: Task, out: str | Path, *, command: str, cache_dir=None, progress: bool = True
            ) -> tuple[list[Prediction], Path]:
    """:func:`predict_protocol`, then reports/phm2012.md at ``out`` (``probrul.reports.phm2012``)."""
    preds = predict_protocol(template, cache_dir=cache_dir, progress=progress)
    return preds, write_report(preds, out, command=command, template=template)
