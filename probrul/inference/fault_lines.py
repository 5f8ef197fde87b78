"""Fault-line checks of a whole record: the line statistics of ``probrul.inference.line_spectrum``
for the measured record and for replicated records drawn from a calibration's one-step-ahead
predictive, so that ``probrul.inference.criticism`` checks them like any other summary.

Replicates: at each late step, particles drawn by the weights of the step before (the filter's
one-step-ahead predictive, as ``criticism.predictive``) are simulated through the calibration's
own likelihood (rig, background, ensemble member at random), and their SES averaged over the
late steps as for the data. The replicated statistics are an average over snapshots and
harmonics, so the checks read them as Gaussian (mean and sd of ``line_replicates`` draws), with a
persistent model-form bias added in quadrature (``criticism.CriticismConfig``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from probrul.data.record import BearingRecord
from probrul.inference.calibrate import Calibration, SimulatorLikelihood
from probrul.inference.line_spectrum import LATE_FRACTION, LINE_NAMES, MIN_LATE, LateSpectrum, line_statistics

# A family standing out more than the model predicts is a misfit; less, the model's outer race.
ONE_SIDED_LINES = ("line:bpfi_over_bpfo", "line:ball_over_bpfo")


@dataclass(frozen=True)
class LineReplicates:
    """Observed (S,) and replicated (R, S) line statistics, named by ``names`` (``LINE_NAMES``)."""

    names: tuple[str, ...]
    observed: np.ndarray
    draws: np.ndarray


def record_lines(cal: Calibration, record: BearingRecord, *, replicates: int, rng: np.random.Generator) -> LineReplicates:
    """The line statistics of ``record``'s late life and of ``replicates`` replicated records
    from ``cal``'s one-step-ahead predictive (module docstring)."""
    cfg = cal.config
    idx = np.asarray(cal.snapshot_index)
    r = cal.result
    n_steps = len(idx)
    n_scored = n_steps - cfg.baseline_snapshots
    late = np.arange(n_steps - min(n_scored, max(MIN_LATE, math.ceil(LATE_FRACTION * n_scored))), n_steps)
    spectrum = LateSpectrum(record, record.v[idx[late]])
    observed = line_statistics(spectrum.freqs, spectrum.ratio(spectrum.observed), spectrum.families)
    lik = SimulatorLikelihood(record, cfg, cal.noise_g, cal.summary_sd, rig=cal.extra.get("rig"))
    total = np.zeros((replicates, spectrum.freqs.size))
    for t in late:
        w = np.exp(r.log_weights[t - 1]) if t > 0 else np.ones(r.log_weights.shape[1])
        pick = rng.choice(w.size, size=replicates, p=w / w.sum())
        state = {name: torch.as_tensor(values[t][pick]) for name, values in r.particles.items() if values.ndim == 2}
        x = lik.simulate(state, int(t))  # (R, members, 2, n)
        member = rng.integers(x.shape[1], size=replicates)
        total += spectrum.ses(x[np.arange(replicates), member, 1])[1]
    draws = line_statistics(spectrum.freqs, spectrum.ratio(total / late.size), spectrum.families)
    return LineReplicates(LINE_NAMES, observed, draws)
