"""The table of ``reports/results.md`` (like Tables VI, VII and IX of the paper) from the cells
of a results grid (``probrul.pipeline.grid.run_grid``: one metrics.json per task x variant x seed).

::

    every metrics.json ──mean and sample sd over seeds──> one row per variant and task,
        beside the two trivial predictors (deterministic: no spread), each bearing's FPT and
        scored snapshots; a degenerate task is listed and flagged, never averaged in
    goals of issue 4 ──> stated as met or missed from the same numbers

Cells not run at all (a smaller grid than the report asks about) are named in the report.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from probrul.reports._common import save_figure, write_text

METRICS = ("rmse", "mae", "picp", "mean_interval_width", "crps")
HEADERS = ("RMSE", "MAE", "PICP", "width", "CRPS")
GOAL_RMSE = 0.10
GOAL_PICP = (0.85, 0.95)


def summarize(cells: Sequence) -> dict:
    """``cells`` (``probrul.pipeline.grid.Cell``: task, variant, seed, metrics) by task:
    {task: {"variants": {variant: {metric: (mean, sd, n)}, "beats": k, "seeds": [...]},
    "trivial": {...}, "bearings": [...], "degenerate": bool, "reasons": [...]}}."""
    out: dict = {}
    for cell in cells:
        m = cell.metrics
        entry = out.setdefault(cell.task, {"variants": {}, "bearings": m["bearings"], "degenerate": False,
                                           "reasons": [], "trivial": None, "scored": m["scored_snapshots"],
                                           "iterations": set(), "elapsed_input": set()})
        entry["degenerate"] |= bool(m["degenerate"])
        entry["seconds"] = entry.get("seconds", 0.0) + float(m.get("timings_s", {}).get("total", 0.0))
        for r in m["degenerate_reasons"]:
            if r not in entry["reasons"]:
                entry["reasons"].append(r)
        if not m.get("metrics"):  # nothing was trained (a degenerate task)
            continue
        entry["trivial"] = entry["trivial"] or m["trivial"]
        entry["iterations"].add(m["network"]["iterations"])
        entry["elapsed_input"].add(bool(m["network"].get("elapsed_input", False)))
        interval = m.get("interval") or {"method": "posterior"}
        entry.setdefault("intervals", set()).add(interval["method"])
        v = entry["variants"].setdefault(cell.variant, {"rows": [], "seeds": [], "beats": 0, "noise_sd": []})
        if "noise_sd" in interval:
            v["noise_sd"].append(interval["noise_sd"])
            v.setdefault("posterior", []).append([interval["posterior_metrics"][k] for k in ("rmse", "picp")])
            for row in interval["held_out"]:
                if "test_rmse_without" in row:
                    v.setdefault("without", {}).setdefault(row["bearing"], []).append(row["test_rmse_without"])
        v["rows"].append([m["metrics"][k] for k in METRICS])
        v["seeds"].append(cell.seed)
        v["beats"] += bool(m["beats_trivial"])
    for entry in out.values():
        for v in entry["variants"].values():
            rows = np.asarray(v["rows"], dtype=float)
            v["mean"] = rows.mean(axis=0)
            v["sd"] = rows.std(axis=0, ddof=1) if len(rows) > 1 else np.full(len(METRICS), np.nan)
            if v["noise_sd"]:  # (RMSE, PICP) before widening, mean and sd over seeds
                before = np.asarray(v.pop("posterior"), dtype=float)
                v["posterior_mean"] = before.mean(axis=0)
                v["posterior_sd"] = before.std(axis=0, ddof=1) if len(before) > 1 else np.full(2, np.nan)
    return out


def _noise_note(entry: dict, variants: Sequence[str]) -> str:
    """The held-out shift noise sd per variant, and its RMSE and PICP before widening, where measured."""
    rows = [(name, entry["variants"][name]) for name in variants
            if name in entry["variants"] and entry["variants"][name]["noise_sd"]]
    if not rows:
        return ""
    # widened draws are clipped to [0, 1], which moves their mean toward the middle: RMSE changes too
    return ("; extra noise sd from held-out sources, and RMSE and PICP before widening (means over seeds): "
            + ", ".join(f"{n} {np.mean(v['noise_sd']):.3f} (RMSE {v['posterior_mean'][0]:.3f}, "
                        f"PICP {v['posterior_mean'][1]:.2f})" for n, v in rows))


def _accuracy(v: dict) -> tuple[float, float, bool]:
    """(mean RMSE, its sd over seeds, whether that is the RMSE before widening) of a variant's row.

    Widening adds noise and clips it to [0, 1], which moves the mean: the network's accuracy is the
    RMSE of the draws before widening wherever they were widened.
    """
    if "posterior_mean" in v:
        return float(v["posterior_mean"][0]), float(v["posterior_sd"][0]), True
    return float(v["mean"][0]), float(v["sd"][0]), False


def _influence_lines(entry: dict, variants: Sequence[str]) -> list[str]:
    """Per variant with held-out trainings scored on the test bearing: its test RMSE without each
    source (mean over seeds), beside the RMSE with all of them before widening."""
    lines = []
    for name in variants:
        v = entry["variants"].get(name)
        if v and v.get("without"):
            each = ", ".join(f"{b.split(':')[-1]} {np.mean(r):.3f}" for b, r in v["without"].items())
            lines.append(f"- Test RMSE of {name} trained without each source (mean over seeds; "
                         f"{v['posterior_mean'][0]:.3f} with all, before widening): {each}.")
    return lines


def _yes_no(flags: set) -> str:
    return "yes" if flags == {True} else "no" if flags == {False} else "in some runs"


def _pm(mean: float, sd: float) -> str:
    return f"{mean:.3f}" if not np.isfinite(sd) else f"{mean:.3f} ± {sd:.3f}"


def markdown(summary: dict, *, variants: Sequence[str], seeds: Sequence[int], command: str) -> str:
    """The report: one table per task, then the goals of issue 4 checked on the same numbers."""
    lines = [
        f"# RUL transfer: {', '.join(sorted(summary))}",
        "",
        "Generated by `probrul results`; every number below is read from the runs' metrics.json.",
        "Regenerate with:",
        "",
        "```",
        command,
        "```",
        "",
        "Normalised RUL: 1 at each bearing's FPT, 0 at its last snapshot. Interval: 90 % central interval of "
        "the predictive (200 draws): the BDDN's posterior predictive (*posterior*), or that widened by the error "
        "on each source bearing held out in turn (*held_out_source*, probrul/inference/intervals.py). "
        "Mean ± sample sd over the seeds that ran (n in the last column); "
        "the trivial predictors are deterministic. *beats* counts the seeds whose RMSE and MAE are both below both "
        "trivial predictors': a result counts only there. Wall time of these fits: "
        f"{sum(e.get('seconds', 0.0) for e in summary.values()) / 3600:.1f} h on this machine (a calibration "
        "not yet cached adds its own).",
        "",
    ]
    full_vs_v1, goals = [], []
    for task in sorted(summary):
        entry = summary[task]
        lines += [f"## {task}", ""]
        bearings = ", ".join(
            f"{b['bearing'].split(':')[-1]} ({b['role']}, FPT "
            + ("never" if b["fpt_min"] is None else f"{b['fpt_min']:.1f} min")
            + f", {b['snapshots']} snapshots{'' if b['used'] else ', dropped'})"
            for b in entry["bearings"]
        )
        lines += [f"Bearings: {bearings}. Scored snapshots of the test bearing: {entry['scored']}.", ""]
        if entry["degenerate"]:
            lines += ["**Degenerate task** (not averaged into any conclusion): " + "; ".join(entry["reasons"]) + ".", ""]
        if not entry["variants"]:
            lines += ["Nothing was trained: no score.", ""]
            continue
        lines += [f"Training iterations: {', '.join(str(i) for i in sorted(entry['iterations']))}. "
                  f"Elapsed time since FPT as an input: {_yes_no(entry['elapsed_input'])}. "
                  f"Intervals: {', '.join(sorted(entry['intervals']))}" + _noise_note(entry, variants) + ".", ""]
        lines += ["| model | " + " | ".join(HEADERS) + " | beats | n |", "|---" * (len(HEADERS) + 3) + "|"]
        for name in [v for v in variants if v in entry["variants"]]:
            v = entry["variants"][name]
            cols = " | ".join(_pm(m, s) for m, s in zip(v["mean"], v["sd"]))
            lines.append(f"| {name} | {cols} | {v['beats']}/{len(v['seeds'])} | {len(v['seeds'])} |")
        for name, t in entry["trivial"].items():
            lines.append(f"| trivial: {name.replace('_', '-')} | {t['rmse']:.3f} | {t['mae']:.3f} | | | | | |")
        influence = _influence_lines(entry, variants)
        if influence:
            lines += ["", *influence]
        missing = [f"{v} seed {s}" for v in variants for s in seeds
                   if s not in entry["variants"].get(v, {"seeds": []})["seeds"]]
        if missing:
            lines += ["", "Not run (grid cut to the time available): " + ", ".join(missing) + "."]
        lines.append("")
        if entry["degenerate"]:
            continue
        rows = entry["variants"]
        if "full" in rows and "V1" in rows:
            (f, f_sd, widened), (v1, v1_sd, _) = _accuracy(rows["full"]), _accuracy(rows["V1"])
            full_vs_v1.append((task, f, v1, float(np.hypot(f_sd, v1_sd)), widened))
        if "full" in rows:
            r, _, widened = _accuracy(rows["full"])
            goals.append((task, r, rows["full"]["mean"][2], widened))
    lines += ["## Goals of issue 4, checked", ""]
    if goals:
        for task, r, p, widened in goals:
            ok_r, ok_p = r <= GOAL_RMSE, GOAL_PICP[0] <= p <= GOAL_PICP[1]
            lines.append(f"- {task} full: RMSE {r:.3f}{' (before widening)' if widened else ''} "
                         f"({'meets' if ok_r else 'misses'} <= {GOAL_RMSE:g}); "
                         f"PICP {p:.3f} ({'meets' if ok_p else 'misses'} {GOAL_PICP[0]:g}-{GOAL_PICP[1]:g}).")
    for task, f, v, spread, widened in full_vs_v1:
        verdict = "physics helps" if f < v else "physics does not help"
        if np.isfinite(spread) and abs(f - v) <= spread:
            verdict += ", but by less than the seeds' spread"
        lines.append(f"- {task}: full (physics) RMSE {f:.3f} against V1 (no physics) {v:.3f}"
                     f"{', both before widening' if widened else ''}: {verdict} here.")
    if full_vs_v1:
        better = [t for t, f, v, _, _ in full_vs_v1 if f < v]
        clear = [t for t, f, v, spread, _ in full_vs_v1 if np.isfinite(spread) and v - f > spread]
        lines.append(f"- Full model better than V1 (mean RMSE) on {len(better)} of {len(full_vs_v1)} non-degenerate "
                     f"tasks ({', '.join(better) or 'none'}), by more than the seeds' spread on {len(clear)} "
                     f"({', '.join(clear) or 'none'}); the goal asks 5 of 6.")
    lines.append("")
    return "\n".join(lines)


def write_results(cells: Sequence, out: str | Path, *, variants, seeds, command: str) -> Path:
    """The markdown table at ``out``; where held-out intervals ran, also ``<out stem>-coverage.png``
    (PICP before and after widening), linked from the table."""
    out = Path(out)
    summary = summarize(cells)
    text = markdown(summary, variants=variants, seeds=seeds, command=command)
    figure = coverage_figure(summary, variants, out.with_name(f"{out.stem}-coverage.png"))
    if figure is not None:
        text += f"\n![90 % coverage before and after widening]({figure.name})\n"
    return write_text(text, out)


def coverage_figure(summary: dict, variants: Sequence[str], path: Path) -> Path | None:
    """Bars of each (task, variant)'s mean PICP: the posterior's and, widened by held-out
    sources, the reported one, against the goal band; None when no run widened its intervals."""
    rows = [(task, name, v) for task in sorted(summary) if not summary[task]["degenerate"]
            for name in variants if (v := summary[task]["variants"].get(name)) and v["noise_sd"]]
    if not rows:
        return None
    fig = Figure(figsize=(max(4.0, 0.7 * len(rows) + 1.5), 3.5))
    ax = fig.subplots()
    x = np.arange(len(rows))
    before = [v["posterior_mean"][1] for _, _, v in rows]
    after = [v["mean"][METRICS.index("picp")] for _, _, v in rows]
    ax.axhspan(*GOAL_PICP, color="tab:green", alpha=0.15, label="goal")
    ax.bar(x - 0.2, before, 0.4, color="0.6", label="posterior")
    ax.bar(x + 0.2, after, 0.4, color="tab:blue", label="held_out_source")
    ax.set_xticks(x, [f"{t}\n{n}" for t, n, _ in rows], fontsize=7)
    ax.set(ylim=(0, 1.05), ylabel="PICP of the 90 % interval", title="Coverage on the test bearing (mean over seeds)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_figure(fig, path)
    return path
