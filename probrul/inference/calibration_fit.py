"""How well a calibration follows its bearing: measured vs calibrated-simulation RMS after FPT
(the paper's Figs. 8-9; ``probrul calibration-report`` writes it, ``probrul.reports.calibration``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probrul.data.fpt import FptRule, detect_fpt
from probrul.data.record import BearingRecord
from probrul.errors import DataError
from probrul.inference.posterior import describe_flags, flagged_snapshots

CHANNELS = {"v": "log_rms_v", "h": "log_rms_h"}


@dataclass(frozen=True)
class CalibrationFit:
    """How well one calibration follows its bearing (RMS in g, times in min)."""

    bearing: str
    likelihood: str
    time_min: np.ndarray
    measured: dict[str, np.ndarray]  # channel -> (T,) RMS
    simulated: dict[str, np.ndarray]  # channel -> (3, T) 5 %, 50 %, 95 % of the calibrated RMS
    fpt_min: float | None
    correlation: dict[str, float]  # after FPT, measured vs posterior-mean simulated RMS
    relative_error: dict[str, float]  # after FPT, mean |sim - measured| / measured
    n_after_fpt: int
    seconds_per_update: float
    min_ess: float
    log_evidence: float
    width_um: np.ndarray  # (3, T) quantiles
    depth_um: np.ndarray
    # snapshot times (min) flagged by the filter's particle diagnostics (probrul.inference.posterior)
    collapsed_min: np.ndarray | None = None  # None: a file written before the flags existed
    at_bound_min: np.ndarray | None = None
    flags: str = "not recorded"  # describe_flags of the file


def calibration_fit(idata, record: BearingRecord, *, rule: FptRule = FptRule()) -> CalibrationFit:
    """Score a calibration's InferenceData against its bearing's ``record`` after the FPT."""
    attrs = idata.posterior.attrs
    try:
        fpt_min = detect_fpt(record, rule).fpt_min
        start = np.inf if fpt_min is None else fpt_min
    except DataError:  # too short for the kurtosis baseline (a test life): score all of it
        fpt_min, start = None, -np.inf
    names = list(idata.observed_data["summary"].values)
    t = idata.posterior["time_min"].values
    observed = idata.observed_data["summaries"].values
    predicted = idata.posterior_predictive["summaries"].values[0]  # (draw, T, S)
    after = t >= start
    measured, simulated, corr, rel = {}, {}, {}, {}
    for ch, name in CHANNELS.items():
        k = names.index(name)
        meas = np.exp(observed[:, k])
        sim = np.exp(predicted[:, :, k])
        measured[ch] = meas
        simulated[ch] = np.quantile(sim, [0.05, 0.5, 0.95], axis=0)
        mean = sim.mean(axis=0)
        enough = after.sum() >= 3
        corr[ch] = float(np.corrcoef(meas[after], mean[after])[0, 1]) if enough else float("nan")
        rel[ch] = float(np.mean(np.abs(mean[after] - meas[after]) / meas[after])) if enough else float("nan")
    quant = lambda v: np.quantile(idata.posterior[v].values[0], [0.05, 0.5, 0.95], axis=0)  # noqa: E731
    flagged = {"collapsed": None, "at_bound": None}
    flags = "not recorded"
    if {"collapsed", "at_bound"} <= set(idata.sample_stats.data_vars):
        flagged, flags = flagged_snapshots(idata), describe_flags(idata)
    return CalibrationFit(
        bearing=str(attrs["bearing"]),
        likelihood=str(attrs.get("config_likelihood", "summaries")),
        time_min=t,
        measured=measured,
        simulated=simulated,
        fpt_min=fpt_min,
        correlation=corr,
        relative_error=rel,
        n_after_fpt=int(after.sum()),
        seconds_per_update=float(attrs["seconds_per_update"]),
        min_ess=float(idata.sample_stats["ess"].values[0, 0].min()),
        log_evidence=float(idata.sample_stats["log_marginal_likelihood"].values[0, 0].sum()),
        width_um=quant("width_um"),
        depth_um=quant("depth_um"),
        collapsed_min=flagged["collapsed"],
        at_bound_min=flagged["at_bound"],
        flags=flags,
    )
