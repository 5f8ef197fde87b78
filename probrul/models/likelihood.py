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

Measurement equation (eq. 15): X(t) = F[theta(t)] + v(t). The simulated signal gets the
measurement noise v (white, std ``noise_g`` estimated from the healthy start of the measured
life) before it is summarised, so a simulation is compared with data on the data's terms.
Summaries then get a Gaussian error whose variance is ``summary_sd**2 + gamma**2``, where
gamma^2 (eq. 16) is the spread of the T reference models of the ensemble (masses, stiffness,
damping perturbed around Table III) at the same damage state.

``correlation_log_weight`` keeps Algorithm 1's weight as an option for comparison.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probrul.bearings import BearingGeometry, fault_frequencies
from probrul.errors import ConfigError
from probrul.models.dynamics import MECH_FIELDS
from probrul.signal import envelope_spectrum, kurtosis, rms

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
    cols = {
        "log_rms_h": lambda: np.log(rms(h) + tiny),
        "log_rms_v": lambda: np.log(rms(v) + tiny),
        "kurtosis_h": lambda: np.log(kurtosis(h) + tiny),
        "kurtosis_v": lambda: np.log(kurtosis(v) + tiny),
    }
    out = [cols[n]() for n in names if n in cols]
    if any(n.startswith("band_") for n in names):
        spec = np.abs(np.fft.rfft(v - v.mean(axis=-1, keepdims=True), axis=-1)) ** 2
        edges = np.linspace(0, spec.shape[-1], N_BANDS + 1).astype(int)
        total = v.shape[-1] ** 2
        out += [np.log(spec[..., a:b].sum(axis=-1) / total + tiny) for a, b in zip(edges[:-1], edges[1:])]
    if any(n.startswith("env_") for n in names):
        ff = fault_frequencies(geometry, rpm)
        freqs, env = envelope_spectrum(v, fs_hz)
        df = freqs[1] - freqs[0]
        for f0 in (ff.bpfo, ff.bpfi):
            amp = 0.0
            for k in (1, 2, 3):
                idx = np.abs(freqs - k * f0) <= max(df, 0.01 * k * f0)
                amp = amp + env[..., idx].max(axis=-1)
            out.append(np.log(amp + tiny))
    return np.stack(out, axis=-1)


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


def gaussian_log_likelihood(sim: np.ndarray, observed: np.ndarray, noise: SummaryNoise) -> np.ndarray:
    """Eqs. 15-16 on summaries: log N(observed | mean_T sim, sd^2 + gamma^2), summed over summaries.

    Args:
        sim: (n_particles, T, n_summaries) summaries of each particle's T ensemble members.
        observed: (n_summaries,) summaries of the measured snapshot.
        noise: observation noise of each summary.

    Returns:
        (n_particles,) log-likelihood.
    """
    mean = sim.mean(axis=1)
    # eq. 16: model-form variance of the ensemble; unbiased, since T is a handful of members.
    gamma2 = sim.var(axis=1, ddof=1) if sim.shape[1] > 1 else np.zeros_like(mean)
    var = noise.sd**2 + gamma2
    resid = observed - mean
    return -0.5 * np.sum(resid**2 / var + np.log(2 * np.pi * var), axis=-1)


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
