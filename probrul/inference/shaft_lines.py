"""Shaft lines of a whole record: how far its 1x and 2x lines rise over the healthy start's, and how fast.

Unbalance, misalignment and looseness put sinusoids at 1x and 2x the shaft rate; a steady
unbalance keeps them, a looseness that develops with wear grows them. The per-snapshot
summaries ``shaft_1x_v`` and ``shaft_2x_v`` (``probrul.models.likelihood``) see a line
against one snapshot's half orders, whose power scatters by a factor of e either way; a
filter that must find a line's start, its growth rate and its horizontal share in that
scatter, beside the defect's own state, loses one or the other (on an independent case, one
calibration seed tracked the lines and lost the defect, the next the reverse). Read over the
whole record the lines are plain: this module measures them, and the criticism places the
``shaft_modulation`` priors there (``probrul.inference.criticism.fit_model``, as it places
the slip on the envelope's lines).

Per snapshot, the least-squares power P_k of a sine and a cosine at each order k of
``probrul.models.likelihood.SHAFT_ORDERS`` (1x, 1.5x, 2x, 2.5x), each channel, in a running
median over ``SMOOTH`` snapshots. The healthy line is the median of P_1 over the baseline snapshots (the learned
rig's background draws it), the floor the mean of the half orders. What a model must add is
the excess E = P_1 - healthy; a snapshot shows it where E stands ``VISIBLE`` times over the
healthy line and the floor together. With at least ``MIN_VISIBLE`` such snapshots: the
growth rate and the start amplitude are the Theil-Sen line (scipy) of log sqrt(E) over time
there, robust to the snapshots a defect's impacts lift; the 2x amplitude and the horizontal
share are the medians of the ratios of the 2x and the horizontal excess to that of 1x. The
line so fitted must also be hidden where the record shows none: if it would stand out on more
than ``MAX_UNSEEN`` of the snapshots where it should, with none there, the fit is not the
record's line (a line seen only over the last hours of a life, where the fit's slope cannot
be told from its scatter, would be put there from the first snapshot) and nothing is located.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
from scipy.stats import theilslopes

from probrul.data.record import BearingRecord
from probrul.models.likelihood import SHAFT_MIN_REVOLUTIONS, shaft_order_powers

SMOOTH = 5  # snapshots of the running median of each order's power
VISIBLE = 4.0  # a line 6 dB over what the healthy rig already carries there
MIN_VISIBLE = 5
MAX_UNSEEN = 0.25


@dataclass(frozen=True)
class ShaftLines:
    """The lines a model must add to a record's healthy ones (module docstring).

    Attributes:
        start_1x_g: 1x amplitude (g, vertical) at the record's first snapshot, on the fitted growth.
        growth_per_min: the fitted growth rate (1/min, >= 0); ``growth_interval`` its 95 % interval.
        ratio_2x: 2x over 1x amplitude, or None where 2x never stands out.
        gain_h: horizontal over vertical 1x amplitude, or None where the horizontal shows none.
        visible: how many snapshots show the 1x line.
    """

    start_1x_g: float
    growth_per_min: float
    growth_interval: tuple[float, float]
    ratio_2x: float | None
    gain_h: float | None
    visible: int


def located_shaft_lines(record: BearingRecord, baseline: int, snapshots: np.ndarray | None = None) -> ShaftLines | None:
    """The shaft lines ``record`` adds over its first ``baseline`` snapshots, or None: a
    snapshot shorter than ``SHAFT_MIN_REVOLUTIONS`` revolutions, or a 1x line in fewer than
    ``MIN_VISIBLE`` snapshots (or one the fit cannot hide where it is not seen).

    ``snapshots``: indices of the snapshots to read (a calibration's,
    ``probrul.inference.calibrate.select_snapshots``; default all); ``baseline`` counts among them.
    """
    idx = np.arange(record.v.shape[0]) if snapshots is None else np.asarray(snapshots)
    n_samples = record.v.shape[-1]
    if n_samples / record.fs_hz * record.rpm / 60.0 < SHAFT_MIN_REVOLUTIONS or idx.size <= baseline:
        return None
    excess, floor, healthy = {}, {}, {}
    for channel in ("h", "v"):
        x = np.asarray(getattr(record, channel)[idx], dtype=float)
        p = median_filter(shaft_order_powers(x, record.fs_hz, record.rpm), size=(SMOOTH, 1), mode="nearest")
        for k, order in ((0, "1x"), (2, "2x")):
            healthy[channel, order] = float(np.median(p[:baseline, k]))
            excess[channel, order] = p[:, k] - healthy[channel, order]
        floor[channel] = 0.5 * (p[:, 1] + p[:, 3])
    shows = {key: excess[key] > VISIBLE * (healthy[key] + floor[key[0]]) for key in excess}
    visible = shows["v", "1x"]
    visible[:baseline] = False
    if visible.sum() < MIN_VISIBLE:
        return None
    t_min = np.asarray(record.t_s, dtype=float)[idx] / 60.0
    log_amp = 0.5 * np.log(excess["v", "1x"][visible])
    slope, intercept, low, high = theilslopes(log_amp, t_min[visible])
    growth = max(float(slope), 0.0)
    start = math.exp(intercept + growth * t_min[0]) if slope > 0 else float(np.exp(np.median(log_amp)))
    fitted = start**2 * np.exp(2 * growth * (t_min - t_min[0]))
    would_show = fitted > VISIBLE * (healthy["v", "1x"] + floor["v"])
    would_show[:baseline] = False
    if np.sum(would_show & ~visible) > MAX_UNSEEN * max(int(would_show.sum()), 1):
        return None

    def ratio(key) -> float | None:
        both = visible & shows[key]
        if both.sum() < MIN_VISIBLE:
            return None
        return float(np.median(np.sqrt(excess[key][both] / excess["v", "1x"][both])))

    return ShaftLines(start_1x_g=start, growth_per_min=growth, growth_interval=(max(float(low), 0.0), max(float(high), 0.0)),
                      ratio_2x=ratio(("v", "2x")), gain_h=ratio(("h", "1x")), visible=int(visible.sum()))
