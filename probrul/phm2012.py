"""``probrul phm2012``: the IEEE PHM 2012 challenge protocol (``shared/phm2012-protocol.md``).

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

from probrul.atomic import atomic_path
from probrul.config import BearingRef, Task, check_task_data
from probrul.data.fpt import FptRule
from probrul.data.record import BearingRecord
from probrul.metrics import interval_from_samples, phm2012_score
from probrul.signal import rms

# test bearing -> (snapshots given, actual RUL in s) of the protocol; Bearing2_3..2_7 have no
# snapshot count there: their native test files are already truncated (None: keep all).
PROTOCOL: dict[str, tuple[int | None, float]] = {
    "Bearing1_3": (1802, 5730.0),
    "Bearing1_4": (1139, 339.0),
    "Bearing1_5": (2302, 1610.0),
    "Bearing1_6": (2302, 1460.0),
    "Bearing1_7": (1502, 7570.0),
    "Bearing2_3": (None, 7530.0),
    "Bearing2_4": (None, 1390.0),
    "Bearing2_5": (None, 3090.0),
    "Bearing2_6": (None, 1290.0),
    "Bearing2_7": (None, 580.0),
    "Bearing3_3": (352, 820.0),
}
LEARNING_SET = ("Bearing1_1", "Bearing1_2", "Bearing2_1", "Bearing2_2", "Bearing3_1", "Bearing3_2")
WINNER_SCORE = 0.3066  # the academic winner, as the protocol reports it
R_CLIP = (0.01, 0.99)
NUM_SAMPLES = 200
RECENT_SNAPSHOTS = 30  # 5 min of PRONOSTIA: long enough that one impulsive snapshot does not move the median


def accuracy(actual_s, predicted_s) -> np.ndarray:
    """The challenge's A for every pair (broadcast): ``phm2012_score``'s per-bearing accuracy."""
    actual, predicted = np.broadcast_arrays(np.asarray(actual_s, float), np.asarray(predicted_s, float))
    return phm2012_score(actual.ravel(), predicted.ravel()).accuracy.reshape(actual.shape)


def bayes_action(rul_draws_s: np.ndarray) -> float:
    """The candidate RUL (among the draws) of highest mean accuracy A over the draws taken as
    possible true RULs (draws <= 0 cannot be a true RUL and are left out as such)."""
    draws = np.asarray(rul_draws_s, dtype=float)
    truths = draws[draws > 0]
    if truths.size == 0:
        return float(np.max(draws))
    candidates = np.unique(draws)
    expected = accuracy(truths[None, :], candidates[:, None]).mean(axis=1)
    return float(candidates[int(np.argmax(expected))])


def rms_rise(record: BearingRecord, given: int, rule: FptRule) -> float:
    """Median RMS of the last ``RECENT_SNAPSHOTS`` of the ``given`` snapshots over that of the FPT
    rule's healthy baseline (its first B), on the rule's channel."""
    signal = record.h if rule.channel == "h" else record.v
    recent = rms(signal[max(given - RECENT_SNAPSHOTS, 0) : given])
    healthy = rms(signal[: max(rule.baseline(given), 1)])
    return float(np.median(recent) / np.median(healthy))


def rul_seconds(r: np.ndarray, *, t_window_s: float, t_fpt_s: float, t_now_s: float, dt_s: float) -> np.ndarray:
    """RUL draws (s) at ``t_now_s`` from normalised-RUL draws r at the window ending at ``t_window_s``."""
    r = np.clip(np.asarray(r, dtype=float), *R_CLIP)
    to_end = (t_window_s - t_fpt_s) * r / (1.0 - r)
    return np.maximum(to_end + t_window_s + dt_s - t_now_s, 0.0)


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
    from probrul.data.readers import load_bearing
    from probrul.inference.fit import prepare_task, predict_test_bearing, train_prepared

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
        out.append(Prediction(method=f"bddn {task.variant.name}", predicted_s=bayes_action(draws),
                              median_s=float(np.median(draws)), interval_s=(float(lo[0]), float(hi[0])),
                              note="; ".join(notes) or None, **kw))
    return out


def _path(task: Task, ref: BearingRef) -> Path:
    from probrul.config import require_task_data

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
    from probrul.data.readers import load_bearing

    lives = [60.0 * load_bearing(_path(template, BearingRef(template.source[0].dataset, b))).life_min
             for b in learning]
    return float(max(np.mean(lives) - t_now, 0.0)) if lives else 0.0


def markdown(preds: Sequence[Prediction], *, command: str, template: Task) -> str:
    """The table of reports/phm2012.md with both predictors' scores."""
    if not preds:
        return "# PHM 2012 protocol\n\nNo test bearing of the protocol was found in the data.\n"
    actual = np.array([p.actual_s for p in preds])
    model = phm2012_score(actual, np.array([p.predicted_s for p in preds]))
    rule = phm2012_score(actual, np.array([p.mean_life_s for p in preds]))
    lines = [
        "# PHM 2012 challenge protocol",
        "",
        "Generated by `probrul phm2012`; regenerate with:",
        "",
        "```",
        command,
        "```",
        "",
        f"Settings: {template.path} (variant {template.variant.name}, seed {template.seed}, "
        f"{template.network.iterations} training iterations, {template.network.interval} intervals, "
        f"elapsed time since FPT as an input: {'yes' if template.network.elapsed_input else 'no'}). "
        "Each test bearing is cut at the protocol's "
        "truncation point; the learning bearings of its condition are the labelled sources, its own truncated "
        "record the unlabelled adaptation data. Nothing after truncation is read (the calibration of the whole "
        "record is read only at snapshots before it: the filter is causal). The point prediction is the Bayes "
        "action under the challenge's accuracy A (probrul/phm2012.py). *RMS rise*: the median RMS of the last "
        f"{RECENT_SNAPSHOTS} given snapshots over that of the FPT rule's healthy baseline (channel "
        f"{template.fpt.rule.channel}); near 1, the given record shows no degradation, and its RUL can come only "
        "from the learning bearings' lives.",
        "",
        "| bearing | given | now (s) | FPT (s) | RMS rise | learning | method | predicted (s) | median [90 %] (s) | actual (s) "
        "| Er % | A | mean-life rule (s) | A rule |",
        "|---" * 14 + "|",
    ]
    for p, a, a_rule in zip(preds, model.accuracy, rule.accuracy):
        er = 100.0 * (p.actual_s - p.predicted_s) / p.actual_s
        band = "" if p.median_s is None else f"{p.median_s:.0f} [{p.interval_s[0]:.0f}, {p.interval_s[1]:.0f}]"
        fpt = "none" if p.fpt_s is None else f"{p.fpt_s:.0f}"
        lines.append(
            f"| {p.bearing} | {p.given} | {p.t_now_s:.0f} | {fpt} | {p.rms_rise:.2f} | {', '.join(p.learning) or 'none'} "
            f"| {p.method} "
            f"| {p.predicted_s:.0f} | {band} | {p.actual_s:.0f} | {er:.0f} | {a:.3f} | {p.mean_life_s:.0f} "
            f"| {a_rule:.3f} |"
        )
    lines += [
        "",
        f"**Score** (mean A over {len(preds)} bearings): probrul {model.score:.4f}; mean-life rule {rule.score:.4f}; "
        f"the challenge's reported academic winner {WINNER_SCORE} (on all 11 test bearings).",
        "",
    ]
    notes = [f"- {p.bearing}: {p.note}" for p in preds if p.note]
    if notes:
        lines += ["Notes:", "", *notes, ""]
    return "\n".join(lines)


def write_report(preds, path: str | Path, *, command: str, template: Task) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        tmp.write_text(markdown(preds, command=command, template=template))
    return path
