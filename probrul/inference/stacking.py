"""Stacking of RUL predictors: mixture weights chosen on held-out source bearings by CRPS.

::

    components c = 1..C (e.g. physics RUL, life given survival), each giving draws at the
    post-FPT snapshots of held-out source bearings k
    ──for each weight vector w on a simplex grid: the mixture's CRPS on the normalised scale
      (RUL / k's post-FPT life), averaged over k's snapshots, then over the bearings alike──>
    the w with the lowest mean; ``mixture`` then draws from it for the test bearing

A mixture's CRPS is not the weighted CRPS of its parts (a mixture of two sharp, disagreeing
predictors is wider than either), so each candidate mixture is scored as a whole. The weights
are chosen on the sources only, never on the test bearing.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from probrul.errors import ConfigError
from probrul.metrics import crps_from_samples

GRID_STEP = 0.1


def simplex_grid(n_components: int, step: float = GRID_STEP) -> np.ndarray:
    """(G, C) weight vectors on the simplex with coordinates in multiples of ``step``."""
    if n_components < 1:
        raise ConfigError(f"stacking needs at least one component, got {n_components}")
    k = int(round(1.0 / step))
    rows = [c for c in itertools.product(range(k + 1), repeat=n_components - 1) if sum(c) <= k]
    return np.array([[*c, k - sum(c)] for c in rows], dtype=float) / k


def mixture(components: Sequence[np.ndarray], weights: np.ndarray, num_samples: int,
            rng: np.random.Generator) -> np.ndarray:
    """(num_samples, ...) draws of the mixture: component c with probability ``weights[c]``, then
    one of its draws (each component (n_c, ...), the trailing shapes equal)."""
    weights = np.asarray(weights, dtype=float)
    if len(components) != weights.size or not np.isclose(weights.sum(), 1.0) or (weights < 0).any():
        raise ConfigError(f"mixture needs one non-negative weight per component summing to 1, got {weights}")
    which = rng.choice(weights.size, size=num_samples, p=weights)
    out = np.empty((num_samples, *np.shape(components[0])[1:]))
    for c, draws in enumerate(components):
        rows = np.flatnonzero(which == c)
        if rows.size:
            out[rows] = np.asarray(draws)[rng.integers(len(draws), size=rows.size)]
    return out


def stack_weights(components: Sequence[Sequence[np.ndarray]], truths: Sequence[np.ndarray],
                  scales: Sequence[float], *, step: float = GRID_STEP, num_samples: int = 200,
                  seed: int = 0) -> tuple[np.ndarray, float]:
    """Weights minimising the held-out bearings' mean normalised CRPS.

    Args:
        components: per held-out bearing k, per component c, draws (n_draws, n_k) (min).
        truths: per bearing, the true RUL (n_k,) (min).
        scales: per bearing, its post-FPT life (min), the normaliser.

    Returns:
        (C,) weights and their mean CRPS (bearings weighed alike).
    """
    if not components or not (len(components) == len(truths) == len(scales)):
        raise ConfigError("stack_weights needs components, truths and scales for the same bearings")
    rng = np.random.default_rng(seed)
    grid = simplex_grid(len(components[0]), step)
    scores = np.zeros(len(grid))
    for comps, y, scale in zip(components, truths, scales):
        y = np.asarray(y, dtype=float)
        for g, w in enumerate(grid):
            mix = mixture(comps, w, num_samples, rng)
            scores[g] += float(np.mean(crps_from_samples(mix / scale, y / scale)))
    best = int(np.argmin(scores))
    return grid[best], float(scores[best] / len(components))
