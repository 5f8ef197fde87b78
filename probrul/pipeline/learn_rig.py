"""The learn-rig story, ``probrul learn-rig``: every bearing's rig from its healthy start, and the
report that sets measured spectra beside what the identified path implies.

::

    bearing --healthy start (first HEALTHY_MIN minutes)--> learn_rig --> modes, floor, 1x/2x
        --late snapshots (last LATE_FRACTION of the life)--> measured late PSD
        --probrul.reports.learned_rig--> OUT.md, one PNG per bearing, OUT.json

The healthy start is the span a calibration's noise baseline covers at its defaults (10
snapshots at a 60 s cadence), so the rig shown is the one ``diagnose`` simulates through.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from probrul.data.readers import DEFAULT_WINDOW, bearing_paths, load_bearing
from probrul.inference.rig import learn_rig
from probrul.models.rig import LearnedRig, healthy_psd
from probrul.reports._common import check_output_file
from probrul.reports.learned_rig import write_rig_report

HEALTHY_MIN = 9.0  # minutes: the span of 10 baseline snapshots at a 60 s cadence
LATE_FRACTION = 0.05


@dataclass(frozen=True)
class RigFit:
    """One bearing's learned rig and the measured late-life PSD (2, F) g^2/Hz beside it."""

    bearing: str
    rig: LearnedRig
    late_psd: np.ndarray
    late_minutes: tuple[float, float]

    def row(self) -> dict:
        s = self.rig.summary()
        return {
            "bearing": self.bearing,
            "modes_h_hz": [round(m["hz"]) for m in s["horizontal"]["modes"]],
            "modes_v_hz": [round(m["hz"]) for m in s["vertical"]["modes"]],
            "rms_g": [round(s["horizontal"]["rms_g"], 4), round(s["vertical"]["rms_g"], 4)],
            "shaft_1x_g": [round(s["horizontal"]["shaft_1x_g"], 4), round(s["vertical"]["shaft_1x_g"], 4)],
            "healthy_snapshots": s["healthy_snapshots"],
        }


def rig_fit(record, *, healthy_min: float = HEALTHY_MIN) -> RigFit:
    """Learn ``record``'s rig from its first ``healthy_min`` minutes; measure its late PSD."""
    model = learn_rig(record, healthy_min * 60.0)
    n = record.h.shape[0]
    late = np.arange(max(0, n - max(3, int(round(LATE_FRACTION * n)))), n)
    late_psd = np.stack([healthy_psd(np.asarray(x[late], dtype=float), record.fs_hz)[1] for x in (record.h, record.v)])
    return RigFit(record.bearing, model.path, late_psd, (float(record.t_s[late[0]] / 60), float(record.t_s[late[-1]] / 60)))


def learn_rigs(
    data_path: str | os.PathLike,
    out: str | os.PathLike,
    *,
    command: str,
    healthy_min: float = HEALTHY_MIN,
    rpm: float | None = None,
    load_n: float | None = None,
    window: int = DEFAULT_WINDOW,
    progress: bool = True,
    layout=None,
    geometry=None,
) -> list[RigFit]:
    """The rig of every bearing under ``data_path``, and the report at ``out`` (checked first).

    Raises:
        DataError: a bearing with too short or no healthy start (named), before anything is written.
    """
    check_output_file(out, "--out")
    fits = []
    for _, path in tqdm(bearing_paths(data_path, layout=layout, geometry=geometry), desc="learn-rig", unit="bearing",
                        disable=not progress, leave=False):
        record = load_bearing(path, rpm=rpm, load_n=load_n, window=window, layout=layout, geometry=geometry)
        fits.append(rig_fit(record, healthy_min=healthy_min))
        del record
    write_rig_report(fits, Path(out), command=command, healthy_min=healthy_min)
    return fits
