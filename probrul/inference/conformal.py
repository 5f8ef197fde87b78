"""Conformal RUL distributions calibrated on held-out source bearings (``crepes``).

::

    each held-out source bearing k, at its post-FPT snapshots: predictive draws D (min), truth y
        log scale, offset c: z = log(y + c), z^ = median log(D + c), sigma = sd of log(D + c)
        residuals z - z^ and sigmas, at most ``per_bearing`` of them, evenly spaced in time
    ──crepes.ConformalPredictiveSystem (normalised by sigma)──> ConformalRul
    a new prediction's draws ──its z^ and sigma──> the conformal predictive distribution's values
        at the percentiles 100 (i + 1/2) / n, i < n (clipped to those the residuals resolve)
        ──exp, - c──> n quantile draws (min)

The unit is the caller's: minutes for the stack (``probrul.pipeline.prognosis``), the normalised RUL
for the network's ``[network] interval = "conformal"`` (``probrul.pipeline.fit``); "min" in the
names below reads as that unit.

Why bearings, not snapshots: the snapshots of one bearing are a time series with one life, so
they are far from exchangeable with each other; bearings are closer to it (each an independent
run to failure). Taking the same number of snapshots from each held-out bearing makes the
calibration set a sample of bearings, each weighed alike, which is what "the next bearing" asks;
the guarantee is then about as good as the test bearing is exchangeable with the held-out ones,
and no better. Why the log scale: RUL errors grow with the RUL, and a log keeps intervals
positive. Why sigma: it lets the interval widen where the underlying predictive is unsure
(normalised conformal regression, as in ``crepes``), while the residuals set its coverage. Each
sigma gets ``beta``, the median sigma of the calibration set, added (the smoothing of crepes'
``DifficultyEstimator``): a held-out prediction that was sure of itself and wrong would otherwise
give a score of residual / (a tiny sigma), which every later interval would be stretched by.
Normalising helps only where the spread predicts the error: when the held-out residuals' size is
not positively rank-correlated with their sigmas (Spearman), the scores are the residuals
themselves (sigma 1 for every prediction). Held-out bearings that a component predicted sure and
wrong (a Weibull given survival far past the others' lives concentrates a small RUL) would
otherwise make the largest scores, which the widest new predictive multiplies: with four held-out
PRONOSTIA bearings, upper bounds of 1e14 min. A new prediction's sigma is clipped to the range the calibration set spans: the scaling is
calibrated only over the spreads it saw, and a predictive far wider than any held-out one (a
mixture that is unsure of everything, early in a life) would otherwise multiply the extreme
scores into upper bounds of 1e14 min.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.stats import spearmanr

from probrul.errors import ConfigError

PER_BEARING = 50
SIGMA_FLOOR = 0.05  # log units: a predictive collapsed to a point still gets some width


@dataclass(frozen=True)
class ConformalRul:
    """A fitted conformal predictive system on log(RUL + offset).

    Attributes:
        cps: the ``crepes.ConformalPredictiveSystem``.
        offset_min: c (min), keeps log(RUL + c) finite at RUL = 0 (one snapshot interval).
        n_calibration: residuals it was fitted on; bearings: how many bearings they came from.
        beta: added to every sigma (log units; module docstring).
        sigma_range: (smallest, largest) sigma of the calibration set, to which a new
            prediction's sigma is clipped (log units; module docstring).
        normalised: whether scores are residual / (sigma + beta), or the residuals themselves.
    """

    cps: object
    offset_min: float
    n_calibration: int
    bearings: int
    beta: float = 0.0
    sigma_range: tuple[float, float] = (SIGMA_FLOOR, np.inf)
    normalised: bool = True

    def draws(self, draws_min: np.ndarray, num_samples: int | None = None) -> np.ndarray:
        """(num_samples,) quantile draws (min) of the conformal distribution about ``draws_min``."""
        draws_min = np.asarray(draws_min, dtype=float)
        n = num_samples or draws_min.size
        z_hat, sigma = _location_scale(draws_min, self.offset_min)
        sigma = float(np.clip(sigma, *self.sigma_range)) + self.beta if self.normalised else 1.0
        # Percentiles beyond what n_calibration residuals resolve would be infinite: the extreme
        # draws take the extreme residual instead.
        edge = 100.0 / (self.n_calibration + 1)
        percentiles = np.clip(100.0 * (np.arange(n) + 0.5) / n, edge, 100.0 - edge)
        z = self.cps.predict(np.array([z_hat]), sigmas=np.array([sigma]), higher_percentiles=percentiles,
                             y_min=float(np.log(self.offset_min)), seed=0)
        return np.maximum(np.exp(np.asarray(z, dtype=float).ravel()) - self.offset_min, 0.0)


def fit_conformal(truths_min: Sequence[np.ndarray], draws_min: Sequence[np.ndarray], *, offset_min: float,
                  per_bearing: int = PER_BEARING) -> ConformalRul:
    """Fit :class:`ConformalRul` on held-out bearings (module docstring).

    Args:
        truths_min: per bearing, its true RUL (n_k,) (min) at the scored snapshots.
        draws_min: per bearing, the predictive draws (num_samples, n_k) (min) at the same snapshots.
        offset_min: c > 0 (min).
        per_bearing: at most this many snapshots of each bearing, evenly spaced.

    Raises:
        ConfigError: no bearing, mismatched shapes, or a non-positive offset.
    """
    from crepes import ConformalPredictiveSystem  # scikit-learn behind it: imported when used

    if not truths_min or len(truths_min) != len(draws_min):
        raise ConfigError(f"fit_conformal needs one draws array per truth array, got {len(truths_min)} and {len(draws_min)}")
    if not offset_min > 0:
        raise ConfigError(f"offset_min must be > 0, was {offset_min!r}")
    residuals, sigmas = [], []
    for y, d in zip(truths_min, draws_min):
        y, d = np.asarray(y, dtype=float), np.asarray(d, dtype=float)
        if d.ndim != 2 or d.shape[1] != y.size:
            raise ConfigError(f"draws must be (num_samples, {y.size}), got {d.shape}")
        if y.size == 0:
            continue
        for j in evenly_spaced(y.size, per_bearing):
            z_hat, sigma = _location_scale(d[:, j], offset_min)
            residuals.append(np.log(y[j] + offset_min) - z_hat)
            sigmas.append(sigma)
    if not residuals:
        raise ConfigError("fit_conformal: no scored snapshot in any held-out bearing")
    residuals, sigmas = np.asarray(residuals), np.asarray(sigmas)
    beta = float(np.median(sigmas))
    normalised = bool(np.ptp(sigmas) > 0 and spearmanr(np.abs(residuals), sigmas).statistic > 0)
    scale = sigmas + beta if normalised else np.ones_like(sigmas)
    cps = ConformalPredictiveSystem().fit(residuals, sigmas=scale)
    used = sum(1 for y in truths_min if np.size(y))
    return ConformalRul(cps, float(offset_min), len(residuals), used, beta,
                        (float(np.min(sigmas)), float(np.max(sigmas))), normalised)


def evenly_spaced(n: int, k: int) -> np.ndarray:
    """Indices of at most ``k`` of ``n`` items, evenly spaced, first and last included."""
    return np.unique(np.linspace(0, n - 1, min(k, n)).round().astype(int))


def _location_scale(draws_min: np.ndarray, offset_min: float) -> tuple[float, float]:
    z = np.log(np.maximum(draws_min, 0.0) + offset_min)
    return float(np.median(z)), max(float(np.std(z)), SIGMA_FLOOR)
