"""What ``probrul predict`` writes: OUT/prediction.json (the decision, the interval, the draws) and
OUT/rul.png (the health indicator read so far, the FPT, and the forecast of the end of life)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from probrul.reports._common import save_figure, write_json


def write_prediction(prediction, out_dir: Path) -> tuple[Path, Path]:
    """``prediction`` (``probrul.pipeline.predict.RulPrediction``) as JSON and PNG in ``out_dir``."""
    data = {**prediction.row(), "draws_min": np.round(prediction.draws_min, 3).tolist()}
    return write_json(data, out_dir / "prediction.json"), _figure(prediction, out_dir / "rul.png")


def _figure(p, path: Path) -> Path:
    fig = Figure(figsize=(8, 4.5))
    ax, hist = fig.subplots(1, 2, gridspec_kw={"width_ratios": [3, 1]})
    ax.plot(p.history_min, p.history_rms, color="k", lw=0.6, label="horizontal RMS (read)")
    if p.fpt_min is not None:
        ax.axvline(p.fpt_min, color="tab:orange", ls="--", lw=1, label=f"FPT {p.fpt_min:.0f} min")
    ax.axvline(p.now_min, color="0.3", lw=1, label=f"now {p.now_min:.0f} min")
    lo, hi = p.interval_min
    ax.axvspan(p.now_min + lo, p.now_min + hi, color="tab:red", alpha=0.15,
               label=f"end of life, {p.level:.0%} interval")
    ax.axvline(p.now_min + p.point_min, color="tab:red", lw=1.2, label=f"predicted end ({p.loss})")
    ax.set(xlabel="time (min)", ylabel="RMS (g)", title=f"{p.bearing}: RUL {p.point_min:.0f} min "
           f"[{lo:.0f}, {hi:.0f}] by {p.method}")
    ax.legend(fontsize=7, loc="upper left")
    hist.hist(p.draws_min, bins=30, color="tab:red", alpha=0.6, orientation="horizontal")
    hist.axhline(p.point_min, color="tab:red", lw=1.2)
    hist.set(xlabel="draws", ylabel="RUL (min)", title="predictive")
    fig.tight_layout()
    return save_figure(fig, path)
