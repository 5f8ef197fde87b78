"""``reports/calibration/``: measured vs calibrated-simulation RMS over life (the paper's Figs. 8-9).

For every calibration netCDF (``probrul calibrate ... --out X.nc``) the report gives the
correlation and mean relative error of the calibrated simulation's RMS against the measured RMS
after the bearing's FPT, per channel, the wall time per update, the smallest ESS and the log
evidence, and one figure of RMS and damage state over life. Numbers come from the files; the
prose that reads them is computed too, so it cannot drift from the table.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from probrul.atomic import atomic_path
from probrul.data.fpt import FptRule, detect_fpt
from probrul.data.readers import find_bearing, load_bearing
from probrul.errors import DataError
from probrul.posterior import load_netcdf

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


def calibration_fit(nc_path: str | os.PathLike, *, data_path: str | os.PathLike, rule: FptRule = FptRule()) -> CalibrationFit:
    """Read a calibration netCDF and score it after the FPT of the bearing in ``data_path``."""
    idata = load_netcdf(nc_path)
    attrs = idata.posterior.attrs
    record = load_bearing(data_path)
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
    )


def write_calibration_report(
    nc_paths: list[str | os.PathLike],
    out: str | os.PathLike,
    *,
    data_root: str | os.PathLike,
    command: str,
    rule: FptRule = FptRule(),
) -> list[CalibrationFit]:
    """Write ``out`` (markdown) with one PNG per calibration beside it, and return the fits.

    Each netCDF's bearing is looked up in ``data_root`` (a folder of bearings or ids).
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fits = []
    for path in nc_paths:
        bearing = str(load_netcdf(path).posterior.attrs["bearing"])
        fits.append(calibration_fit(path, data_path=_bearing_path(data_root, bearing), rule=rule))
    figures = {}
    for fit, path in zip(fits, nc_paths):
        figures[Path(path).stem] = _plot(fit, out.parent / f"{Path(path).stem}.png")
    with atomic_path(out) as tmp:
        tmp.write_text(_markdown(fits, [Path(p).stem for p in nc_paths], figures, command, out.parent))
    return fits


def _bearing_path(root, bearing: str) -> Path:
    root = Path(root)
    return root if root.is_file() else find_bearing(root, bearing)


def _markdown(fits, labels, figures, command, base) -> str:
    lines = [
        "# Calibration: measured vs calibrated-simulation RMS",
        "",
        "Generated by `probrul.calibration_report.write_calibration_report`; regenerate with:",
        "",
        *(f"    {c}" for c in command.splitlines()),
        "",
        "Each bearing is calibrated from its first snapshot to its end of life at one snapshot a",
        "minute (100 particles, 5 reference models of eq. 16, outer-race defect, summaries log RMS and",
        "log kurtosis of both channels). *Simulated* is the posterior-mean RMS of the calibrated",
        "simulation, measurement noise included; scores are over the snapshots after the bearing's",
        "kurtosis FPT (`reports/fpt.md`). Relative error = mean |simulated - measured| / measured.",
        "",
        "| run | likelihood | FPT (min) | scored snapshots | corr. v | corr. h | rel. error v | rel. error h "
        "| s / update | min ESS | log evidence |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for label, f in zip(labels, fits):
        fpt = ("never" if f.n_after_fpt == 0 else "n/a") if f.fpt_min is None else f"{f.fpt_min:.1f}"
        lines.append(
            f"| {label} | {f.likelihood} | {fpt} | {f.n_after_fpt} | {f.correlation['v']:.3f} | {f.correlation['h']:.3f} "
            f"| {f.relative_error['v']:.3f} | {f.relative_error['h']:.3f} | {f.seconds_per_update:.2f} "
            f"| {f.min_ess:.1f} | {f.log_evidence:.1f} |"
        )
    lines += ["", "## Reading the numbers", "", *_findings(fits, labels)]
    lines += ["", "## Figures", ""]
    lines += [f"![{k}]({os.path.relpath(p, base)})" for k, p in figures.items()]
    return "\n".join(lines) + "\n"


def _findings(fits, labels) -> list[str]:
    """Sentences computed from the fits: where the goal (corr >= 0.95) is met and where not."""
    out = []
    for label, f in zip(labels, fits):
        for ch in ("v", "h"):
            c = f.correlation[ch]
            meas_max = float(f.measured[ch].max())
            sim_max = float(f.simulated[ch][2].max())
            verdict = "meets" if c >= 0.95 else "misses"
            text = f"- {label}, {ch} channel: correlation {c:.3f} after FPT {verdict} the 0.95 goal"
            if sim_max < 0.8 * meas_max:
                text += (
                    f"; the calibrated simulation's 95 % quantile peaks at {sim_max:.2f} g against a "
                    f"measured {meas_max:.2f} g, so it cannot follow the end of life"
                )
            out.append(text + ".")
        if f.min_ess < 2:
            out.append(f"- {label}: the ESS fell to {f.min_ess:.1f}: the weights degenerated at least once.")
    return out


def _plot(fit: CalibrationFit, path: Path) -> Path:
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter, ScalarFormatter

    fig = Figure(figsize=(9, 6))
    axes = fig.subplots(3, 1, sharex=True)
    t = fit.time_min
    for ax, ch in zip(axes[:2], ("v", "h")):
        ax.plot(t, fit.measured[ch], color="0.2", lw=0.8, label="measured")
        lo, mid, hi = fit.simulated[ch]
        ax.plot(t, mid, color="tab:red", lw=1, label="calibrated simulation (median)")
        ax.fill_between(t, lo, hi, color="tab:red", alpha=0.25, label="90 % band")
        ax.set_yscale("log")
        ax.yaxis.set_major_formatter(ScalarFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_ylabel(f"RMS {ch} (g)")
        if fit.fpt_min is not None:
            ax.axvline(fit.fpt_min, color="tab:blue", ls="--", lw=1, label="FPT")
    axes[0].legend(fontsize=7, loc="upper left")
    axes[0].set_title(f"{fit.bearing} ({fit.likelihood} likelihood)")
    ax = axes[2]
    for q, color, label in ((fit.width_um, "tab:green", "width (um)"), (fit.depth_um, "tab:purple", "depth (um)")):
        ax.plot(t, q[1], color=color, lw=1, label=label)
        ax.fill_between(t, q[0], q[2], color=color, alpha=0.2)
    ax.set_yscale("log")
    ax.set(xlabel="time (min)", ylabel="damage (um)")
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    return path
