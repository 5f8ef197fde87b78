"""``probrul learn-rig``'s report: per bearing, the rig identified from its healthy start and a
figure of measured against model spectra (healthy and late), both channels."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from probrul.models.rig import model_psd
from probrul.reports._common import save_figure, write_json, write_text


def write_rig_report(fits, out: Path, *, command: str, healthy_min: float) -> Path:
    """OUT.md, OUT.json and ``<stem>/<bearing>.png`` for ``fits`` (``pipeline.learn_rig.RigFit``)."""
    folder = out.parent / out.stem
    figures = {f.bearing: _spectrum_figure(f, folder / f"{f.bearing}.png") for f in fits}
    write_json({f.bearing: f.rig.summary() for f in fits}, out.with_suffix(".json"))
    lines = [
        "# The rig learned from each bearing's healthy start",
        "",
        f"Regenerate: `{command}`",
        "",
        f"Each bearing's rig is learned from its first {healthy_min:g} min (`probrul.models.rig`): the "
        "Welch PSD of every healthy snapshot, its smooth floor, the modes that stand over the floor "
        "(frequency, damping from the half-power bandwidth, amplitude gain) and the 1x / 2x shaft lines. "
        "The figure sets the measured healthy PSD beside the PSD the identified path implies "
        "(floor x |H|^2), and the measured PSD of the last snapshots beside both: where the defect's "
        "energy goes. `diagnose` simulates the defect through this path, over measured healthy snapshots.",
        "",
        "| bearing | healthy snapshots | modes h (Hz) | modes v (Hz) | RMS h / v (g) | 1x h / v (g) | path fit h / v (dB) | late / healthy RMS h / v |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for f in fits:
        s = f.rig.summary()
        h, v = s["horizontal"], s["vertical"]
        fit_db = [_fit_error_db(f.rig, c) for c in range(2)]
        late = np.sqrt(np.trapezoid(f.late_psd, f.rig.freqs_hz, axis=-1)) / f.rig.rms_g
        lines.append(
            f"| {f.bearing} | {s['healthy_snapshots']} | {_modes(h)} | {_modes(v)} | {h['rms_g']:.3f} / {v['rms_g']:.3f} "
            f"| {h['shaft_1x_g']:.4f} / {v['shaft_1x_g']:.4f} | {fit_db[0]:.1f} / {fit_db[1]:.1f} | {late[0]:.1f} / {late[1]:.1f} |"
        )
    lines += [
        "",
        "Path fit: the median absolute difference, in dB, between the measured healthy PSD and the PSD the "
        "identified path implies, over 0.5-12.8 kHz. Late / healthy: RMS of the last 5 % of the life over "
        "the healthy RMS.",
        "",
    ]
    lines += [f"![{b}]({p.relative_to(out.parent).as_posix()})" for b, p in figures.items()]
    return write_text("\n".join(lines) + "\n", out)


def _modes(channel: dict) -> str:
    return ", ".join(f"{m['hz']:.0f} ({100 * m['damping']:.0f} %)" for m in channel["modes"]) or "none"


def _fit_error_db(rig, channel: int) -> float:
    band = rig.freqs_hz >= 500.0
    ratio = model_psd(rig)[channel, band] / np.maximum(rig.psd[channel, band], 1e-30)
    return float(np.median(np.abs(10 * np.log10(ratio))))


def _spectrum_figure(fit, path: Path) -> Path:
    from matplotlib.figure import Figure

    rig = fit.rig
    model = model_psd(rig)
    fig = Figure(figsize=(10, 3.4))
    axes = fig.subplots(1, 2, sharey=True)
    for c, (ax, name) in enumerate(zip(axes, ("horizontal", "vertical"))):
        f = rig.freqs_hz / 1000
        ax.semilogy(f, rig.psd[c], color="tab:green", lw=1, label="measured, healthy")
        ax.semilogy(f, model[c], color="k", lw=1, ls="--", label="identified path (floor x |H|^2)")
        ax.semilogy(f, rig.floor[c], color="0.6", lw=0.8, label="floor")
        ax.semilogy(f, fit.late_psd[c], color="tab:red", lw=0.8, alpha=0.8,
                    label=f"measured, late ({fit.late_minutes[0]:.0f}-{fit.late_minutes[1]:.0f} min)")
        for f_n in rig.modes_hz[c]:
            ax.axvline(f_n / 1000, color="tab:blue", lw=0.5, alpha=0.5)
        ax.set(xlabel="frequency (kHz)", title=f"{fit.bearing}, {name}")
    axes[0].set_ylabel("PSD (g²/Hz)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return save_figure(fig, path)
