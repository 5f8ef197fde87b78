"""Exponential degradation of the vibration peak since FPT (Gebraeel et al., 2005), extrapolated to
the failure criterion: the data-driven degradation baseline of PHM, beside the physics.

::

    a bearing's record so far, from the FPT found in it by now: tau_j (min since FPT),
        y_j = log of the snapshot's peak |acceleration| (g), either channel
    the sources' whole post-FPT records, time scaled to the bearing's condition by ISO 281
        ──least squares per source──> (a_k, b_k) ──their mean and covariance──> prior (a, b) ~ N(m0, S0)
        their pooled residual sd s and lag-1 autocorrelation rho ──> the noise of one snapshot
    y = a + b tau + e ──conjugate Gaussian update──> (a, b) | y ~ N(m_n, S_n)
    each posterior draw: the first passage of log D, tau* = (log D - a) / b (b > 0),
        RUL = tau* - tau_now (0 if the line is past D already), censored at the horizon where
        b <= 0 or tau* lies beyond it

Why the peak: PRONOSTIA's runs stop when the vibration amplitude passes 20 g, so the peak is the
quantity the criterion D is stated in, and a learned threshold is needed only where the rig has
none (then D is the sources' median peak at their end). Why the autocorrelation: the residuals of
consecutive snapshots are far from independent, and treating n snapshots as n independent ones
would shrink the posterior of (a, b) by sqrt(n); the noise variance is inflated by
(1 + rho) / (1 - rho), the variance factor of the mean of an AR(1) series.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from probrul.errors import DataError

MAX_RHO = 0.95  # caps the inflation at 39x: a residual series cannot be fully dependent


class TrendError(DataError):
    """The sources' records make no trend prior (fewer than two with a post-FPT part)."""


@dataclass(frozen=True)
class TrendPrior:
    """Prior of the line y = a + b tau (y: log peak in log g, tau: min since FPT).

    Attributes:
        mean: (2,) prior mean of (a, b); cov: (2, 2) its covariance.
        noise_sd: sd of one snapshot's y about the line (log g), inflated for autocorrelation.
        sources: how many source bearings it was fitted on.
    """

    mean: np.ndarray
    cov: np.ndarray
    noise_sd: float
    sources: int


def log_peak(h: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n,) log of each snapshot's peak |acceleration| (g) over both channels; h, v (n, samples) in g."""
    peak = np.maximum(np.abs(np.asarray(h, dtype=float)).max(axis=-1), np.abs(np.asarray(v, dtype=float)).max(axis=-1))
    return np.log(np.maximum(peak, 1e-12))


def fit_trend_prior(taus_min: Sequence[np.ndarray], log_peaks: Sequence[np.ndarray]) -> TrendPrior:
    """The prior from sources' post-FPT series (module docstring); each ``taus_min`` already in
    the target's time (ISO 281-scaled).

    Raises:
        TrendError: fewer than two sources with three or more post-FPT snapshots.
    """
    lines, residuals = [], []
    for tau, y in zip(taus_min, log_peaks):
        tau, y = np.asarray(tau, dtype=float), np.asarray(y, dtype=float)
        if tau.size < 3 or np.ptp(tau) <= 0:
            continue
        b, a = np.polyfit(tau, y, 1)
        lines.append((a, b))
        residuals.append(y - (a + b * tau))
    if len(lines) < 2:
        raise TrendError(f"a trend prior needs two source bearings with a post-FPT record, got {len(lines)}")
    lines = np.asarray(lines)
    mean = lines.mean(axis=0)
    # Two or three sources give a nearly singular covariance: a tenth of each variance is added to
    # its diagonal (a ridge that keeps the prior proper without moving its centre).
    cov = np.cov(lines.T) + np.diag(0.1 * lines.var(axis=0) + 1e-12)
    pooled = np.concatenate(residuals)
    rho = np.clip(np.mean([_lag1(r) for r in residuals]), 0.0, MAX_RHO)
    sd = float(np.std(pooled) * np.sqrt((1 + rho) / (1 - rho)))
    return TrendPrior(mean, cov, max(sd, 1e-3), len(lines))


def trend_rul(tau_min: np.ndarray, log_peak_g: np.ndarray, tau_now_min: float, prior: TrendPrior, *,
              log_threshold_g: float, num_samples: int, rng: np.random.Generator,
              horizon_min: float) -> np.ndarray:
    """(num_samples,) RUL draws (min) at ``tau_now_min`` from the post-FPT series so far (module
    docstring); a draw that never reaches ``log_threshold_g`` within ``horizon_min`` of now is the horizon."""
    tau, y = np.asarray(tau_min, dtype=float), np.asarray(log_peak_g, dtype=float)
    x = np.stack([np.ones_like(tau), tau], axis=1)
    precision0 = np.linalg.inv(prior.cov)
    precision = precision0 + x.T @ x / prior.noise_sd**2
    cov = np.linalg.inv(precision)
    mean = cov @ (precision0 @ prior.mean + x.T @ y / prior.noise_sd**2)
    a, b = rng.multivariate_normal(mean, cov, size=num_samples).T
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = np.where(b > 0, (log_threshold_g - a) / b, np.inf)
    return np.clip(crossing - tau_now_min, 0.0, horizon_min)


def _lag1(r: np.ndarray) -> float:
    r = r - r.mean()
    denom = float(np.dot(r, r))
    return float(np.dot(r[1:], r[:-1]) / denom) if r.size > 2 and denom > 0 else 0.0
