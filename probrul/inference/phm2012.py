"""The IEEE PHM 2012 challenge's protocol (``shared/phm2012-protocol.md``) as data, and its
conversions: truncation points, normalised RUL to seconds, and the RMS rise of a truncated record
(the Bayes action under the challenge's accuracy is ``probrul.inference.decision.Loss("phm2012")``). The protocol run itself is
``probrul.pipeline.phm2012``."""

from __future__ import annotations

import numpy as np

from probrul.data.fpt import FptRule
from probrul.data.record import BearingRecord
from probrul.signal import rms

# test bearing -> (snapshots given, actual RUL in s) of the protocol (shared/phm2012-protocol.md;
# the .npz files carry the same as n_snapshots_truncated_test_set and official_rul_s_at_truncation).
# A record longer than its count (the challenge's full test set runs on to failure) is cut there.
# A custom protocol may give None: keep the whole record.
PROTOCOL: dict[str, tuple[int | None, float]] = {
    "Bearing1_3": (1802, 5730.0),
    "Bearing1_4": (1139, 339.0),
    "Bearing1_5": (2302, 1610.0),
    "Bearing1_6": (2302, 1460.0),
    "Bearing1_7": (1502, 7570.0),
    "Bearing2_3": (1202, 7530.0),
    "Bearing2_4": (612, 1390.0),
    "Bearing2_5": (2002, 3090.0),
    "Bearing2_6": (572, 1290.0),
    "Bearing2_7": (172, 580.0),
    "Bearing3_3": (352, 820.0),
}
LEARNING_SET = ("Bearing1_1", "Bearing1_2", "Bearing2_1", "Bearing2_2", "Bearing3_1", "Bearing3_2")
WINNER_SCORE = 0.3066  # the academic winner, as the protocol reports it
R_CLIP = (0.01, 0.99)
RECENT_SNAPSHOTS = 30  # 5 min of PRONOSTIA: long enough that one impulsive snapshot does not move the median


def trivial_strategies(t_now_s: np.ndarray, mean_learning_life_s: float) -> dict[str, np.ndarray]:
    """The trivial predictions (s) of issue 15 for test bearings at ``t_now_s`` (s since their first
    snapshot): RUL = 0; the learning bearings' mean whole life minus the time so far (0 once past
    it); and half of that. Scored like any prediction, they are the floor a method must clear: on
    the challenge's asymmetric accuracy, RUL = 0 alone scores 0.031 (every Er is 100 %)."""
    t_now_s = np.asarray(t_now_s, dtype=float)
    rest = np.maximum(float(mean_learning_life_s) - t_now_s, 0.0)
    return {"RUL = 0": np.zeros_like(t_now_s), "mean learning life minus now": rest, "half of that": 0.5 * rest}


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
