"""What ``probrul fit`` writes: metrics.json, predictions.nc (ArviZ) and rul.png (Figs. 10-11)."""

from __future__ import annotations

from pathlib import Path

import arviz as az
import numpy as np
from matplotlib.figure import Figure

from probrul.inference.posterior import save_netcdf
from probrul.metrics import interval_from_samples
from probrul.reports._common import save_figure, write_json


def write_metrics(report: dict, path: Path) -> Path:
    """metrics.json: the fit's report dict (atomic)."""
    return write_json(report, path)


def write_predictions(path: Path, test, samples: np.ndarray, trivial: dict, report: dict) -> Path:
    """ArviZ netCDF: posterior_predictive rul (chain 1, draw, time_min), observed_data rul, the
    trivial predictors in constant_data. ``test`` is the scored ``BearingLife``, ``samples``
    (num_samples, n) its predictive draws, ``report`` the metrics.json dict."""
    dims = {name: ["time_min"] for name in ("rul", "rul_constant", "rul_mean_life")}
    idata = az.from_dict(
        posterior_predictive={"rul": samples[np.newaxis]},
        observed_data={"rul": test.rul},
        constant_data={"rul_constant": trivial["constant"], "rul_mean_life": trivial["mean_life"]},
        coords={"time_min": test.t_min},
        dims=dims,
        attrs={
            "task": report["task"], "variant": report["variant"], "seed": report["seed"],
            "bearing": str(test.ref), "fpt_min": test.fpt_min, "interval_level": report["metrics"]["interval_level"],
            "degenerate": int(report["degenerate"]),
        },
    )
    return save_netcdf(idata, path)


def write_fit_figure(path: Path, test, samples: np.ndarray, trivial: dict, report: dict) -> Path:
    """Figs. 10-11 of the paper: true RUL, predicted mean and 90 % interval, trivial predictors."""
    t = test.t_min - test.t_min[0]
    level = report["metrics"]["interval_level"]
    lo, hi = interval_from_samples(samples, level)
    fig = Figure(figsize=(7, 4))
    ax = fig.subplots()
    ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.25, label=f"{level:.0%} interval")
    ax.plot(t, samples.mean(axis=0), color="tab:blue", lw=1.2, label="predicted mean")
    ax.plot(t, test.rul, color="k", lw=1.2, label="true RUL")
    ax.plot(t, trivial["constant"], color="0.5", ls="--", lw=0.8, label=f"constant {report['trivial']['constant']['value']:g}")
    ax.plot(t, trivial["mean_life"], color="tab:orange", ls=":", lw=1, label="mean-life rule")
    m = report["metrics"]
    flag = " (degenerate)" if report["degenerate"] else ""
    ax.set(
        xlabel=f"time since FPT {test.fpt_min:.1f} min (min)", ylabel="normalised RUL", ylim=(-0.05, 1.05),
        title=f"{report['task']} {report['variant']} seed {report['seed']}: {test.ref}{flag}\n"
        f"RMSE {m['rmse']:.3f}, PICP {m['picp']:.2f}, {len(t)} snapshots",
    )
    ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save_figure(fig, path)
