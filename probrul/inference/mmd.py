"""Gaussian-kernel maximum mean discrepancy and the physics-guided source weights of eq. 28.

::

    x (n, d), y (m, d) ──k(a, b) = mean_j exp(-|a - b|^2 / (2 sigma_j^2))──> MMD^2 (eq. 28's dist)
    calibrated parameters of K sources + target ──standardise──> MMD_k ──softmax(1 / MMD_k)──> w (K,)

Kernel: a mixture of Gaussians at ``sigma_med * (1/4, 1/2, 1, 2, 4)``, where ``sigma_med`` is the
median heuristic, the median pairwise distance in the pooled sample (Gretton et al., JMLR 13, 2012,
multi-kernel as in the MK-MMD baselines the paper compares with). Each kernel is at most 1, so
0 <= biased MMD^2 <= 2. ``mmd2`` is written in torch so that it is also the training loss of the
MMD-adaptation baseline; the bandwidth is computed on detached distances, so gradients flow
through the kernel only.

eq. 28 names a distance: ``physics_weights`` uses MMD = sqrt(biased MMD^2), the RKHS distance
between the two mean embeddings, which is never negative (the unbiased MMD^2 can be).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from probrul.errors import ConfigError, DataError

BANDWIDTH_FACTORS = (0.25, 0.5, 1.0, 2.0, 4.0)  # times the median-heuristic bandwidth
MMD_FLOOR = 1e-3  # eq. 28 divides by MMD; a source identical to the target gets 1 / 1e-3, not inf
_STD_FLOOR = 1e-12  # a parameter constant over every sample is left centred, not divided by 0


def median_bandwidth(samples: torch.Tensor) -> torch.Tensor:
    """Median pairwise Euclidean distance of ``samples`` (n, d), detached: pass x and y pooled.

    Zero distances (a point with itself, duplicates) are left out; 1 if every point coincides.
    """
    pooled = samples.detach()
    upper = torch.triu_indices(len(pooled), len(pooled), offset=1, device=pooled.device)
    dist = torch.cdist(pooled, pooled)[upper[0], upper[1]]
    positive = dist[dist > 0]
    return positive.median() if positive.numel() else torch.ones((), dtype=pooled.dtype, device=pooled.device)


def mmd2(
    x,
    y,
    *,
    bandwidths: Sequence[float] | torch.Tensor | None = None,
    unbiased: bool = True,
) -> torch.Tensor:
    """Squared MMD between samples x (n, d) and y (m, d) under a mixture-of-Gaussians kernel.

    Args:
        x, y: samples (tensors, or arrays converted to float64 tensors); same d.
        bandwidths: kernel sigmas in the units of x; None: ``median_bandwidth * BANDWIDTH_FACTORS``.
        unbiased: the U-statistic (self-pairs left out; can be slightly negative; needs n, m >= 2)
            rather than the biased V-statistic (>= 0).

    Returns:
        0-d tensor, differentiable with respect to x and y.
    """
    x, y = _as_samples(x, "x"), _as_samples(y, "y")
    if x.shape[1] != y.shape[1]:
        raise DataError(f"MMD samples need the same dimension d, got x {tuple(x.shape)} and y {tuple(y.shape)}")
    y = y.to(x.dtype)
    n, m = x.shape[0], y.shape[0]
    if unbiased and min(n, m) < 2:
        raise DataError(f"the unbiased MMD needs at least 2 samples on each side, got {n} and {m}; pass unbiased=False")
    if bandwidths is None:
        sigmas = median_bandwidth(torch.cat([x, y])) * torch.tensor(BANDWIDTH_FACTORS, dtype=x.dtype, device=x.device)
    else:
        sigmas = torch.as_tensor(bandwidths, dtype=x.dtype, device=x.device).reshape(-1)
        if sigmas.numel() == 0 or not bool((sigmas > 0).all()):
            raise ConfigError(f"bandwidths must be positive numbers, was {bandwidths!r}")
    k_xx, k_yy, k_xy = _kernel(x, x, sigmas), _kernel(y, y, sigmas), _kernel(x, y, sigmas)
    if unbiased:
        xx = (k_xx.sum() - k_xx.diagonal().sum()) / (n * (n - 1))
        yy = (k_yy.sum() - k_yy.diagonal().sum()) / (m * (m - 1))
    else:
        xx, yy = k_xx.mean(), k_yy.mean()
    return xx + yy - 2.0 * k_xy.mean()


def physics_weights(source_params: Sequence[np.ndarray], target_params: np.ndarray) -> np.ndarray:
    """eq. 28: weight of each source's discriminator from the similarity of calibrated parameters.

    Args:
        source_params: K arrays (n_k, d), posterior samples of the dynamic-model parameters of each
            source bearing's degradation region (pass log rates if their posteriors span decades).
        target_params: (n_t, d) the same parameters of the target bearing.

    Returns:
        (K,) weights ``softmax(1 / max(MMD_k, MMD_FLOOR))``, summing to 1; the closest source
        weighs most.

    Every parameter is first standardised with the mean and standard deviation of all samples
    pooled (sources and target), so parameters in um and in um/min count alike; one median
    bandwidth of the pooled standardised sample serves every pair, so the K distances share a
    kernel and compare.
    """
    if len(source_params) == 0:
        raise DataError("physics_weights needs at least one source bearing's parameters")
    sources = [_float64(_as_samples(s, f"source_params[{k}]")) for k, s in enumerate(source_params)]
    target = _float64(_as_samples(target_params, "target_params"))
    dims = {s.shape[1] for s in sources} | {target.shape[1]}
    if len(dims) != 1:
        raise DataError(f"every parameter array needs the same d columns, got d = {sorted(dims)}")
    pooled = np.concatenate([*sources, target])
    mean, std = pooled.mean(axis=0), np.maximum(pooled.std(axis=0), _STD_FLOOR)
    z_sources = [torch.from_numpy((s - mean) / std) for s in sources]
    z_target = torch.from_numpy((target - mean) / std)
    sigmas = median_bandwidth(torch.cat([*z_sources, z_target])) * torch.tensor(BANDWIDTH_FACTORS,
                                                                               dtype=torch.float64)
    dist = np.array(
        [float(mmd2(z, z_target, bandwidths=sigmas, unbiased=False).clamp_min(0.0).sqrt()) for z in z_sources]
    )
    logits = 1.0 / np.maximum(dist, MMD_FLOOR)
    logits -= logits.max()  # softmax without overflow: 1 / MMD reaches 1000
    weights = np.exp(logits)
    return weights / weights.sum()


def _kernel(a: torch.Tensor, b: torch.Tensor, sigmas: torch.Tensor) -> torch.Tensor:
    """(len(a), len(b)) mean over sigmas of exp(-|a_i - b_j|^2 / (2 sigma^2))."""
    sq = _sq_dist(a, b)
    return torch.exp(-sq[..., None] / (2.0 * sigmas * sigmas)).mean(dim=-1)


def _sq_dist(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(len(a), len(b)) squared distances; unlike cdist's, the gradient at distance 0 is finite."""
    sq = (a * a).sum(-1)[:, None] + (b * b).sum(-1)[None, :] - 2.0 * a @ b.T
    return sq.clamp_min(0.0)


def _as_samples(x, name: str) -> torch.Tensor:
    t = x if isinstance(x, torch.Tensor) else torch.as_tensor(np.asarray(x, dtype=np.float64))
    if not t.is_floating_point():
        t = t.to(torch.float64)
    if t.ndim != 2 or t.shape[0] == 0:
        raise DataError(f"{name} must be a non-empty (n_samples, d) array, got shape {tuple(t.shape)}")
    if not bool(torch.isfinite(t).all()):
        raise DataError(f"{name} holds NaN or inf")
    return t


def _float64(t: torch.Tensor) -> np.ndarray:
    return t.detach().to(device="cpu", dtype=torch.float64).numpy()
