"""Stacking of RUL predictors: mixture weights chosen on held-out source bearings by CRPS, and
whether a conformal step helps, chosen the same way.

::

    components c = 1..C (e.g. physics RUL, life given survival), each giving draws at the
    post-FPT snapshots of held-out source bearings k
    ──for each weight vector w on a simplex grid: the mixture's CRPS on the normalised scale
      (RUL / k's post-FPT life), averaged over k's snapshots, then the geometric mean over the
      bearings (``held_out_score``)──> the w with the lowest; ``mixture`` then draws from it
    the mixture's held-out draws ──each bearing k by a conformal fit to the others, scored as
      above──> the conformal step is kept only where it lowers that score (``choose_conformal``)

A mixture's CRPS is not the weighted CRPS of its parts (a mixture of two sharp, disagreeing
predictors is wider than either), so each candidate mixture is scored as a whole. Why the
geometric mean: on the normalised scale one bearing that fails minutes after its FPT scores a CRPS
of 5-40 where the others score 0.1-0.5, so an arithmetic mean is that bearing's score alone and
picks whatever is least wrong there; the geometric mean weighs a halving of the CRPS alike on every
bearing. The weights and the conformal choice see the sources only, never the test bearing.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from probrul.errors import ConfigError
from probrul.inference.conformal import ConformalRul, fit_conformal
from probrul.metrics import crps_from_samples

GRID_STEP = 0.1
CRPS_FLOOR = 1e-9  # a held-out CRPS of 0 would make the geometric mean 0 whatever the others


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


def held_out_score(draws: Sequence[np.ndarray], truths: Sequence[np.ndarray], scales: Sequence[float]) -> float:
    """Geometric mean over held-out bearings of each one's mean normalised CRPS (module docstring).

    Args:
        draws: per bearing, (n_draws, n_k) draws (min); truths: its true RUL (n_k,) (min);
            scales: its post-FPT life (min).
    """
    logs = [np.log(max(float(np.mean(crps_from_samples(np.asarray(d) / s, np.asarray(y, dtype=float) / s))),
                       CRPS_FLOOR)) for d, y, s in zip(draws, truths, scales, strict=True)]
    return float(np.exp(np.mean(logs)))


def stack_weights(components: Sequence[Sequence[np.ndarray]], truths: Sequence[np.ndarray],
                  scales: Sequence[float], *, step: float = GRID_STEP, num_samples: int = 200,
                  seed: int = 0) -> tuple[np.ndarray, float]:
    """Weights minimising the held-out bearings' :func:`held_out_score`.

    Args:
        components: per held-out bearing k, per component c, draws (n_draws, n_k) (min).
        truths: per bearing, the true RUL (n_k,) (min).
        scales: per bearing, its post-FPT life (min), the normaliser.

    Returns:
        (C,) weights and their score.
    """
    if not components or not (len(components) == len(truths) == len(scales)):
        raise ConfigError("stack_weights needs components, truths and scales for the same bearings")
    rng = np.random.default_rng(seed)
    grid = simplex_grid(len(components[0]), step)
    scores = [held_out_score([mixture(comps, w, num_samples, rng) for comps in components], truths, scales)
              for w in grid]
    best = int(np.argmin(scores))
    return grid[best], float(scores[best])


def choose_conformal(truths: Sequence[np.ndarray], draws: Sequence[np.ndarray], scales: Sequence[float], *,
                     offset_min: float, num_samples: int) -> tuple[ConformalRul | None, float, float]:
    """The conformal fit to all held-out bearings if it lowers their :func:`held_out_score`, else None.

    Each bearing k is scored by a conformal fit to the others only (a fit that had seen k would
    flatter itself), against the draws as they are.

    Args:
        truths, scales: as :func:`stack_weights`; draws: per bearing, the mixture's (n_draws, n_k) (min).
        offset_min: the conformal log offset (``fit_conformal``).

    Returns:
        (the fit or None, the score without it, the score with it); with one bearing there is no
        one to hold out, and the answer is (None, score, nan).
    """
    raw = held_out_score(draws, truths, scales)
    if len(truths) < 2:
        return None, raw, float("nan")
    adjusted = []
    for k in range(len(truths)):
        others = [i for i in range(len(truths)) if i != k]
        fit = fit_conformal([truths[i] for i in others], [draws[i] for i in others], offset_min=offset_min)
        d = np.asarray(draws[k])
        adjusted.append(np.stack([fit.draws(d[:, j], num_samples) for j in range(d.shape[1])], axis=1)
                        if d.shape[1] else d)
    with_conformal = held_out_score(adjusted, truths, scales)
    if with_conformal >= raw:
        return None, raw, with_conformal
    return fit_conformal(list(truths), list(draws), offset_min=offset_min), raw, with_conformal
