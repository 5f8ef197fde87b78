"""Vibration likelihood of a damage state: eq. 15 on phase-robust snapshot summaries, eq. 16 variance.

Algorithm 1 scores a particle by the correlation of raw simulated and measured signals. For
impulsive signals whose ball phase is unknown that correlation is close to noise: two
simulations of the same defect shifted by half a ball pass correlate near zero. probrul scores
summaries of each snapshot that do not depend on the phase instead:

- ``log_rms_h``, ``log_rms_v``: natural log of the RMS (g) of each channel;
- ``kurtosis_h``, ``kurtosis_v``: log of the non-excess kurtosis (impulsiveness);
- ``band_<k>_v`` (set ``full``): log energy of the vertical channel in four equal bands over
  0-12.8 kHz;
- ``env_bpfo_v``, ``env_bpfi_v`` (set ``full``): log envelope-spectrum amplitude summed over the
  first three orders of BPFO / BPFI.

Set ``criticism`` (model criticism, ``probrul.inference.criticism``) carries the signatures of
the model extensions (``probrul.models.extensions``), from the vertical channel only (the
model's horizontal pedestal response is a few hundredths of a g, below any sensor's noise):

- ``log_rms_v``, ``kurtosis_v`` as above;
- ``bandlog_<k>_v``: log energy (as ``band_<k>_v``) in band k of ``N_FINE_BANDS`` equal bands
  of 800 Hz over 0-12.8 kHz. Absolute, not shares of the total: a band that holds only noise
  then stays put as the defect grows, where its share would repeat the RMS once per band and
  weigh it many times over. An extra structural resonance lifts the bands around its frequency;
- ``env_order_bpfo_v``, ``env_order_bpfi_v`` (and, for checks only, ``env_order_bsf_v``,
  ``env_order_ftf_v``): frequency of the largest envelope-spectrum line in a window around
  BPFO / BPFI / BSF / FTF, in shaft orders, located to a fraction of a bin by zero padding
  (``ENVELOPE_PAD`` x) and parabolic interpolation of the log amplitude (as
  ``probrul.signal.peak_frequency``); rolling-element slip lowers the BPFO order by 1 - s.
  Windows are ``ORDER_WINDOWS`` (relative to the nominal order), wide enough for a 10 % slip;
- ``env_ratio_v``: log of the largest envelope line in the BPFI window over that in the BPFO
  window (which race carries the defect);
- ``env_sideband_v``: log of the mean envelope amplitude at the located BPFI line +- the shaft
  rate over the line's own amplitude (an inner-race defect is modulated once per revolution);
- ``shaft_1x_v``, ``shaft_2x_v``: log power of the 1x (2x) shaft line over the mean power at
  the half orders beside them (1.5x, 2.5x), from one least-squares fit of a sine and a cosine
  at each of the four orders and a mean (unbalance and looseness put lines at 1x and 2x). A
  contrast, not an absolute level: low-frequency broadband energy (a late PRONOSTIA snapshot
  has 70x its healthy level at 1.37x) lifts line and half orders alike. A snapshot shorter
  than ``SHAFT_MIN_REVOLUTIONS`` revolutions cannot part the orders: both are 0 there, in
  data and simulation alike, and weigh nothing.

The set ``criticism_checks`` adds what the checks test but the likelihood leaves out: log RMS
and kurtosis of the horizontal channel and the BSF order (a peak frequency with no line under
it is uniform noise in its window). ``env_order_ftf_v`` is available by name but not checked:
FTF (13 Hz at 1800 rpm) lies within the main lobe of the window around 0 Hz in a 0.1 s
snapshot (10 Hz bins), so its "peak" measures the envelope's low-frequency leakage, not a cage
line; check it only with snapshots of a second or more. ``bandfrac_<k>_v`` (log share of the energy in
each of ``N_FRACTION_BANDS`` bands of 1.6 kHz) is available by name; the checks leave it out,
as the shares of the noise-only bands repeat the RMS.

Measurement equation (eq. 15): X(t) = F[theta(t)] + v(t). The simulated signal gets the
measurement noise v (white, std ``noise_g`` estimated from the healthy start of the measured
life) before it is summarised, so a simulation is compared with data on the data's terms.
Summaries then get a Gaussian error whose variance is ``summary_sd**2 + gamma**2``, where
gamma^2 (eq. 16) is the spread of the T reference models of the ensemble (masses, stiffness,
damping perturbed around Table III) at the same damage state.

With ``pooled=True`` gamma^2 is the mean of the particles' ensemble variances instead of each
particle's own. With T = 2 members a particle's variance is a chi-square with one degree of
freedom, often near zero: particles whose two members happen to agree win by their small
variance alone, the weights degenerate and the filter loses the track (observed with the
``full`` set on simulated lives: widths at a third of the truth after 30 min). Pooling keeps
eq. 16's model-form variance but estimates it from the whole cloud. :func:`robust_summary_sd`
is the matching estimate of ``summary_sd`` (see there).

``correlation_log_weight`` keeps Algorithm 1's weight as an option for comparison.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
from scipy.special import gammaln

from probrul.bearings import BearingGeometry, fault_frequencies
from probrul.errors import ConfigError
from probrul.models.dynamics import MECH_FIELDS
from probrul.signal import envelope_spectrum, power_spectrum, rms_and_kurtosis, spectrum

SUMMARY_SETS: dict[str, tuple[str, ...]] = {
    "rms_kurtosis": ("log_rms_h", "log_rms_v", "kurtosis_h", "kurtosis_v"),
    "full": (
        "log_rms_h",
        "log_rms_v",
        "kurtosis_h",
        "kurtosis_v",
        "band_0_v",
        "band_1_v",
        "band_2_v",
        "band_3_v",
        "env_bpfo_v",
        "env_bpfi_v",
    ),
}
N_BANDS = 4
N_FRACTION_BANDS = 8
N_FINE_BANDS = 16
ENVELOPE_PAD = 8
# Search windows of the envelope peak orders, relative to the nominal fault order.
ORDER_WINDOWS = {"bpfo": (0.86, 1.05), "bpfi": (0.95, 1.12), "bsf": (0.9, 1.1), "ftf": (0.85, 1.15)}
SHAFT_ORDERS = (1.0, 1.5, 2.0, 2.5)  # the lines and the half orders they are read against
SHAFT_MIN_REVOLUTIONS = 2.0  # orders half a revolution apart are a full cycle apart over two
_ENVELOPE_ORDER_NAMES = tuple(f"env_order_{k}_v" for k in ORDER_WINDOWS)
# log_rms_v and kurtosis_v sit in columns 1 and 3, as in every set.
SUMMARY_SETS["criticism"] = (
    "env_ratio_v",
    "log_rms_v",
    "env_sideband_v",
    "kurtosis_v",
    "env_order_bpfo_v",
    "env_order_bpfi_v",
    *(f"bandlog_{k}_v" for k in range(N_FINE_BANDS)),
    "shaft_1x_v",
    "shaft_2x_v",
)
SUMMARY_SETS["criticism_checks"] = (
    "log_rms_h",
    "log_rms_v",
    "kurtosis_h",
    "kurtosis_v",
    *(n for n in SUMMARY_SETS["criticism"] if n not in ("log_rms_v", "kurtosis_v")),
    "env_order_bsf_v",
)


def summary_names(summary_set: str) -> tuple[str, ...]:
    try:
        return SUMMARY_SETS[summary_set]
    except KeyError:
        raise ConfigError(f"unknown summary set {summary_set!r}; choose one of {', '.join(SUMMARY_SETS)}") from None


def snapshot_summaries(
    h: np.ndarray,
    v: np.ndarray,
    *,
    fs_hz: float,
    rpm: float,
    geometry: BearingGeometry,
    summary_set: str = "rms_kurtosis",
) -> np.ndarray:
    """Summaries of snapshots: h, v are (..., n_samples) in g; returns (..., n_summaries)."""
    names = summary_names(summary_set)
    h = np.asarray(h, dtype=float)
    v = np.asarray(v, dtype=float)
    tiny = 1e-12
    out = {}
    for channel, x in (("h", h), ("v", v)):
        if f"log_rms_{channel}" in names or f"kurtosis_{channel}" in names:
            level, kurt = rms_and_kurtosis(x)
            out[f"log_rms_{channel}"] = np.log(level + tiny)
            out[f"kurtosis_{channel}"] = np.log(kurt + tiny)
    # the band powers and the envelope orders share v's FFT
    v_spectrum = functools.cache(lambda: spectrum(v))
    if any(n.startswith("band_") for n in names):
        spec = power_spectrum(v, v_spectrum())
        edges = np.linspace(0, spec.shape[-1], N_BANDS + 1).astype(int)
        total = v.shape[-1] ** 2
        for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            out[f"band_{k}_v"] = np.log(spec[..., a:b].sum(axis=-1) / total + tiny)
    if "env_bpfo_v" in names or "env_bpfi_v" in names:
        ff = fault_frequencies(geometry, rpm)
        freqs, env = envelope_spectrum(v, fs_hz)
        df = freqs[1] - freqs[0]
        for name, f0 in (("env_bpfo_v", ff.bpfo), ("env_bpfi_v", ff.bpfi)):
            amp = 0.0
            for k in (1, 2, 3):
                idx = np.abs(freqs - k * f0) <= max(df, 0.01 * k * f0)
                amp = amp + env[..., idx].max(axis=-1)
            out[name] = np.log(amp + tiny)
    if any(n.startswith(("bandfrac_", "bandlog_")) for n in names):
        spec = power_spectrum(v, v_spectrum())
        total = spec.sum(axis=-1) + tiny
        edges = np.linspace(0, spec.shape[-1], N_FRACTION_BANDS + 1).astype(int)
        for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            out[f"bandfrac_{k}_v"] = np.log(spec[..., a:b].sum(axis=-1) / total + tiny)
        edges = np.linspace(0, spec.shape[-1], N_FINE_BANDS + 1).astype(int)
        for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            out[f"bandlog_{k}_v"] = np.log(spec[..., a:b].sum(axis=-1) / v.shape[-1] ** 2 + tiny)
    if any(n in names for n in (*_ENVELOPE_ORDER_NAMES, "env_ratio_v", "env_sideband_v")):
        lines = {k for k in ORDER_WINDOWS if f"env_order_{k}_v" in names}
        if "env_ratio_v" in names or "env_sideband_v" in names:
            lines |= {"bpfo", "bpfi"}
        out.update(_envelope_order_summaries(v, fs_hz, rpm, geometry, lines, v_spectrum()))
    if "shaft_1x_v" in names or "shaft_2x_v" in names:
        out.update(_shaft_line_summaries(v, fs_hz, rpm))
    return np.stack([out[n] for n in names], axis=-1)


def _shaft_line_summaries(v: np.ndarray, fs_hz: float, rpm: float) -> dict:
    """``shaft_1x_v`` and ``shaft_2x_v`` (each (...,)) of snapshots v (..., n_samples) in g."""
    n = v.shape[-1]
    if n / fs_hz * rpm / 60.0 < SHAFT_MIN_REVOLUTIONS:
        zero = np.zeros(v.shape[:-1])
        return {"shaft_1x_v": zero, "shaft_2x_v": zero}
    power = shaft_order_powers(v, fs_hz, rpm)
    log_half = np.log(0.5 * (power[..., 1] + power[..., 3]) + 1e-30)
    return {"shaft_1x_v": np.log(power[..., 0] + 1e-30) - log_half,
            "shaft_2x_v": np.log(power[..., 2] + 1e-30) - log_half}


def shaft_order_powers(x: np.ndarray, fs_hz: float, rpm: float) -> np.ndarray:
    """(..., K) least-squares power (g^2) at each order of ``SHAFT_ORDERS`` of snapshots x (..., n_samples)."""
    x = np.asarray(x)
    # one 2-D product: numpy runs a stacked (3-D) matmul as many small ones, 4x slower here
    coef = x.reshape(-1, x.shape[-1]) @ shaft_projector(x.shape[-1], float(fs_hz), float(rpm))  # (rows, 1 + 2 K)
    return (coef[:, 1::2] ** 2 + coef[:, 2::2] ** 2).reshape(*x.shape[:-1], -1)


@functools.lru_cache(maxsize=16)
def shaft_projector(n: int, fs_hz: float, rpm: float) -> np.ndarray:
    """(n, 1 + 2 K) least-squares projector onto a mean and a sine and cosine per shaft order."""
    t = np.arange(n) / fs_hz
    w = 2 * np.pi * (rpm / 60.0) * np.asarray(SHAFT_ORDERS)[:, None] * t
    basis = np.empty((1 + 2 * len(SHAFT_ORDERS), n))
    basis[0], basis[1::2], basis[2::2] = 1.0, np.sin(w), np.cos(w)
    return np.linalg.pinv(basis)


def _envelope_order_summaries(v: np.ndarray, fs_hz: float, rpm: float, geometry: BearingGeometry,
                              lines: set[str], v_spectrum: np.ndarray | None = None) -> dict:
    """The ``env_order_<line>_v`` columns of ``lines`` (keys of ``ORDER_WINDOWS``), each (...,),
    and ``env_ratio_v`` and ``env_sideband_v`` if ``lines`` holds BPFO and BPFI; ``v_spectrum``:
    v's ``probrul.signal.spectrum``, if already computed."""
    ff = fault_frequencies(geometry, rpm)
    shaft = ff.shaft
    n = v.shape[-1]
    half = max(1, ENVELOPE_PAD // 2)  # +- half a bin of the unpadded spectrum
    windows = {key: ORDER_WINDOWS[key] for key in ORDER_WINDOWS if key in lines}
    # Every bin read below (windows, their neighbours, the BPFI line's sidebands) lies in this
    # range, with margin, so the zoomed spectrum gives the numbers of the whole one.
    margin = (half + 2) * fs_hz / (ENVELOPE_PAD * n)
    lows = [lo * getattr(ff, key) - (key == "bpfi") * shaft for key, (lo, _) in windows.items()]
    highs = [hi * getattr(ff, key) + (key == "bpfi") * shaft for key, (_, hi) in windows.items()]
    freqs, env = envelope_spectrum(v, fs_hz, pad_to=ENVELOPE_PAD * n, range_hz=(min(lows) - margin, max(highs) + margin),
                                   spec=v_spectrum)
    df = freqs[1] - freqs[0]
    log_env = np.log(env + 1e-300)
    out, peaks = {}, {}
    for key, (lo, hi) in windows.items():
        f0 = getattr(ff, key)
        idx = np.nonzero((freqs >= lo * f0) & (freqs <= hi * f0))[0]
        if idx.size == 0:
            raise ConfigError(
                f"summary env_order_{key}_v: its window {lo * f0:.2f}-{hi * f0:.2f} Hz holds no bin of the envelope "
                f"spectrum of a {n / fs_hz:.3g} s snapshot at {rpm:g} rpm; leave it out or use longer snapshots")
        k = idx[0] + np.argmax(env[..., idx], axis=-1)
        a = np.take_along_axis(log_env, (k - 1)[..., None], -1)[..., 0]
        b = np.take_along_axis(log_env, k[..., None], -1)[..., 0]
        c = np.take_along_axis(log_env, (k + 1)[..., None], -1)[..., 0]
        denom = a - 2 * b + c
        with np.errstate(divide="ignore", invalid="ignore"):
            shift = np.where(denom < 0, 0.5 * (a - c) / denom, 0.0)
        out[f"env_order_{key}_v"] = (freqs[k] + np.clip(shift, -0.5, 0.5) * df) / shaft
        peaks[key] = (k, b)
    if not {"bpfo", "bpfi"} <= lines:
        return out
    out["env_ratio_v"] = peaks["bpfi"][1] - peaks["bpfo"][1]
    k, line = peaks["bpfi"]
    step = int(round(shaft / df))
    side = 0.0
    for centre in (k - step, k + step):
        lo = np.clip(centre - half, 0, env.shape[-1] - 1)
        idx = np.clip(lo[..., None] + np.arange(2 * half + 1), 0, env.shape[-1] - 1)
        side = side + 0.5 * np.take_along_axis(env, idx, -1).max(axis=-1)
    out["env_sideband_v"] = np.log(side + 1e-12) - line
    return out


# env_order_* are in shaft orders, not log units: their floor is the log-unit floor times this
# (0.01 orders for a floor of 0.1, 0.3 Hz at 30 Hz, 0.2 % of BPFO; a 10 % floor would hide slip).
ORDER_FLOOR_SCALE = 0.1


def summary_floors(names: tuple[str, ...], floor: float) -> np.ndarray:
    """(S,) sd floors in each summary's unit: ``floor`` for log summaries, scaled for orders."""
    return np.array([floor * ORDER_FLOOR_SCALE if n.startswith("env_order_") else floor for n in names])


def robust_summary_sd(baseline: np.ndarray, floor: float | np.ndarray) -> np.ndarray:
    """Noise sd of each summary from its baseline snapshots (B, S), robust to trend and outliers.

    ``1.4826 MAD(diff) / sqrt(2)``: the median absolute first difference ignores a slow trend
    (a defect already growing during the baseline inflates the plain std) and a few outlying
    snapshots, and is the sd for Gaussian noise. It can still be too small for summaries whose
    noise is heavy-tailed (an envelope peak with no line under it jumps across its window) or
    that later carry model-form error the baseline does not show, so it is floored at
    ``floor`` (scalar or (S,)); the pooled eq. 16 variance carries the state-dependent part.
    """
    baseline = np.asarray(baseline, dtype=float)
    if baseline.ndim != 2 or baseline.shape[0] < 2:
        raise ConfigError(f"the summary baseline needs >= 2 snapshots, had shape {baseline.shape}")
    d = np.diff(baseline, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return np.maximum(1.4826 * mad / np.sqrt(2.0), floor)


def ensemble_overrides(
    geometry: BearingGeometry,
    n_members: int,
    *,
    spread: float = 0.1,
    seed: int = 0,
    fields: tuple[str, ...] = MECH_FIELDS[:9],
) -> dict[str, np.ndarray]:
    """T reference models of eq. 16: Table III masses, stiffness and damping of ``geometry``
    scaled by independent log-normal factors of relative spread ``spread``.

    Member 0 is Table III itself. Returns ``{field: (T,) values}`` for
    ``probrul.models.dynamics.mech_matrix``; ``np.tile`` it to pair every particle with every member.
    """
    if n_members < 1:
        raise ConfigError(f"ensemble size must be >= 1, was {n_members}")
    if not (0 <= spread < 1):
        raise ConfigError(f"ensemble spread must be in [0, 1), was {spread}")
    rng = np.random.default_rng(seed)
    factors = np.exp(spread * rng.standard_normal((n_members, len(fields))))
    factors[0] = 1.0
    return {name: getattr(geometry, name) * factors[:, i] for i, name in enumerate(fields)}


@dataclass(frozen=True)
class SummaryNoise:
    """Observation noise of the summaries: ``sd`` (n_summaries,), in the summaries' log units."""

    sd: np.ndarray


def predictive_moments(sim: np.ndarray, noise: SummaryNoise, *, pooled: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Mean (N, S) and variance (N, S) of the eqs. 15-16 predictive of each particle's summaries.

    ``sim`` is (N, T, S); the variance is ``sd^2 + gamma^2``, gamma^2 per particle, or its mean
    over particles with ``pooled`` (module docstring).
    """
    mean = sim.mean(axis=1)
    # eq. 16: model-form variance of the ensemble; unbiased, since T is a handful of members.
    gamma2 = sim.var(axis=1, ddof=1) if sim.shape[1] > 1 else np.zeros_like(mean)
    if pooled:
        gamma2 = np.broadcast_to(gamma2.mean(axis=0), mean.shape)
    return mean, noise.sd**2 + gamma2


def gaussian_log_likelihood(
    sim: np.ndarray, observed: np.ndarray, noise: SummaryNoise, *, pooled: bool = False
) -> np.ndarray:
    """Eqs. 15-16 on summaries: log N(observed | mean_T sim, sd^2 + gamma^2), summed over summaries.

    Args:
        sim: (n_particles, T, n_summaries) summaries of each particle's T ensemble members.
        observed: (n_summaries,) summaries of the measured snapshot.
        noise: observation noise of each summary.
        pooled: gamma^2 pooled over particles (module docstring); False is eq. 16 per particle.

    Returns:
        (n_particles,) log-likelihood.
    """
    mean, var = predictive_moments(sim, noise, pooled=pooled)
    resid = observed - mean
    return -0.5 * np.sum(resid**2 / var + np.log(2 * np.pi * var), axis=-1)


def student_t_log_likelihood(
    sim: np.ndarray, observed: np.ndarray, noise: SummaryNoise, *, dof: float, pooled: bool = False
) -> np.ndarray:
    """As :func:`gaussian_log_likelihood`, with Student-t errors of ``dof`` degrees of freedom
    and the same scale (N,): a snapshot far off every particle (PRONOSTIA has isolated
    impulsive ones) costs each particle about the same, instead of handing all the weight to
    the one particle that happens to be nearest.
    """
    mean, var = predictive_moments(sim, noise, pooled=pooled)
    z2 = (observed - mean) ** 2 / var
    const = gammaln(0.5 * (dof + 1)) - gammaln(0.5 * dof) - 0.5 * np.log(dof * np.pi * var)
    return np.sum(const - 0.5 * (dof + 1) * np.log1p(z2 / dof), axis=-1)


def correlation_log_weight(sim_signal: np.ndarray, observed_signal: np.ndarray, floor: float = 1e-6) -> np.ndarray:
    """Algorithm 1, step 3: log of the Pearson correlation of the ensemble-mean simulated signal
    with the measured one, floored at ``floor`` (negative correlations carry no weight).

    Args:
        sim_signal: (n_particles, T, n_samples); observed_signal: (n_samples,).
    """
    x = sim_signal.mean(axis=1)
    x = x - x.mean(axis=-1, keepdims=True)
    y = observed_signal - observed_signal.mean()
    corr = (x @ y) / (np.linalg.norm(x, axis=-1) * np.linalg.norm(y) + 1e-300)
    return np.log(np.maximum(corr, floor))
