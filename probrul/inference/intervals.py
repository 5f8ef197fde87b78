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
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from probrul.errors import ConfigError
from probrul.metrics import rmse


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


def held_out_source_interval(
    prepared, task, *, num_samples: int, progress: bool = True, score_test: bool = False
) -> dict:
    """Hold out each source bearing of ``prepared`` in turn and return the shift noise.

    Args:
        prepared: a trainable ``probrul.inference.fit.PreparedTask``.
        task: its task; every training uses its ``[network]`` settings and seed.
        num_samples: predictive draws of each held-out bearing.
        score_test: also score each held-out training on the test bearing ("test_rmse_without":
            how much the prediction leans on that source). Only where the test's RUL is known:
            a truncated record's is not.

    Returns:
        {"method": "held_out_source", "noise_sd": float, "held_out": [{"bearing", "rmse",
        "predictive_sd"[, "test_rmse_without"]}, ...]}; with fewer than two kept source bearings
        nothing can be held out: "noise_sd" is 0.0 and "warning" says why.
    """
    from probrul.inference.fit import train_prepared

    sources = prepared.sources
    if len(sources) < 2:
        return {"method": "held_out_source", "noise_sd": 0.0, "held_out": [],
                "warning": f"{len(sources)} kept source bearing(s): none can be held out; intervals are the posterior's"}
    truths, draws, rows = [], [], []
    for k, life in enumerate(sources):
        rest, held = prepared.without_source(k, task.network)
        if progress:
            print(f"interval calibration: training without {life.ref}", flush=True)
        fitted = train_prepared(rest, task, progress=progress)
        d = fitted.predict(held.features, held.images, num_samples=num_samples, seed=task.seed)
        truths.append(np.asarray(held.rul, dtype=float))
        draws.append(d)
        rows.append({"bearing": str(life.ref), "rmse": rmse(truths[-1], d.mean(axis=0)),
                     "predictive_sd": float(np.sqrt(np.mean(d.var(axis=0))))})
        if score_test:
            t = fitted.predict(*rest.test_inputs, num_samples=num_samples, seed=task.seed)
            rows[-1]["test_rmse_without"] = rmse(rest.test.rul, t.mean(axis=0))
    return {"method": "held_out_source", "noise_sd": shift_noise_sd(truths, draws), "held_out": rows}
