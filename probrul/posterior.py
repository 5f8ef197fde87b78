"""ArviZ export of a particle-filter calibration (Algorithm 1, eqs. 14-16) and NetCDF storage.

:func:`to_inference_data` turns a ``probrul.inference.smc.FilterResult`` into an
``arviz.InferenceData`` built with ``arviz.from_dict`` (arviz 0.x on Python 3.11):

=====================  ==================================================  ==========================
group                  variables                                           dims after (chain, draw)
=====================  ==================================================  ==========================
posterior              every state and rate of the particles               (time_min, ...)
log_likelihood         ``<variable>``: log p(y_t | particle)                (time_min,)
sample_stats           ``ess``, ``log_marginal_likelihood`` (per-step      (time_min,)
                       increment), ``resampled``; equal for every draw
observed_data          ``<variable>``: per-snapshot summaries, if given     (time_min, summary)
posterior_predictive   ``<variable>``: the same predicted per particle      (time_min, summary)
=====================  ==================================================  ==========================

The N particles are the draws of one chain. At snapshots where the filter did not resample,
the particles carry unequal weights; they are turned into equally weighted draws here by
systematic resampling with ``seed``, so every posterior draw counts once. The total log
evidence, particle count, seed and threshold are attributes.

    >>> import numpy as np
    >>> from probrul.inference.smc import run_filter
    >>> from probrul.models.damage import DamageStateModel
    >>> model = DamageStateModel()
    >>> flat = lambda state, y, t: np.zeros(len(state["width_um"]))
    >>> result = run_filter(model, [None] * 3, [0.0, 10.0, 20.0], flat, num_particles=8, seed=0)
    >>> idata = to_inference_data(result, dims=model.dims, coords=model.coords)
    >>> idata.posterior["width_rate"].dims
    ('chain', 'draw', 'time_min', 'rate_stage')
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import arviz as az
import numpy as np
import torch

from probrul.atomic import atomic_path
from probrul.errors import ConfigError, DataError
from probrul.inference.smc import FilterResult, systematic_resample

_SAMPLE_STATS = ("ess", "log_marginal_likelihood", "resampled")


def to_inference_data(
    result: FilterResult,
    *,
    observed: np.ndarray | None = None,
    predicted: np.ndarray | None = None,
    summary_names: Sequence[str] | None = None,
    variable: str = "summaries",
    dims: Mapping[str, Sequence[str]] | None = None,
    coords: Mapping[str, Sequence] | None = None,
    seed: int = 0,
) -> az.InferenceData:
    """The filter history as InferenceData; see the module docstring for the layout.

    Args:
        result: a finished filter run with T snapshots and N particles.
        observed: measured per-snapshot summaries, shape (T, S).
        predicted: the same summaries predicted for each of ``result.particles``,
            shape (T, N, S); default ``result.predicted``, what the likelihood returned.
        summary_names: S names for the ``summary`` coordinate (default 0..S-1).
        variable: name of the observed, predicted and log-likelihood variable.
        dims, coords: names of the states' trailing axes, e.g. ``DamageStateModel.dims`` and
            ``.coords``; axes without a name get ArviZ's ``<var>_dim_<i>`` (i counts time_min).
        seed: seeds the systematic resampling of the snapshots that carry unequal weights.

    Raises:
        ConfigError: shapes that do not match the result, or a reserved name.
    """
    n_steps, n = result.log_weights.shape
    dims = {k: list(v) for k, v in (dims or {}).items()}
    coords = {k: list(v) for k, v in (coords or {}).items()}
    if "time_min" in coords or "summary" in coords:
        raise ConfigError("coords 'time_min' and 'summary' are set from the result; do not pass them")
    if variable in result.particles or variable in _SAMPLE_STATS:
        raise ConfigError(f"'variable' {variable!r} clashes with a state or sample_stats name")
    ancestors = _equal_weight_ancestors(result, seed)

    def draws(values: np.ndarray) -> np.ndarray:
        # (T, N, ...) weighted per step -> (chain=1, draw=N, T, ...) equally weighted
        picked = np.take_along_axis(values, _expand(ancestors, values.ndim), axis=1)
        return np.swapaxes(picked, 0, 1)[np.newaxis]

    def per_step(values: np.ndarray) -> np.ndarray:
        # one value per snapshot, repeated for every draw so that draw-wise selection works
        return np.broadcast_to(values, (1, n, n_steps)).copy()

    per_step_stats = (result.ess, result.log_evidence_increments, result.resampled)
    groups = {
        "posterior": {name: draws(values) for name, values in result.particles.items()},
        "sample_stats": {name: per_step(v) for name, v in zip(_SAMPLE_STATS, per_step_stats)},
    }
    all_dims = {name: ["time_min", *dims.get(name, [])] for name in result.particles}
    all_dims.update({name: ["time_min"] for name in _SAMPLE_STATS})
    all_coords = {"time_min": result.times_min, **coords}

    if predicted is None:
        predicted = result.predicted
    summaries = _check_summaries(observed, predicted, n_steps, n, summary_names)
    if summaries is not None:
        all_coords["summary"] = summaries
        all_dims[variable] = ["time_min", "summary"]
    if observed is not None:
        groups["observed_data"] = {variable: np.asarray(observed, dtype=np.float64)}
    if predicted is not None:
        groups["posterior_predictive"] = {variable: draws(np.asarray(predicted, dtype=np.float64))}

    idata = az.from_dict(
        **groups,
        coords=all_coords,
        dims=all_dims,
        attrs={
            "inference": "sequential importance resampling (Algorithm 1)",
            "num_particles": n,
            "seed": result.seed,
            "ess_threshold": result.ess_threshold,
            "log_evidence": result.log_evidence,
            "resampling_seed": seed,
        },
    )
    # Separately, because here the variable has no summary axis: one number per snapshot.
    idata.add_groups(
        {"log_likelihood": {variable: draws(result.log_likelihood)}},
        coords={"time_min": result.times_min},
        dims={variable: ["time_min"]},
    )
    return idata


def save_netcdf(idata: az.InferenceData, path: str | os.PathLike) -> Path:
    """Write ``idata`` to ``path`` (h5netcdf) atomically: temp file in the same folder, rename."""
    path = Path(path)
    with atomic_path(path) as tmp:
        idata.to_netcdf(str(tmp), engine="h5netcdf")
    return path


def load_netcdf(path: str | os.PathLike) -> az.InferenceData:
    """Read an InferenceData file written by :func:`save_netcdf` fully into memory."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"no InferenceData file at {path}")
    # eager, so that no file handle stays open and the file can be replaced later
    with az.rc_context(rc={"data.load": "eager"}):
        return az.from_netcdf(str(path), engine="h5netcdf")


