"""Run-to-failure bearing records whose vibration does not come from probrul's simulator.

Test data for model criticism (issue 14): each case is a real healthy PRONOSTIA background with
a phenomenological bearing-fault signal added (McFadden & Smith, J. Sound Vib. 96(1), 1984;
Antoni & Randall, J. Vib. Acoust. 124(2), 2002): a train of impacts at the fault rate, each
impact ringing through a few structural modes of the rig (decaying sinusoids), the amplitude
growing with a phenomenological exponential law. Nothing here imports ``probrul.models``,
``probrul.inference`` or ``probrul.pipeline``; only the kinematic fault frequencies come from
``probrul.bearings``.

Signal of snapshot k (times t in s within the 0.1 s snapshot, life time T_k in min)::

    x_c(t) = healthy_c,k(t) + A_k * sum_j a_j * sum_m g_cm exp(-zeta_m w_m tau_j) sin(w_m sqrt(1 - zeta_m^2) tau_j)

with ``tau_j = t - t_j >= 0``, impact times ``t_j = (j + phase_k) / f_fault + jitter_j``
(jitter ~ N(0, 1 % of the period): real bearings slip a little), ``w_m = 2 pi f_m``, channel
c = h or v, and per-impact weights ``a_j`` (1, or a load-zone modulation). ``A_k`` is the RMS in g
the defect adds to the vertical channel (the horizontal one gets ``A_k`` times a per-rig factor),
``A_k = A(T_k) * lognormal(10 %)``, ``A(T) = A0 exp(b T)`` reaching ``A_end`` at the last
snapshot. ``A0`` and ``A_end`` are multiples of the source's healthy RMS (``LEVELS``).

The base is always an outer-race defect (rate BPFO). An ``effect`` is what departs from it:

- ``none``: the base only (a null case).
- ``slip``: impact rate BPFO (1 - s), truth ``slip_ratio`` s.
- ``inner_race``: rate BPFI, each impact weighted by 1 + m cos(2 pi f_r t + phi) (the defect
  turns with the shaft through the load zone), truth ``location`` "inner", ``modulation_depth``.
- ``ball``: rate 2 BSF, weighted by 1 + m cos(2 pi FTF t + phi) (the ball turns with the cage),
  truth ``location`` "ball".
- ``extra_resonance``: from ``change_time_min`` on, the impacts also ring a further mode at
  ``resonance_hz``, adding ``resonance_level`` times the base RMS.
- ``growth_change``: the growth rate is multiplied by ``growth_factor`` at ``change_time_min``.
- ``dormant_onset``: no defect at all until ``onset_time_min``; then it grows from A0 to A_end.
- ``shaft_modulation``: the base plus 1x and 0.4 x 2x shaft-synchronous sinusoids (unbalance,
  looseness) growing at the defect's rate to ``shaft_1x_g`` at the last snapshot.
- ``outside``: a degradation outside the vocabulary: no impacts at all, but a lubrication-type
  rise of broadband, non-impulsive (Gaussian) vibration through the rig's modes, growing as the
  base would. A correct diagnosis of it is "unexplained".
- combinations such as ``slip+growth_change`` (``COMBINATIONS``).

``magnitude`` "clear" ends at A_end = 4 x the healthy RMS, the BPFO line of the squared envelope
spectrum some 100 times its healthy level at the end and 4 times by mid-life; "hard" ends at
0.4 x (the RMS up by under 10 %), that line some 2.5-9 times its healthy level at the end
(depending on the rig's modes, seeds 0-3), near the detection limit, and takes effect sizes
near the lower ends of their ranges.

Output: the native PRONOSTIA layout, ``<out_dir>/<name>/Bearing<C>_<N>/acc_00001.csv, ...``
(no header; hour, minute, second, microsecond, horizontal g, vertical g; 2560 rows; 3 decimals
as the originals). ``probrul.data.readers.load_bearing`` tells snapshot times from the file
numbers (10 s per number), so a spacing of S s numbers the files 1, 1 + S/10, 1 + 2 S/10, ...
and the clock columns agree with those times.
"""

from __future__ import annotations

