"""Leave-one-bearing-out evaluation, ``probrul results --protocol lobo TEMPLATE.toml``: every bearing
of the data root predicted from all the others, causally, at 25, 50 and 75 % of its life after FPT.

::

    each bearing b of the root with an FPT (its whole record, hindsight, for the truth only):
        t_FPT, end of life t_EOL; checkpoints t_c = t_FPT + c (t_EOL - t_FPT), c = 0.25, 0.5, 0.75
        at each t_c: probrul.pipeline.predict.predict_bearing(sources = every other bearing,
            b's record up to t_c only) ──> RUL draws (min)
        truth: t_EOL - now; normalised by b's post-FPT life (for CRPS and intervals on [0, 1])
    beside two trivial predictors at the same times: the constant 0.5 and the mean-life rule (the
    other bearings' mean post-FPT life minus the time since b's FPT)
    ──probrul.reports.lobo──> reports/lobo.md and its reliability diagram

Each prediction trains on the other bearings with b's record up to now as the unlabelled target,
so nothing after now enters it; b's FPT and end of life are used only to place the checkpoints and
to score. Scoring at every post-FPT snapshot would need a training per snapshot (or a network that
adapts without the target): this protocol scores the three checkpoints the issue names.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from probrul.config import BearingRef, Task, require_task_data
from probrul.data.fpt import detect_fpt
from probrul.data.readers import data_info
from probrul.errors import ConfigError
from probrul.metrics import crps_from_samples
from probrul.pipeline.predict import predict_bearing
from probrul.reports.lobo import write_lobo

CHECKPOINTS = (0.25, 0.5, 0.75)
LEVELS = (0.5, 0.8, 0.9, 0.95)
CONSTANT = 0.5


@dataclass(frozen=True)
class Checkpoint:
    """One prediction of one bearing: at ``fraction`` of its post-FPT life, times in minutes."""

    fraction: float
    now_min: float
    true_min: float
    method: str
    median_min: float
    interval_min: tuple[float, float]
    crps: float  # on the normalised scale (RUL / post-FPT life)
    crps_constant: float
    crps_mean_life: float
    covered: dict  # nominal level -> truth inside the central interval
    width: dict  # nominal level -> interval width, normalised
    draws_min: np.ndarray = field(repr=False)

    @property
    def relative_error(self) -> float:
        return abs(self.median_min - self.true_min) / self.true_min if self.true_min > 0 else float("nan")


@dataclass(frozen=True)
class LoboBearing:
    """Every checkpoint of one held-out bearing, or why it was not scored."""

    bearing: str
    fpt_min: float | None
    end_min: float
    checkpoints: tuple[Checkpoint, ...] = ()
    note: str | None = None


def lobo(template: Task, *, num_samples: int = 200, cache_dir: str | os.PathLike | None = None,
         progress: bool = True) -> list[LoboBearing]:
    """Leave each bearing of ``template``'s data root out in turn (module docstring); ``template``
    gives the dataset, data root and every setting, its own bearings are ignored."""
    dataset = template.source[0].dataset
    root = template.data_root()
    names = sorted({row["bearing"] for row in data_info(root, check=False)})
    refs = [BearingRef(dataset, n) for n in names]
    if len(refs) < 3:
        raise ConfigError(f"{root}: leave-one-bearing-out needs at least 3 bearings, found {len(refs)}")
    paths = require_task_data(dataclasses.replace(template, source=tuple(refs), adaptation=(), test=(refs[0],)))
    lives = {ref: _post_fpt(template, ref, paths[ref]) for ref in refs}
    out = []
    features: dict = {}  # every source's features, computed once for all 3 x (bearings - 1) trainings
    for ref in refs:
        fpt, end = lives[ref]
        if fpt is None:
            out.append(LoboBearing(str(ref), None, end, note="the FPT rule never fires on its whole record"))
            continue
        others = tuple(r for r in refs if r != ref)
        mean_life = float(np.mean([e - f for f, e in (lives[r] for r in others) if f is not None]))
        task = dataclasses.replace(template, name=f"lobo-{ref.bearing}", source=others, adaptation=(ref,), test=(ref,))
        span = end - fpt
        points = []
        for c in CHECKPOINTS:
            if progress:
                print(f"lobo: {ref} at {c:.0%} of its life after FPT", flush=True)
            p = predict_bearing(task, ref, at_min=fpt + c * span, num_samples=num_samples, cache_dir=cache_dir,
                                progress=progress, inputs_cache=features)
            true = max(end - p.now_min, 0.0)
            points.append(_checkpoint(c, p, true, span, mean_life - (p.now_min - fpt)))
        out.append(LoboBearing(str(ref), fpt, end, tuple(points)))
    return out


def results_lobo(template: Task, out: str | os.PathLike, *, command: str, **kwargs) -> tuple[list[LoboBearing], Path]:
    """:func:`lobo`, then the report at ``out`` (``probrul.reports.lobo``)."""
    rows = lobo(template, **kwargs)
    return rows, write_lobo(rows, Path(out), command=command, template=template, levels=LEVELS)


def _checkpoint(fraction: float, p, true_min: float, span_min: float, mean_life_min: float) -> Checkpoint:
    r_true = true_min / span_min
    r = p.draws_min / span_min
    covered, width = {}, {}
    for level in LEVELS:
        lo, hi = np.quantile(r, [(1 - level) / 2, (1 + level) / 2])
        covered[level] = bool(lo <= r_true <= hi)
        width[level] = float(hi - lo)
    point = lambda value: float(abs(value - r_true))  # noqa: E731  (CRPS of a point prediction)
    return Checkpoint(
        fraction=fraction, now_min=p.now_min, true_min=true_min, method=p.method, median_min=p.median_min,
        interval_min=p.interval_min, crps=float(crps_from_samples(r[:, None], np.array([r_true]))[0]),
        crps_constant=point(CONSTANT), crps_mean_life=point(max(mean_life_min, 0.0) / span_min),
        covered=covered, width=width, draws_min=p.draws_min,
    )


def _post_fpt(template: Task, ref: BearingRef, path: Path) -> tuple[float | None, float]:
    """(FPT, end of life) in minutes of the whole record (hindsight: placing and scoring only)."""
    record = template.load_record(path)
    fixed = template.fpt.fixed(ref)
    fpt = fixed if fixed is not None else detect_fpt(record, template.fpt.rule).fpt_min
    return fpt, float(record.t_s[-1] + record.snapshot_interval_s) / 60.0