def _check_summaries(observed, predicted, n_steps: int, n: int, summary_names) -> list | None:
    """The ``summary`` coordinate, after checking ``observed`` (T, S) and ``predicted`` (T, N, S)."""
    sizes = []
    if observed is not None:
        shape = np.shape(observed)
        if len(shape) != 2 or shape[0] != n_steps:
            raise ConfigError(f"'observed' must have shape (T={n_steps}, S), had {shape}")
        sizes.append(shape[1])
    if predicted is not None:
        shape = np.shape(predicted)
        if len(shape) != 3 or shape[:2] != (n_steps, n):
            raise ConfigError(f"'predicted' must have shape (T={n_steps}, N={n}, S), had {shape}")
        sizes.append(shape[2])
    if not sizes:
        return None
    if len(set(sizes)) > 1:
        raise ConfigError(f"'observed' has {sizes[0]} summaries but 'predicted' has {sizes[1]}")
    if summary_names is None:
        return list(range(sizes[0]))
    if len(summary_names) != sizes[0]:
        raise ConfigError(f"got {len(summary_names)} summary_names for {sizes[0]} summaries")
    return list(summary_names)


def _equal_weight_ancestors(result: FilterResult, seed: int) -> np.ndarray:
    """(T, N) indices that turn each snapshot's weighted particles into equal-weight draws."""
    n_steps, n = result.log_weights.shape
    rng = np.random.default_rng(seed)
    ancestors = np.tile(np.arange(n), (n_steps, 1))
    for t in range(n_steps):
        if not result.resampled[t]:
            weights = torch.from_numpy(np.exp(result.log_weights[t]))
            ancestors[t] = systematic_resample(weights, float(rng.random())).numpy()
    return ancestors


def _expand(indices: np.ndarray, ndim: int) -> np.ndarray:
    return indices.reshape(indices.shape + (1,) * (ndim - 2))