import json
import math
import os
import zlib
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from probrul.bearings import fault_frequencies, get_bearing

FS_HZ = 25600.0  # PRONOSTIA sampling rate
N_SAMPLES = 2560  # one 0.1 s snapshot
NATIVE_INTERVAL_S = 10.0  # seconds per acc_XXXXX file number in the native layout
HEALTHY_FRACTION = 0.2  # the first 20 % of a PRONOSTIA life is taken as healthy
JITTER = 0.01  # impact-time jitter, fraction of the impact period (random slip of a real bearing)
SCATTER = 0.10  # sigma of the per-snapshot lognormal amplitude scatter
TAIL_DECAY = 9.0  # impacts earlier than 9 time constants of the slowest mode are left out (< 1e-4)
START_CLOCK_S = 9 * 3600.0  # clock of the first sample: 9:00:00, like a test started in the morning

EFFECTS = (
    "none", "slip", "inner_race", "ball", "extra_resonance", "growth_change", "dormant_onset",
    "shaft_modulation", "outside",
)
COMBINATIONS = ("slip+growth_change",)
MAGNITUDES = ("clear", "hard")

#: Per magnitude: A0 and A_end as multiples of the healthy RMS, and the effect sizes, uniform
#: ranges drawn per seed within slip 0.5-1.5 %, depth 0.5-0.9 and factor 2-4 ("hard": low ends).
#: resonance_level: RMS of the extra mode / A; shaft_1x: final 1x amplitude / healthy RMS.
LEVELS = {
    "clear": {
        "a0": 0.05, "a_end": 4.0, "slip_ratio": (0.010, 0.015), "modulation_depth": (0.7, 0.9),
        "growth_factor": (3.0, 4.0), "resonance_level": 1.0, "shaft_1x": 1.0,
    },
    "hard": {
        "a0": 0.02, "a_end": 0.4, "slip_ratio": (0.005, 0.008), "modulation_depth": (0.5, 0.7),
        "growth_factor": (2.0, 2.5), "resonance_level": 0.5, "shaft_1x": 0.3,
    },
}
_MODE_BAND_HZ = (2000.0, 9000.0)
_EXTRA_BAND_HZ = (3000.0, 10000.0)
_MODE_SPACING_HZ = 500.0  # modes closer than this would merge into one


@dataclass(frozen=True)
class Case:
    """One written case.

    Attributes:
        name: the case's name (its folder under ``out_dir``).
        effect: the cause a correct diagnosis names: "none" for a null case, else an effect of
            ``EFFECTS`` or a combination "a+b"; "outside" means the right answer is "unexplained".
        truth: the magnitudes behind the record (see ``write_case``), JSON-able.
        rpm: shaft speed (rev/min) of the source bearing's condition.
        load_n: radial load (N) of that condition.
        path: the written ``Bearing<C>_<N>`` folder.
    """

    name: str
    effect: str
    truth: dict
    rpm: float
    load_n: float
    path: Path


@dataclass(frozen=True)
class Mode:
    """One structural mode: natural frequency (Hz), damping ratio and gain per channel."""

    freq_hz: float
    zeta: float
    gain_h: float
    gain_v: float


def default_data_root() -> Path:
    """$PROBRUL_DATA, else ``shared/data`` beside the repository (as ``tests/conftest.py``)."""
    env = os.environ.get("PROBRUL_DATA")
    return Path(env) if env else Path(__file__).resolve().parents[3] / "shared" / "data"


