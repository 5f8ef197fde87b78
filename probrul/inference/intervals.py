"""Predictive intervals that account for the shift between bearings (``[network] interval``).

The BDDN's posterior predictive (eqs. 22-23) learns its observation noise on the source bearings,
where the network fits well; on a bearing it has not seen, the error is dominated by the shift
between bearings, which nothing in the ELBO measures. On PRONOSTIA that leaves 90 % intervals
covering 0.2-0.7 of the truth (reports/results.md).

``interval = "held_out_source"`` measures that shift error the way the task meets it: each source
bearing k in turn is held out, the network is trained on the other sources (same settings, same
adaptation target; the eq. 28 weights, the input scaling and the elapsed clock refitted on them,
so that k is as unseen as the test bearing) and predicts k. Its residuals about the held-out
predictive mean give the shift error; the final predictive draws get independent Gaussian noise
whose variance is what the held-out squared error exceeds the held-out predictive variance by,
averaged with equal weight per held-out bearing (moment matching, so that the widened predictive
has the held-out bearings' mean squared error). This is a cross-domain analogue of split
conformal calibration with a Gaussian shape; it assumes the test bearing differs from the sources
about as much as they differ from each other, and costs one extra training per source bearing.
The trainings themselves are run by ``probrul.pipeline.fit.held_out_source_interval``; this
module holds the arithmetic.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from probrul.errors import ConfigError


def shift_noise_sd(truths: Sequence[np.ndarray], draws: Sequence[np.ndarray]) -> float:
    """The extra noise sd (normalised RUL) that makes the predictive match held-out errors.

    Args:
        truths: per held-out bearing, its normalised RUL (n_k,).
        draws: per held-out bearing, its posterior predictive draws (num_samples, n_k).

    Returns:
        sqrt(max(0, mean_k [MSE_k - mean predictive variance_k])), where MSE_k is the mean squared
        residual of bearing k's truth about its predictive mean.
    """
    if not truths or len(truths) != len(draws):
        raise ConfigError(f"shift_noise_sd needs one draws array per truth, got {len(truths)} and {len(draws)}")
    excess = []
    for y, d in zip(truths, draws):
        y, d = np.asarray(y, dtype=float), np.asarray(d, dtype=float)
        if d.ndim != 2 or d.shape[1] != y.shape[0]:
            raise ConfigError(f"draws must be (num_samples, {y.shape[0]}), got {d.shape}")
        mse = float(np.mean((y - d.mean(axis=0)) ** 2))
        excess.append(mse - float(np.mean(d.var(axis=0))))
    return float(np.sqrt(max(0.0, float(np.mean(excess)))))


def widen(samples: np.ndarray, sd: float, rng: np.random.Generator) -> np.ndarray:
    """``samples`` (num_samples, n) plus independent N(0, sd^2) noise, clipped to [0, 1]."""
    return np.clip(samples + rng.normal(0.0, sd, size=samples.shape), 0.0, 1.0).astype(samples.dtype)
