"""How far a real healthy background drifts: the persistent bias the criticism checks allow.

    python -m tests.independent.background_drift --out reports/background-drift.md

For every shared PRONOSTIA bearing with at least 30 snapshots in the healthy part (its first
20 %) at the calibration's 60 s cadence, the check summaries of snapshots 11-60 are compared with
the mean over the first ten (what a learned rig draws its background from): the absolute
difference of the means, per summary, is the drift a model with a stationary background cannot
follow. Its median per summary family sets ``CriticismConfig.bias_sd`` (RMS, kurtosis, envelope)
and ``band_bias_sd`` (band energies). Envelope line orders are left out: in a healthy record
the largest line in an order window is noise, and its drift says nothing.

A summary whose snapshots scatter widely (a shaft line's contrast, by 1-2 in log) hides its drift
in that difference of means: a 10-snapshot mean alone moves by 0.5. The second table takes the
drift beyond that noise, at the record's own cadence, in every window of ``SNAPSHOTS``
snapshots (``WINDOW_STEP`` apart) through the same healthy part: the root mean square of the
windows' differences less the noise's share, sqrt(max(mean d^2 - s^2 (1/10 + 1/50), 0)) with
s^2 half the variance of consecutive differences. Its median over the bearings sets
``shaft_bias_sd``.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from probrul.data.readers import load_bearing, resolve_data_path
from probrul.models.likelihood import snapshot_summaries, summary_names

HEALTHY_FRACTION = 0.2
STRIDE = 6  # PRONOSTIA's 10 s snapshots at the calibration's 60 s cadence
BASELINE, SNAPSHOTS, MIN_SNAPSHOTS = 10, 60, 30
WINDOW_STEP = 30


def family(name: str) -> str:
    return name.split("_")[0]


def drifts(data_root: Path) -> tuple[dict[str, dict[str, np.ndarray]], list[str]]:
    """{bearing: {family: |drift| per summary}} and the bearings left out (too short)."""
    names = summary_names("criticism_checks")
    out, short = {}, []
    for path in sorted((data_root / "femto").glob("*.npz")):
        rec = load_bearing(path)
        idx = np.arange(int(HEALTHY_FRACTION * rec.h.shape[0]))[::STRIDE][:SNAPSHOTS]
        if idx.size < MIN_SNAPSHOTS:
            short.append(rec.bearing)
            continue
        s = snapshot_summaries(rec.h[idx].astype(float), rec.v[idx].astype(float), fs_hz=rec.fs_hz, rpm=rec.rpm,
                               geometry=rec.geometry, summary_set="criticism_checks")
        d = np.abs(s[BASELINE:].mean(axis=0) - s[:BASELINE].mean(axis=0))
        fams: dict[str, list[float]] = {}
        for name, value in zip(names, d):
            if not name.startswith("env_order"):
                fams.setdefault(family(name), []).append(float(value))
        out[rec.bearing] = {k: np.asarray(v) for k, v in fams.items()}
    return out, short


def drifts_beyond_noise(data_root: Path) -> dict[str, dict[str, np.ndarray]]:
    """{bearing: {family: drift beyond noise per summary}} (module docstring)."""
    names = summary_names("criticism_checks")
    out = {}
    for path in sorted((data_root / "femto").glob("*.npz")):
        rec = load_bearing(path)
        n = int(HEALTHY_FRACTION * rec.h.shape[0])
        if n < SNAPSHOTS:
            continue
        s = snapshot_summaries(rec.h[:n].astype(float), rec.v[:n].astype(float), fs_hz=rec.fs_hz, rpm=rec.rpm,
                               geometry=rec.geometry, summary_set="criticism_checks")
        d = np.array([s[a + BASELINE:a + SNAPSHOTS].mean(axis=0) - s[a:a + BASELINE].mean(axis=0)
                      for a in range(0, n - SNAPSHOTS + 1, WINDOW_STEP)])
        noise = 0.5 * np.var(np.diff(s, axis=0), axis=0) * (1 / BASELINE + 1 / (SNAPSHOTS - BASELINE))
        beyond = np.sqrt(np.maximum(np.mean(d**2, axis=0) - noise, 0.0))
        fams: dict[str, list[float]] = {}
        for name, value in zip(names, beyond):
            if not name.startswith("env_order"):
                fams.setdefault(family(name), []).append(float(value))
        out[rec.bearing] = {k: np.asarray(v) for k, v in fams.items()}
    return out


def _table(per_bearing: dict, families: list[str]) -> list[str]:
    lines = ["| bearing | " + " | ".join(families) + " |", "|---|" + "---|" * len(families)]
    for bearing, fams in per_bearing.items():
        lines.append(f"| {bearing} | " + " | ".join(f"{np.median(fams[f]):.3f}" if f in fams else "" for f in families) + " |")
    pooled = {f: np.concatenate([v[f] for v in per_bearing.values() if f in v]) for f in families}
    lines.append("| **all** | " + " | ".join(f"**{np.median(pooled[f]):.3f}**" for f in families) + " |")
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default=None, help="data root (default $PROBRUL_DATA or ../shared/data)")
    p.add_argument("--out", required=True)
    args = p.parse_args(argv)
    per_bearing, short = drifts(resolve_data_path(args.data))
    families = sorted({f for v in per_bearing.values() for f in v})
    lines = [
        "# How far a real healthy background drifts",
        "",
        "Regenerate: `python -m tests.independent.background_drift --out reports/background-drift.md` (seconds).",
        "",
        f"Median |mean of snapshots {BASELINE + 1}-{SNAPSHOTS} - mean of the first {BASELINE}| of each check summary "
        f"(log units), over the healthy first {HEALTHY_FRACTION:.0%} of each shared PRONOSTIA bearing at a 60 s cadence. "
        f"Left out (fewer than {MIN_SNAPSHOTS} healthy snapshots): {', '.join(short) or 'none'}.",
        "",
        *_table(per_bearing, families),
        "",
        "`bandlog` sets `band_bias_sd` (0.2); RMS (`log`), kurtosis and the envelope ratios (`env`) are near `bias_sd` "
        "(0.05) and keep it. The shaft lines' (`shaft`) figure here is their noise (a 10-snapshot mean of a contrast "
        "that scatters by 1-2 moves by about 0.5); the drift beyond it is below.",
        "",
        "## Drift beyond noise",
        "",
        f"In every window of {SNAPSHOTS} consecutive snapshots ({WINDOW_STEP} apart) through the healthy first "
        f"{HEALTHY_FRACTION:.0%} at each bearing's own cadence (10 s): sqrt(max(mean d^2 - noise^2, 0)), d the window's "
        f"difference of means as above, noise^2 its share of the snapshots' own scatter; median over each family's summaries.",
        "",
        *_table(drifts_beyond_noise(resolve_data_path(args.data)), families),
        "",
        "`shaft` sets `shaft_bias_sd` (0.5, to the 0.38 here as `band_bias_sd`'s 0.2 is to the bands' 0.15): a real "
        "rig's 1x and 2x lines wander, over minutes, several times more than its band energies.",
    ]
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