@lru_cache(maxsize=4)
def healthy_part(source: str, data_root: Path) -> tuple[np.ndarray, np.ndarray, dict]:
    """(h, v, meta) of the first ``HEALTHY_FRACTION`` of ``source``'s life: float16 (n, 2560) in g."""
    with np.load(Path(data_root) / "femto" / f"{source}.npz", allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        n = max(1, int(HEALTHY_FRACTION * z["h"].shape[0]))
        return z["h"][:n], z["v"][:n], meta


def rig_modes(seed: int) -> tuple[tuple[Mode, ...], float]:
    """The rig of ``seed``: 2-3 modes in 2-9 kHz, damping 2-6 %, gains 0.3-1 per channel, and the
    horizontal channel's sensitivity relative to the vertical one (0.5-1). Depends on the seed only,
    so every case of a seed shares its rig."""
    rng = np.random.default_rng([seed, 0])
    n_modes = int(rng.integers(2, 4))
    while True:
        freqs = np.sort(rng.uniform(*_MODE_BAND_HZ, n_modes))
        if np.all(np.diff(freqs) >= _MODE_SPACING_HZ):
            break
    modes = tuple(
        Mode(float(f), float(rng.uniform(0.02, 0.06)), float(rng.uniform(0.3, 1.0)), float(rng.uniform(0.3, 1.0)))
        for f in freqs
    )
    return modes, float(rng.uniform(0.5, 1.0))


def background_indices(n_healthy: int, n_snapshots: int, rng: np.random.Generator) -> list[int]:
    """Which healthy snapshot backs each snapshot: a contiguous run from a random offset, or, for a
    life longer than the healthy part, back and forth through it (0, 1, .., n - 1, n - 2, ..), so
    the background never jumps (PRONOSTIA's first minutes are louder than what follows)."""
    offset = int(rng.integers(max(1, n_healthy - n_snapshots + 1)))
    if n_healthy == 1:
        return [0] * n_snapshots
    period = 2 * n_healthy - 2
    return [min(p, period - p) for p in ((offset + k) % period for k in range(n_snapshots))]


def mode_responses(t_s: np.ndarray, impacts_s: np.ndarray, weights: np.ndarray, modes: tuple[Mode, ...]) -> np.ndarray:
    """(n_modes, len(t_s)): each mode's unit-gain ringing, sum_j w_j exp(-zeta w tau) sin(w_d tau)."""
    tau = t_s[None, :] - impacts_s[:, None]
    causal = tau >= 0
    tau = np.where(causal, tau, 0.0)  # exp of a negative tau would overflow; those terms are masked
    out = np.empty((len(modes), t_s.size))
    for i, m in enumerate(modes):
        w = 2 * math.pi * m.freq_hz
        ring = np.exp(-m.zeta * w * tau) * np.sin(w * math.sqrt(1 - m.zeta**2) * tau)
        out[i] = weights @ np.where(causal, ring, 0.0)
    return out


def train_rms(modes: tuple[Mode, ...], channel: str, rate_hz: float) -> float:
    """RMS (per unit gain) of an impact train at ``rate_hz`` ringing ``modes`` on ``channel``:
    sqrt(rate * integral of the impulse response squared), the impacts adding incoherently."""
    slowest = min(m.zeta * 2 * math.pi * m.freq_hz for m in modes)
    tau = np.arange(0.0, TAIL_DECAY / slowest, 0.25 / FS_HZ)
    ir = mode_responses(tau, np.zeros(1), np.ones(1), modes)
    gains = np.array([getattr(m, f"gain_{channel}") for m in modes])
    return math.sqrt(rate_hz * np.sum((gains @ ir) ** 2) * 0.25 / FS_HZ)


def impact_times(rate_hz: float, rng: np.random.Generator, tail_s: float) -> np.ndarray:
    """Impacts (s) from ``tail_s`` before the snapshot to its end: j / rate + a random phase per
    snapshot + an i.i.d. jitter of ``JITTER`` of the period."""
    j = np.arange(-math.ceil(tail_s * rate_hz) - 1, math.ceil(N_SAMPLES / FS_HZ * rate_hz) + 1)
    return (j + rng.uniform()) / rate_hz + rng.normal(0.0, JITTER / rate_hz, j.size)


def amplitude_law(t_min: np.ndarray, a0: float, a_end: float, t_end_min: float, *,
                  change_min: float | None = None, factor: float = 1.0, onset_min: float = 0.0
                  ) -> tuple[np.ndarray, float]:
    """(A(t) in g, b in 1/min): A is 0 before ``onset_min``, then a0 exp(b (t - onset)), its rate
    b times ``factor`` after ``change_min``; b is chosen so that A(t_end_min) = a_end."""
    change = t_end_min if change_min is None else change_min
    # ln(a_end / a0) = b (change - onset) + factor b (t_end - change)
    b = math.log(a_end / a0) / ((change - onset_min) + factor * (t_end_min - change))
    exponent = np.where(t_min < change, b * (t_min - onset_min),
                        b * (change - onset_min) + factor * b * (t_min - change))
    return np.where(t_min >= onset_min, a0 * np.exp(exponent), 0.0), b


_ROW = "%d,%d,%d,%d,%.3f,%.3f\n"


def write_snapshot(path: Path, start_s: float, h: np.ndarray, v: np.ndarray) -> None:
    """One native PRONOSTIA acc file: hour, minute, second, microsecond of each sample's clock
    (``START_CLOCK_S`` + ``start_s`` + n / fs), then h and v in g with 3 decimals."""
    us = np.round((START_CLOCK_S + start_s + np.arange(h.size) / FS_HZ) * 1e6).astype(np.int64)
    sec, micro = np.divmod(us, 1_000_000)
    table = np.column_stack([(sec // 3600) % 24, (sec // 60) % 60, sec % 60, micro, h, v])
    # One %-format of the whole file is ~10x faster than np.savetxt's row loop.
    path.write_text((_ROW * h.size) % tuple(table.ravel().tolist()))


def _uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(rng.uniform(*bounds))


def _parse_effect(effect: str) -> set[str]:
    parts = set(effect.split("+"))
    unknown = parts - set(EFFECTS)
    if unknown or (parts & {"none", "outside"} and len(parts) > 1):
        raise ValueError(f"effect {effect!r}: each part must be one of {', '.join(EFFECTS)}; 'none' and "
                         "'outside' stand alone")
    if {"inner_race", "ball"} <= parts or {"growth_change", "dormant_onset"} <= parts:
        raise ValueError(f"effect {effect!r}: its parts set the same thing twice")
    return parts


def write_case(
    out_dir: str | os.PathLike,
    name: str,
    *,
    effect: str = "none",
    seed: int = 0,
    n_snapshots: int = 60,
    spacing_s: float = 60.0,
    magnitude: str = "clear",
    source: str = "Bearing1_1",
    bearing_number: int = 9,
    data_root: str | os.PathLike | None = None,
) -> Case:
    """Write one case to ``<out_dir>/<name>/Bearing<C>_<bearing_number>`` (C: ``source``'s condition).

    Args:
        out_dir, name: where; stale acc files of an earlier write there are removed.
        effect: one of ``EFFECTS`` or a combination "a+b" (module docstring).
        seed: draws the rig's modes (``rig_modes``), the effect sizes, phases, jitter and scatter;
            the same arguments give identical files.
        n_snapshots: snapshots of the life; the last is the end of life.
        spacing_s: clock seconds between snapshots, a multiple of 10 s (the native layout's step).
        magnitude: "clear" or "hard" (``LEVELS``).
        source: the real PRONOSTIA bearing whose healthy snapshots (its first ``HEALTHY_FRACTION``)
            are the background, in their measured order (``background_indices``).
        bearing_number: N of the folder name (9: no real PRONOSTIA bearing has it).
        data_root: holds ``femto/<source>.npz``; default ``default_data_root()``.

    Returns:
        The ``Case``. ``truth`` holds: location ("outer", "inner", "ball" or None), rate_hz (impact
        rate, Hz; None for "outside"), slip_ratio, a0_g, a_end_g, growth_rate_per_min (b of
        ``amplitude_law``: before a growth change, from a dormant onset), life_min, healthy_rms_g,
        horizontal_factor, modes (freq_hz, zeta, gain_h, gain_v), source, source_snapshots, seed,
        magnitude, and per effect: modulation_hz and
        modulation_depth; resonance_hz, resonance_zeta, resonance_level and change_time_min;
        growth_factor and change_time_min; onset_time_min; shaft_1x_g and shaft_2x_g; kind.
    """
    parts = _parse_effect(effect)
    if magnitude not in LEVELS:
        raise ValueError(f"magnitude must be one of {', '.join(LEVELS)}, was {magnitude!r}")
    step = spacing_s / NATIVE_INTERVAL_S
    if not (step >= 1 and step == round(step)):
        raise ValueError(f"spacing_s must be a positive multiple of {NATIVE_INTERVAL_S:g} s, was {spacing_s!r}")
    if n_snapshots < 2:
        raise ValueError(f"n_snapshots must be at least 2, was {n_snapshots!r}")
    level = LEVELS[magnitude]
    bg_h, bg_v, meta = healthy_part(source, Path(data_root) if data_root is not None else default_data_root())
    rpm, load_n, condition = float(meta["rpm"]), float(meta["load_N"]), int(meta["condition"])
    freqs = fault_frequencies(get_bearing("femto"), rpm)
    modes, h_factor = rig_modes(seed)
    # Everything but the rig from one stream per (seed, effect, magnitude); crc32 is stable across runs.
    rng = np.random.default_rng([seed, zlib.crc32(f"{effect}|{magnitude}".encode())])

    t_min = np.arange(n_snapshots) * spacing_s / 60.0
    t_end = float(t_min[-1])
    rms_ref = float(np.mean([bg_h.astype(np.float64).std(axis=1).mean(), bg_v.astype(np.float64).std(axis=1).mean()]))
    a0, a_end = level["a0"] * rms_ref, level["a_end"] * rms_ref
    location = ("inner" if "inner_race" in parts else "ball" if "ball" in parts
                else None if "outside" in parts else "outer")
    rate = {"outer": freqs.bpfo, "inner": freqs.bpfi, "ball": 2 * freqs.bsf, None: None}[location]
    truth: dict = {
        "location": location, "slip_ratio": 0.0, "life_min": n_snapshots * spacing_s / 60.0,
        "healthy_rms_g": rms_ref, "horizontal_factor": h_factor, "source": source, "seed": seed,
        "magnitude": magnitude, "modes": [asdict(m) for m in modes],
    }
    if "slip" in parts:
        truth["slip_ratio"] = _uniform(rng, level["slip_ratio"])
        rate *= 1.0 - truth["slip_ratio"]
    truth["rate_hz"] = rate

    law: dict = {}
    if "growth_change" in parts:
        law = {"change_min": _uniform(rng, (0.4, 0.6)) * t_end, "factor": _uniform(rng, level["growth_factor"])}
        truth.update(growth_factor=law["factor"], change_time_min=law["change_min"])
    if "dormant_onset" in parts:
        law = {"onset_min": _uniform(rng, (0.4, 0.6)) * t_end}
        truth["onset_time_min"] = law["onset_min"]
    scatter = np.exp(rng.normal(0.0, SCATTER, n_snapshots))
    law_g, growth_rate = amplitude_law(t_min, a0, a_end, t_end, **law)
    amplitude = law_g * scatter
    truth.update(a0_g=a0, a_end_g=a_end, growth_rate_per_min=growth_rate)

    modulation = None
    if location in ("inner", "ball"):
        modulation = (freqs.shaft if location == "inner" else freqs.ftf, _uniform(rng, level["modulation_depth"]))
        truth.update(modulation_hz=modulation[0], modulation_depth=modulation[1])
    extra = None
    if "extra_resonance" in parts:
        while True:
            f_x = _uniform(rng, _EXTRA_BAND_HZ)
            if all(abs(f_x - m.freq_hz) >= 1000.0 for m in modes):
                break
        extra = Mode(f_x, _uniform(rng, (0.02, 0.06)), 1.0, 1.0)
        change = _uniform(rng, (0.4, 0.6)) * t_end
        truth.update(resonance_hz=f_x, resonance_zeta=extra.zeta, resonance_level=level["resonance_level"],
                     change_time_min=change)
    shaft_1x = level["shaft_1x"] * rms_ref if "shaft_modulation" in parts else 0.0
    if shaft_1x:
        truth.update(shaft_1x_g=shaft_1x, shaft_2x_g=0.4 * shaft_1x)
    if location is None:
        truth["kind"] = "lubrication: broadband Gaussian vibration through the rig's modes, no impacts"

    # Unit gain = unit RMS on each channel at the base rate, so A_k is the RMS the defect adds.
    norm_rate = rate if rate is not None else freqs.bpfo
    channel = {"h": h_factor, "v": 1.0}
    gains = {c: channel[c] * np.array([getattr(m, f"gain_{c}") for m in modes]) / train_rms(modes, c, norm_rate)
             for c in "hv"}
    extra_gain = level["resonance_level"] / train_rms((extra,), "v", norm_rate) if extra else 0.0
    tail_s = TAIL_DECAY / min(m.zeta * 2 * math.pi * m.freq_hz for m in modes + ((extra,) if extra else ()))
    impulse = mode_responses(np.arange(0.0, tail_s, 1 / FS_HZ), np.zeros(1), np.ones(1), modes)
    t_s = np.arange(N_SAMPLES) / FS_HZ
    truth["source_snapshots"] = background_indices(bg_h.shape[0], n_snapshots, rng)

    folder = Path(out_dir) / name / f"Bearing{condition}_{bearing_number}"
    folder.mkdir(parents=True, exist_ok=True)
    for stale in folder.glob("acc_*.csv"):
        stale.unlink()
    for k in range(n_snapshots):
        # Every snapshot makes the same draws whatever its amplitude (0 before a dormant onset),
        # so a snapshot's phases and jitter do not depend on the amplitudes of those before it.
        impacts = impact_times(norm_rate, rng, tail_s)
        phase = rng.uniform(0.0, 2 * math.pi, 3)
        excitation = rng.standard_normal(N_SAMPLES + impulse.shape[1] - 1)
        src = truth["source_snapshots"][k]
        x = {"h": bg_h[src].astype(np.float64), "v": bg_v[src].astype(np.float64)}
        if amplitude[k] > 0 and location is None:
            # Gaussian excitation filtered by the rig's impulse response: no impulses, no lines.
            for c in "hv":
                y = np.convolve(excitation, gains[c] @ impulse, mode="valid")
                x[c] += amplitude[k] * channel[c] * y / y.std()
        elif amplitude[k] > 0:
            weights = np.ones(impacts.size)
            if modulation is not None:
                weights = 1.0 + modulation[1] * np.cos(2 * math.pi * modulation[0] * impacts + phase[0])
            rings = mode_responses(t_s, impacts, weights, modes)
            if extra is not None and t_min[k] >= truth["change_time_min"]:
                ring_x = extra_gain * mode_responses(t_s, impacts, weights, (extra,))[0]
            else:
                ring_x = np.zeros(N_SAMPLES)
            for c in "hv":
                x[c] += amplitude[k] * (gains[c] @ rings + channel[c] * ring_x)
        if shaft_1x:
            # A rotating unbalance force: h and v in quadrature, growing at the defect's rate b.
            a1 = shaft_1x * math.exp(growth_rate * (t_min[k] - t_end)) * scatter[k]
            for c, shift in (("h", math.pi / 2), ("v", 0.0)):
                x[c] += channel[c] * a1 * (np.sin(2 * math.pi * freqs.shaft * t_s + phase[1] + shift)
                                           + 0.4 * np.sin(4 * math.pi * freqs.shaft * t_s + phase[2] + shift))
        write_snapshot(folder / f"acc_{1 + k * int(step):05d}.csv", k * spacing_s, x["h"], x["v"])
    return Case(name=name, effect=effect, truth=truth, rpm=rpm, load_n=load_n, path=folder)


def standard_cases(out_dir: str | os.PathLike, seeds=(0,), magnitudes=MAGNITUDES, **kwargs) -> list[Case]:
    """Every effect of ``EFFECTS`` and ``COMBINATIONS`` at each seed and magnitude, named
    ``<effect>_<magnitude>_s<seed>``; ``kwargs`` go to ``write_case``."""
    return [
        write_case(out_dir, f"{effect}_{magnitude}_s{seed}", effect=effect, seed=seed, magnitude=magnitude, **kwargs)
        for seed in seeds
        for magnitude in magnitudes
        for effect in EFFECTS + COMBINATIONS
    ]
