"""ArviZ export of a particle-filter calibration (Algorithm 1, eqs. 14-16) and NetCDF storage.

:func:`to_inference_data` turns a ``probrul.inference.smc.FilterResult`` into an
``arviz.InferenceData`` built with ``arviz.from_dict`` (arviz 0.x on Python 3.11):

=====================  ==================================================  ==========================
group                  variables                                           dims after (chain, draw)
=====================  ==================================================  ==========================
posterior              every state and rate: filtering marginals           (time_min, ...)
lineage                the same states: ancestral lineages (trajectories)  (time_min, ...)
log_likelihood         ``<variable>``: one-step-ahead pointwise terms      (time_min,)
sample_stats           ``ess``, ``log_marginal_likelihood`` (per-step      (time_min,)
                       increment), ``resampled``, ``distinct_ancestors``,
                       ``collapsed``, ``at_bound``; equal for every draw
                       ``distinct``, ``bound_fraction`` per diagnosed site  (time_min, site)
observed_data          ``<variable>``: per-snapshot summaries, if given     (time_min, summary)
posterior_predictive   ``<variable>``: the same predicted per particle      (time_min, summary)
=====================  ==================================================  ==========================

What a draw means differs between the groups; each group and each of its variables says so in
its ``semantics`` attribute, which the NetCDF file keeps:

- ``posterior`` holds, at each time t, equally weighted draws of the filtering marginal
  p(state_t | y_1..y_t): causal, but draw i at t and draw i at t+1 are unrelated particles. At
  snapshots where the filter did not resample the particles carry unequal weights; they are
  turned into equally weighted draws here by systematic resampling with ``seed``.
  ``posterior_predictive`` draw i is what the likelihood simulated for posterior draw i.
- ``lineage`` draw i is one trajectory: a final particle, drawn by its weight, traced back
  through the filter's ancestry (``FilterResult.lineages``). The draws sample the smoothing
  distribution p(state_1..T | y_1..y_T) (genealogy tracing, Kitagawa 1996), so at time t they
  use data after t. Its last time equals the posterior's. Early times share few ancestors (path
  degeneracy): there the lineages repeat a handful of values. A site that the filter jitters
  after resampling (Liu-West) moves along a lineage where it would be static.
- ``log_likelihood`` draw j at time t is the filter's proposal j before the update at t (not
  posterior draw j): ``log p(y_t | x~_t^j) + log(N w_{t-1,j})``
  (``FilterResult.one_step_log_likelihood``), so that its log-mean-exp over draws is the
  filter's evidence increment log p(y_t | y_1..y_{t-1}) (of the tempered likelihood at the
  baseline snapshots of a calibration with ``warmup_temper`` < 1). Their sum over time, the
  prequential log score (one-step-ahead ELPD), is the log evidence, with scipy or xarray::

      (scipy.special.logsumexp(idata.log_likelihood["summaries"], axis=(0, 1)) - np.log(N)).sum()
      ll = idata.log_likelihood["summaries"]
      (ll.reduce(scipy.special.logsumexp, dim=("chain", "draw")) - np.log(ll.sizes["draw"])).sum()

  ``az.loo`` on this group is not meaningful: PSIS-LOO assumes draws from the posterior given
  all data and reweights them by 1 / p(y_t | draw) to leave y_t out, but these draws never saw
  y_t, and y_1..y_T are a time series, not exchangeable. It warns about the Pareto k values;
  its ``elpd_loo`` is not the prequential score (only its ``elpd_loo + p_loo``, the lppd, is).

The total log evidence, particle count, seed and threshold are attributes.

An honest filter state. ``ess`` is the weight ESS 1 / sum w^2 before the step's resampling; it
sees the weights only, so a cloud whose particles all hold one state (clamped to a damage cap,
where the likelihood no longer tells them apart) still shows an ESS near N. ``sample_stats``
therefore also holds ``probrul.inference.smc.particle_diagnostics``: ``distinct`` (number of
distinct values of each diagnosed site among the particles that carry weight),
``bound_fraction`` (posterior share at or beyond a bound the model enforces, ``bounds``),
``distinct_ancestors`` (distinct parents of the step's resampling; N where it did not resample)
and the flags ``collapsed`` (some site has at most ``collapse_max`` distinct values) and
``at_bound`` (some site has ``bound_fraction >= bound_threshold``). The flagged snapshot times are
the attributes ``collapsed_min`` and ``at_bound_min`` (float arrays, empty if none), and
:func:`describe_flags` words them. At a snapshot that resampled the filter's Liu-West jitter has
moved the copies apart (and off a cap, either side), so a collapse shows at the snapshots
between resamplings, which at an even ESS are most of them.

ArviZ calls, each tested on a calibration netCDF to raise no warning (arviz 0.23, except the
``MatplotlibDeprecationWarning`` that arviz 0.23's own plotting code raises under matplotlib
3.11, whatever the data) and no KeyError:

- ``az.summary(idata, kind="stats")``. The default ``kind="all"`` adds r_hat, ESS and MCSE,
  MCMC diagnostics that need two or more chains of correlated draws; the filter has one set of
  N particles per time, so arviz logs "Shape validation failed" and returns NaN r_hat. Those
  columns have no meaning here; ``sample_stats`` holds the filter's own diagnostics.
- ``az.plot_posterior(idata, var_names=["width_um"], coords={"time_min": [t]})``: a site at a
  few times. Without the selection there is one panel per site and time, more than arviz's
  ``plot.max_subplots`` (40) for any real calibration, and arviz warns that it drops the rest.
- ``az.plot_ppc(idata)``: observed ``<variable>`` (time_min, summary) against the posterior
  predictive, flattened over times and summaries; ``coords={"summary": [name]}`` picks one
  summary. Only the summaries are in ``observed_data``: a calibration's other per-snapshot
  constants (snapshot index, summary sd) are in ``constant_data``, which plot_ppc leaves alone.
- ``az.plot_trace(idata)``, or with ``var_names`` / ``coords`` to select: the "trace" over
  draws is over particles (draws are exchangeable, not a chain), so read it as a rug of the
  filtering marginal, not as mixing.

    >>> import numpy as np
    >>> from scipy.special import logsumexp
    >>> from probrul.inference.smc import run_filter
    >>> from probrul.models.damage import DamageStateModel
    >>> model = DamageStateModel()
    >>> flat = lambda state, y, t: np.zeros(len(state["width_um"]))
    >>> result = run_filter(model, [None] * 3, [0.0, 10.0, 20.0], flat, num_particles=8, seed=0)
    >>> idata = to_inference_data(result, dims=model.dims, coords=model.coords)
    >>> idata.posterior["width_rate"].dims
    ('chain', 'draw', 'time_min', 'rate_stage')
    >>> idata.lineage["width_um"].attrs["semantics"].split(":")[0]
    'ancestral lineage'
    >>> prequential = (logsumexp(idata.log_likelihood["summaries"], axis=(0, 1)) - np.log(8)).sum()
    >>> bool(np.isclose(prequential, result.log_evidence))
    True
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
from probrul.inference.smc import FilterResult, particle_diagnostics, systematic_resample

_SAMPLE_STATS = ("ess", "log_marginal_likelihood", "resampled", "distinct_ancestors", "collapsed",
                 "at_bound", "distinct", "bound_fraction")
#: What a draw means in each group (the ``semantics`` attribute of the group and its variables).
SEMANTICS = {
    "posterior": "filtering marginal at each time_min (uses data up to t): equally weighted "
                 "draws; draw i at t and t+1 are unrelated particles",
    "posterior_predictive": "what the likelihood simulated for posterior draw i at each time_min "
                            "(filtering, as posterior)",
    "lineage": "ancestral lineage: draw i is one trajectory, smoothed (uses data after t); "
               "early times share few ancestors",
    "log_likelihood": "one-step-ahead (pre-update) pointwise term log p(y_t | proposal i) + "
                      "log(N w_{t-1,i}); its log-mean-exp over draws at each time_min is the "
                      "evidence increment log p(y_t | y_<t); draw i is not posterior draw i",
    "sample_stats": "filter diagnostics per time_min, the same for every draw",
    "observed_data": "measured per-snapshot summaries",
    "constant_data": "per-snapshot and per-summary constants of the run, not random",
}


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
    bounds: Mapping[str, tuple[float, float]] | None = None,
    diagnosed_sites: Sequence[str] | None = None,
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
        bounds, diagnosed_sites: the hard bounds of the states (e.g.
            ``DamageStateModel.state_bounds``) and the sites to diagnose (default every
            floating-point state), for ``probrul.inference.smc.particle_diagnostics``.

    Raises:
        ConfigError: shapes that do not match the result, a reserved name, or a bound or
            diagnosed site that is not a state.
    """
    n_steps, n = result.log_weights.shape
    dims = {k: list(v) for k, v in (dims or {}).items()}
    coords = {k: list(v) for k, v in (coords or {}).items()}
    if {"time_min", "summary", "site"} & set(coords):
        raise ConfigError("coords 'time_min', 'summary' and 'site' are set from the result; do not pass them")
    if variable in result.particles or variable in _SAMPLE_STATS:
        raise ConfigError(f"'variable' {variable!r} clashes with a state or sample_stats name")
    ancestors = _equal_weight_ancestors(result, seed)
    # the lineages end in the posterior draws of the last snapshot
    lineage_rows = result.lineages(ancestors[-1])

    def draws(values: np.ndarray, rows: np.ndarray = ancestors) -> np.ndarray:
        # (T, N, ...) per step, picked by rows (T, N) -> (chain=1, draw=N, T, ...)
        picked = np.take_along_axis(values, _expand(rows, values.ndim), axis=1)
        return np.swapaxes(picked, 0, 1)[np.newaxis]

    def per_step(values: np.ndarray) -> np.ndarray:
        # one value per snapshot (and site), repeated for every draw so that draw-wise selection works
        return np.broadcast_to(values, (1, n, *np.shape(values))).copy()

    diag = particle_diagnostics(result, bounds, sites=diagnosed_sites)
    distinct_ancestors = np.array([len(np.unique(row)) for row in result.ancestors], dtype=np.int64)
    per_step_stats = (result.ess, result.log_evidence_increments, result.resampled, distinct_ancestors,
                      diag.collapsed, diag.at_bound, diag.distinct, diag.bound_fraction)
    groups = {
        "posterior": {name: draws(values) for name, values in result.particles.items()},
        "sample_stats": {name: per_step(v) for name, v in zip(_SAMPLE_STATS, per_step_stats)},
    }
    all_dims = {name: ["time_min", *dims.get(name, [])] for name in result.particles}
    all_dims.update({name: ["time_min"] for name in _SAMPLE_STATS})
    all_dims.update(distinct=["time_min", "site"], bound_fraction=["time_min", "site"])
    state_coords = {"time_min": result.times_min, **coords}
    all_coords = {**state_coords, "site": list(diag.sites)}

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
            "collapsed_min": result.times_min[diag.collapsed],
            "at_bound_min": result.times_min[diag.at_bound],
            "collapse_max": diag.collapse_max,
            "bound_threshold": diag.bound_threshold,
        },
    )
    # draw j: the filter's proposal j, in its own order (not resampled)
    one_step = np.swapaxes(result.one_step_log_likelihood, 0, 1)[np.newaxis]
    lineage = {name: draws(values, lineage_rows) for name, values in result.particles.items()}
    # Separately: the log-likelihood has no summary axis, and "lineage" is not an ArviZ group
    # (a dataset, not a dict, keeps add_groups from warning about it).
    idata.add_groups(
        log_likelihood=az.dict_to_dataset(
            {variable: one_step}, coords={"time_min": result.times_min},
            dims={variable: ["time_min"]},
        ),
        lineage=az.dict_to_dataset(lineage, coords=state_coords, dims=all_dims),
    )
    for group in idata.groups():
        _label(idata[group], SEMANTICS[group])
    return idata


