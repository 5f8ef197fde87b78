"""The PHM 2012 story, ``probrul phm2012``: the IEEE PHM 2012 challenge protocol (``shared/phm2012-protocol.md``).

::

    each test bearing of the protocol found in the data ──first `given` snapshots only──>
        FPT by the task's rule on those snapshots
    ``probrul predict`` at the truncation point (probrul.pipeline.predict.predict_bearing):
        learning bearings of the same operating condition (labelled) + the truncated test bearing
        (unlabelled: adaptation) ──prepare_task / fit_bddn (the template task's settings)──>
        posterior predictive r of the normalised RUL at the last window before truncation
        ──RUL_s = (t_w - t_FPT) r / (1 - r) + (t_w + dt - t_now)──> RUL draws in seconds;
        no FPT yet: every learning bearing's life, ISO 281-scaled, given survival to now
    draws ──Bayes action under the challenge's accuracy A──> one prediction per bearing
    beside the mean-life rule (absolute): mean post-FPT life of the same learning bearings minus
        the time since the test FPT (no FPT yet: mean life minus the time so far)
    and beside the trivial strategies of issue 15 on the same bearings (RUL = 0, the mean whole
        life of every learning bearing present minus now, half of that), and the life given
        survival alone (every learning bearing's life, ISO 281 + Weibull, given survival to now)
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
  condition) for the network. A bearing without an FPT before truncation gets the life model of
  all learning bearings given its survival (``probrul.inference.life``: ISO 281 carries lives
  across conditions); a condition without a learning bearing gets the mean-life rule, and the
  report says so.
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
from probrul.data.fpt import detect_fpt
from probrul.data.readers import data_info
from probrul.inference.decision import Loss
from probrul.inference.life import LifeModelError
from probrul.inference.phm2012 import LEARNING_SET, PROTOCOL, rms_rise
from probrul.pipeline.predict import predict_bearing
from probrul.reports._common import check_output_file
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
    learning_life_s: float | None = None  # every learning bearing present: mean whole life (the trivial strategies')
    life_s: float | None = None  # the life given survival to now alone (every learning bearing present), its Bayes action


def predict_protocol(
    template: Task,
    *,
    protocol: Mapping[str, tuple[int | None, float]] = PROTOCOL,
    learning_set: Sequence[str] = LEARNING_SET,
    cache_dir=None,
    progress: bool = True,
    method: str = "bddn",
) -> list[Prediction]:
    """One prediction per protocol test bearing present under the template's data root:
    ``probrul.pipeline.predict.predict_bearing`` at its truncation point, under the phm2012 loss.

    ``method`` is ``predict``'s: "bddn" trains on the learning bearings of the test bearing's
    condition; "physics", "life" and "stack" train nothing and learn from every learning bearing
    (ISO 281 carries lives across conditions).

    ``template`` gives the dataset, data root and every setting (FPT rule, calibration,
    network, variant, seed); its bearings are replaced by the protocol's.
    """
    def ref(name: str) -> BearingRef:
        return BearingRef(template.source[0].dataset, name)

    def present(names):
        return [n for n in names if not check_task_data(_with(template, [ref(n)], [], [ref(n)]))]

    all_learning = present(learning_set)
    learning_life = _mean_whole_life_s(template, all_learning)
    out = []
    for name in present(protocol):
        given, actual = protocol[name]
        condition = name.split("_")[0]
        learning = [b for b in all_learning if method != "bddn" or b.split("_")[0] == condition]
        record = template.load_record(_path(template, ref(name)))
        given = record.n_snapshots if given is None else int(given)
        dt = record.snapshot_interval_s
        t_now = float(record.t_s[given - 1]) + dt
        notes = []
        implied = given + round(actual / dt) if dt > 0 else None
        if record.n_snapshots > given and implied is not None and record.n_snapshots != implied:
            notes.append(f"the record has {record.n_snapshots} snapshots, the protocol's {given} given plus its actual "
                         f"RUL make {implied}: scored against the protocol's actual RUL")
        rise = rms_rise(record, given, template.fpt.rule)
        del record
        kw = dict(bearing=name, given=given, t_now_s=t_now, actual_s=actual, learning=tuple(learning), rms_rise=rise,
                  learning_life_s=learning_life)
        if not learning:
            notes.append("no learning bearing of this condition in the data")
            mean_life = _mean_life_rule(template, all_learning, None, t_now)
            out.append(Prediction(method="mean-life rule", fpt_s=None, predicted_s=mean_life, median_s=None,
                                  interval_s=None, mean_life_s=mean_life, note="; ".join(notes), **kw))
            continue
        task = _with(template, [ref(b) for b in learning], [ref(name)], [ref(name)], name=f"PHM2012-{name}")
        try:
            p = predict_bearing(task, ref(name), at_min=t_now / 60.0, loss=Loss("phm2012"), num_samples=NUM_SAMPLES,
                                cache_dir=cache_dir, progress=progress, life_sources=tuple(map(ref, all_learning)),
                                method=method)
        except LifeModelError as exc:
            notes.append(f"nothing to train and no life model ({exc})")
            mean_life = _mean_life_rule(template, learning, None, t_now)
            out.append(Prediction(method="mean-life rule", fpt_s=None, predicted_s=mean_life, median_s=None,
                                  interval_s=None, mean_life_s=mean_life, note="; ".join(notes), **kw))
            continue
        fpt_s = None if p.fpt_min is None else 60.0 * p.fpt_min
        notes += [p.note] if p.note else []
        # What the learning bearings' lives alone say given survival to now: where the record shows
        # no rise (RMS rise near 1), all there is to go on, whatever FPT the rule found.
        life = p if p.method in ("life given survival", "life") else _life_given_survival(
            task, ref(name), t_now, cache_dir, tuple(map(ref, all_learning)))
        out.append(Prediction(method=p.method, fpt_s=fpt_s, predicted_s=60.0 * p.point_min, median_s=60.0 * p.median_min,
                              interval_s=(60.0 * p.interval_min[0], 60.0 * p.interval_min[1]),
                              mean_life_s=_mean_life_rule(template, learning, fpt_s, t_now),
                              note="; ".join(notes) or None, life_s=None if life is None else 60.0 * life.point_min,
                              **kw))
    return out


def _life_given_survival(task: Task, bearing: BearingRef, t_now_s: float, cache_dir, life_sources):
    """``predict_bearing``'s "life" at now under the phm2012 loss, or None where the lives make no
    life model (fewer than two, or all alike)."""
    try:
        return predict_bearing(task, bearing, at_min=t_now_s / 60.0, loss=Loss("phm2012"), num_samples=NUM_SAMPLES,
                               cache_dir=cache_dir, progress=False, life_sources=life_sources, method="life")
    except LifeModelError:
        return None


def _path(task: Task, ref: BearingRef) -> Path:
    return require_task_data(_with(task, [ref], [], [ref]))[ref]


def _with(template: Task, source, adaptation, test, name: str | None = None) -> Task:
    # dataclasses.replace skips load_task's checks on purpose: in this protocol the truncated
    # test bearing is both the unlabelled adaptation data and the bearing scored.
    return dataclasses.replace(template, source=tuple(source), adaptation=tuple(adaptation), test=tuple(test),
                               name=name or template.name)


def _mean_whole_life_s(template: Task, learning: Sequence[str]) -> float | None:
    """The mean whole life (s) of ``learning`` (their metadata only), None if there is none."""
    lives = [60.0 * data_info(_path(template, BearingRef(template.source[0].dataset, n)), check=False)[0]["life_min"]
             for n in learning]
    return float(np.mean(lives)) if lives else None


def _mean_life_rule(template: Task, learning: Sequence[str], fpt_s: float | None, t_now: float) -> float:
    """Mean-life rule in seconds: the learning bearings' mean life after their FPT minus the time
    since the test FPT; without a test FPT (or learning FPTs), their mean whole life minus now."""
    lives, post_fpt = [], []
    for name in learning:
        ref = BearingRef(template.source[0].dataset, name)
        record = template.load_record(_path(template, ref))
        fixed = template.fpt.fixed(ref)
        fpt_min = fixed if fixed is not None else detect_fpt(record, template.fpt.rule).fpt_min
        lives.append(60.0 * record.life_min)
        if fpt_min is not None:
            post_fpt.append(60.0 * (record.life_min - fpt_min))
    if post_fpt and fpt_s is not None:
        return float(max(np.mean(post_fpt) - (t_now - fpt_s), 0.0))
    return float(max(np.mean(lives) - t_now, 0.0)) if lives else 0.0


def phm2012(template: Task, out: str | Path, *, command: str, cache_dir=None, progress: bool = True,
            method: str = "bddn") -> tuple[list[Prediction], Path]:
    """:func:`predict_protocol`, then reports/phm2012.md at ``out`` (``probrul.reports.phm2012``);
    ``out`` is checked before any work (OutputError)."""
    check_output_file(out)
    preds = predict_protocol(template, cache_dir=cache_dir, progress=progress, method=method)
    return preds, write_report(preds, out, command=command, template=template)