def flagged_snapshots(idata: az.InferenceData) -> dict[str, np.ndarray]:
    """``{"collapsed": times, "at_bound": times}`` (min) of the flagged snapshots (module docstring)."""
    stats = idata.sample_stats
    times = stats["time_min"].values
    return {flag: times[stats[flag].values[0, 0].astype(bool)] for flag in ("collapsed", "at_bound")}


def describe_flags(idata: az.InferenceData) -> str:
    """The flagged snapshots in words, e.g. ``"collapsed 350-395 min (46 of 396 snapshots)"``;
    ``"none"`` if no snapshot is flagged. Runs of consecutive snapshots are shown as ranges."""
    times = idata.sample_stats["time_min"].values
    parts = []
    for flag, at in flagged_snapshots(idata).items():
        if at.size:
            name = "collapsed" if flag == "collapsed" else "at a bound"
            parts.append(f"{name} {_ranges(times, at)} min ({at.size} of {times.size} snapshots)")
    return "; ".join(parts) or "none"


def _ranges(times: np.ndarray, at: np.ndarray) -> str:
    """``at`` (a subset of ``times``) as comma-separated runs of consecutive snapshots."""
    index = np.searchsorted(times, at)
    runs, start = [], 0
    for k in range(1, len(index) + 1):
        if k == len(index) or index[k] != index[k - 1] + 1:
            a, b = at[start], at[k - 1]
            runs.append(f"{a:g}" if a == b else f"{a:g}-{b:g}")
            start = k
    return ", ".join(runs)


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


def _label(dataset, semantics: str) -> None:
    """Set the ``semantics`` attribute of ``dataset`` and of each of its variables."""
    dataset.attrs["semantics"] = semantics
    for name in dataset.data_vars:
        dataset[name].attrs["semantics"] = semantics


def _expand(indices: np.ndarray, ndim: int) -> np.ndarray:
    return indices.reshape(indices.shape + (1,) * (ndim - 2))
