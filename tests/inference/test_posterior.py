"""ArviZ export of a filter run and atomic NetCDF storage."""

import contextlib
import dataclasses
import logging
import math
import warnings

import arviz as az
import numpy as np
import pytest
import scipy.special
import torch
import xarray as xr

from probrul.errors import ConfigError, DataError
from probrul.inference.smc import run_filter
from probrul.models.damage import DamageStateModel
from probrul.inference.posterior import (
    SEMANTICS,
    describe_flags,
    flagged_snapshots,
    load_netcdf,
    save_netcdf,
    to_inference_data,
)

N, TIMES = 40, np.arange(0.0, 60.0, 10.0)
SUMMARIES = ["width_um", "depth_um"]


@pytest.fixture(scope="module")
def model():
    return DamageStateModel()


@pytest.fixture(scope="module")
def result(model):
    observed = model.sample_trajectory(TIMES, seed=5)["width_um"]

    def log_likelihood(state, y, t):  # also "predicts" the summaries of each particle
        ll = torch.distributions.Normal(state["width_um"], 60.0).log_prob(torch.tensor(y))
        return ll, torch.stack([state["width_um"], state["depth_um"]], dim=-1)

    return run_filter(model, list(observed), TIMES, log_likelihood, num_particles=N, seed=2,
                      ess_threshold=0.6)


@pytest.fixture(scope="module")
def idata(model, result):
    """Width and depth stand in for signal summaries: observed (T, S), predicted (T, N, S)."""
    truth = model.sample_trajectory(TIMES, seed=5)
    observed = np.stack([truth["width_um"], truth["depth_um"]], axis=-1)
    return to_inference_data(result, observed=observed, summary_names=SUMMARIES,
                             dims=model.dims, coords=model.coords)


def test_layout(idata, result):
    assert set(idata.groups()) == {"posterior", "posterior_predictive", "log_likelihood",
                                   "sample_stats", "observed_data", "lineage"}
    post = idata.posterior
    assert set(post.data_vars) == {"width_um", "depth_um", "stage", "width_rate", "depth_rate"}
    assert post["width_um"].dims == ("chain", "draw", "time_min")
    assert post["width_rate"].dims == ("chain", "draw", "time_min", "rate_stage")
    assert list(post["rate_stage"].values) == ["crack", "spall"]
    np.testing.assert_array_equal(post["time_min"], TIMES)
    assert post.sizes["chain"] == 1 and post.sizes["draw"] == N
    assert idata.observed_data["summaries"].dims == ("time_min", "summary")
    assert idata.posterior_predictive["summaries"].dims == ("chain", "draw", "time_min", "summary")
    assert idata.log_likelihood["summaries"].dims == ("chain", "draw", "time_min")
    stats = idata.sample_stats
    np.testing.assert_array_equal(stats["ess"].isel(chain=0, draw=0), result.ess)
    np.testing.assert_array_equal(stats["log_marginal_likelihood"].isel(chain=0, draw=3),
                                  result.log_evidence_increments)
    np.testing.assert_array_equal(stats["resampled"].isel(chain=0, draw=0), result.resampled)
    # the particle diagnostics: every floating-point state by default, no bounds given
    assert list(stats["site"].values) == ["width_um", "depth_um", "width_rate", "depth_rate"]
    assert stats["distinct"].dims == stats["bound_fraction"].dims == ("chain", "draw", "time_min", "site")
    for name in ("distinct_ancestors", "collapsed", "at_bound"):
        assert stats[name].dims == ("chain", "draw", "time_min")
    distinct_ancestors = stats["distinct_ancestors"].values[0, 0]
    np.testing.assert_array_equal(distinct_ancestors[~result.resampled], N)
    assert (distinct_ancestors[result.resampled] < N).all()
    np.testing.assert_array_equal(stats["bound_fraction"], 0.0)
    assert idata.attrs["collapse_max"] == 4 and idata.attrs["bound_threshold"] == 0.5
    assert idata.attrs["log_evidence"] == pytest.approx(result.log_evidence)
    assert idata.attrs["num_particles"] == N and idata.attrs["seed"] == 2
    assert set(idata.lineage.data_vars) == set(post.data_vars)
    for name in post.data_vars:
        assert idata.lineage[name].dims == post[name].dims


def test_every_group_and_variable_says_what_a_draw_is(idata):
    for group in idata.groups():
        assert idata[group].attrs["semantics"] == SEMANTICS[group]
        for name in idata[group].data_vars:
            assert idata[group][name].attrs["semantics"] == SEMANTICS[group]
    assert "draw i at t and t+1 are unrelated particles" in SEMANTICS["posterior"]
    assert "draw i is one trajectory, smoothed (uses data after t)" in SEMANTICS["lineage"]


def test_lineage_draws_are_trajectories(idata):
    """The model's rates are fixed and differ between particles, so a lineage that stepped to
    a wrong parent would change its rate; along a lineage the width only grows (eq. 14). The
    filtering draws are not trajectories."""
    lineage, post = idata.lineage, idata.posterior
    rates = lineage["width_rate"].values[0]  # (N, T, 2)
    np.testing.assert_array_equal(rates, np.broadcast_to(rates[:, -1:], rates.shape))
    assert (np.diff(lineage["width_um"].values[0], axis=1) >= 0).all()
    assert (np.diff(post["width_rate"].values[0], axis=1) != 0).any()
    xr.testing.assert_equal(lineage.isel(time_min=-1), post.isel(time_min=-1))


def test_log_likelihood_is_one_step_ahead(idata, result):
    """Its log-mean-exp over draws is the evidence increment, at steps that resampled and at
    steps that did not; the one-liners of the module docstring give the log evidence."""
    assert result.resampled.any() and not result.resampled.all()
    ll = idata.log_likelihood["summaries"]
    per_step = scipy.special.logsumexp(ll, axis=(0, 1)) - math.log(N)
    np.testing.assert_allclose(per_step, result.log_evidence_increments, rtol=1e-12, atol=1e-12)
    per_step_xr = ll.reduce(scipy.special.logsumexp, dim=("chain", "draw")) - np.log(ll.sizes["draw"])
    total = per_step_xr.sum()
    assert float(total) == pytest.approx(idata.attrs["log_evidence"], rel=1e-12)
    # not the in-sample values of the resampled particles any more
    assert not np.allclose(ll.values[0].T, result.log_likelihood)


def test_arviz_reads_the_lineage_group_without_warnings(idata):
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        # arviz 0.23 itself calls a matplotlib 3.11 API that is deprecated, whatever the data
        warnings.filterwarnings("ignore", category=matplotlib.MatplotlibDeprecationWarning)
        table = az.summary(idata, group="lineage", var_names=["width_um"], kind="stats")
        axes = az.plot_trace(idata.lineage, var_names=["width_um"], coords={"time_min": [50.0]})
        az.plot_trace(idata, var_names=["width_um"], coords={"time_min": [50.0]})
    plt.close("all")
    assert len(table) == len(TIMES) and axes.shape == (1, 2)


def test_draws_are_equally_weighted_particles(idata, result):
    assert result.resampled.any() and not result.resampled.all()  # both cases are exercised
    draws = idata.posterior["width_um"].values[0]  # (N, T)
    for t in range(len(TIMES)):
        if result.resampled[t]:
            np.testing.assert_array_equal(draws[:, t], result.particles["width_um"][t])
        else:  # a systematic resample of the weighted particles
            assert set(draws[:, t]) <= set(result.particles["width_um"][t])
            sd = result.particles["width_um"][t].std()
            assert abs(draws[:, t].mean() - result.weighted_mean("width_um")[t]) < 0.5 * sd
    # predictions (here: the particle's own width) travel with their particle
    np.testing.assert_array_equal(
        idata.posterior_predictive["summaries"].sel(summary="width_um").values[0], draws
    )


@pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")  # constant stage
def test_az_summary_works(idata):
    table = az.summary(idata)
    assert "width_um[0.0]" in table.index and "width_rate[50.0, spall]" in table.index
    expected = float(idata.posterior["width_um"].sel(time_min=10.0).mean())
    assert table.loc["width_um[10.0]", "mean"] == pytest.approx(expected, abs=1e-3)


def test_netcdf_round_trip(idata, tmp_path):
    path = save_netcdf(idata, tmp_path / "calibration.nc")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.nc"]
    loaded = load_netcdf(path)
    assert set(loaded.groups()) == set(idata.groups())
    for group in idata.groups():
        xr.testing.assert_identical(loaded[group], idata[group])
    assert loaded.attrs.keys() == idata.attrs.keys()
    for key, value in idata.attrs.items():  # the flagged times are arrays, empty here
        np.testing.assert_array_equal(loaded.attrs[key], value)
    assert loaded.attrs["collapsed_min"].dtype == np.float64
    assert loaded.lineage["width_um"].attrs["semantics"] == SEMANTICS["lineage"]
    assert loaded.log_likelihood.attrs["semantics"] == SEMANTICS["log_likelihood"]


def test_failed_write_leaves_old_file_and_no_temp_file(idata, tmp_path, monkeypatch):
    path = save_netcdf(idata, tmp_path / "calibration.nc")
    before = path.read_bytes()

    def crash(self, filename, **kwargs):
        with open(filename, "wb") as f:
            f.write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(az.InferenceData, "to_netcdf", crash)
    with pytest.raises(OSError, match="disk full"):
        save_netcdf(idata, path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["calibration.nc"]
    assert path.read_bytes() == before


def test_load_missing_file_raises(tmp_path):
    with pytest.raises(DataError, match="no InferenceData file"):
        load_netcdf(tmp_path / "missing.nc")


def test_without_summaries(result):
    idata = to_inference_data(dataclasses.replace(result, predicted=None))
    assert set(idata.groups()) == {"posterior", "log_likelihood", "sample_stats", "lineage"}
    # unnamed trailing axes get ArviZ's names, numbered after time_min
    assert idata.posterior["width_rate"].dims == ("chain", "draw", "time_min", "width_rate_dim_1")


@pytest.mark.parametrize(
    "kwargs, match",
    [({"observed": np.zeros((3, 2))}, r"'observed' must have shape \(T=6, S\), had \(3, 2\)"),
     ({"predicted": np.zeros((6, 3, 2))}, r"'predicted' must have shape \(T=6, N=40, S\)"),
     ({"observed": np.zeros((6, 2)), "predicted": np.zeros((6, 40, 3))}, r"'observed' has 2 summaries but 'predicted' has 3"),
     ({"observed": np.zeros((6, 2)), "summary_names": ["a"]}, r"got 1 summary_names for 2"),
     ({"variable": "ess"}, r"clashes"),
     ({"coords": {"time_min": [1]}}, r"set from the result")],
    ids=["observed", "predicted", "mismatch", "names", "clash", "coords"],
)
def test_bad_arguments_raise(result, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        to_inference_data(result, **kwargs)


def test_flags_name_the_collapsed_and_bounded_snapshots(model, result):
    """A bound that the last snapshots' widths reach, a collapse at one snapshot: the flags, the
    attributes and their wording agree."""
    cap = float(np.quantile(result.particles["width_um"][-2], 0.2))
    collapsed = dataclasses.replace(result, particles={**result.particles})
    collapsed.particles["depth_um"] = result.particles["depth_um"].copy()
    collapsed.particles["depth_um"][2] = 7.0
    idata = to_inference_data(collapsed, bounds={"width_um": (0.0, cap)}, diagnosed_sites=["width_um", "depth_um"])
    stats = idata.sample_stats
    fraction = stats["bound_fraction"].sel(site="width_um").values[0, 0]
    expected = (np.where(result.particles["width_um"] >= cap, result.weights, 0.0)).sum(axis=1)
    np.testing.assert_allclose(fraction, expected, rtol=1e-12)
    at_bound = TIMES[fraction >= 0.5]
    assert at_bound.size and 50.0 in at_bound  # the last snapshots are mostly beyond the bound
    np.testing.assert_array_equal(idata.attrs["at_bound_min"], at_bound)
    np.testing.assert_array_equal(idata.attrs["collapsed_min"], [20.0])
    flags = flagged_snapshots(idata)
    np.testing.assert_array_equal(flags["collapsed"], [20.0])
    np.testing.assert_array_equal(flags["at_bound"], at_bound)
    assert describe_flags(idata).startswith("collapsed 20 min (1 of 6 snapshots); at a bound ")
    assert describe_flags(to_inference_data(result)) == "none"


# ----------------------------------------------------------------- ArviZ on a calibration netCDF
# One test per call that probrul.inference.posterior's docstring documents, on a file written by
# the real calibration code: no warning (but arviz 0.23's own MatplotlibDeprecationWarning under
# matplotlib 3.11) and no arviz log record at WARNING.


@pytest.fixture(scope="module")
def calibration_nc(tmp_path_factory):
    from probrul.inference.calibrate import CalibrationConfig, calibrate, calibration_inference_data
    from probrul.pipeline.simulate import simulate_life

    life = simulate_life(minutes=12, cadence_s=60, seed=3,
                         fixed={"initial_width_um": 120.0, "initial_depth_um": 5.0,
                                "width_rate": [40.0, 60.0], "depth_rate": [10.0, 30.0]})
    cal = calibrate(life, CalibrationConfig(particles=8, ensemble=1, max_snapshots=12), progress=False)
    path = save_netcdf(calibration_inference_data(cal), tmp_path_factory.mktemp("cal") / "cal.nc")
    return load_netcdf(path)


@contextlib.contextmanager
def arviz_log():
    """The messages arviz logs at WARNING or above inside the block. arviz logs through its own
    logger object, outside logging's tree (caplog does not see it), that drops repeats of a
    message for the life of the process: its memory of them is cleared here, then restored."""
    log = az._log
    records = []
    handler = logging.Handler(logging.WARNING)
    handler.emit = lambda record: records.append(record.getMessage())
    seen = list(log.cache)
    log.cache.clear()
    log.addHandler(handler)
    try:
        yield records
    finally:
        log.removeHandler(handler)
        log.cache[:] = seen


@pytest.fixture
def strict():
    """Every warning an error, arviz's log watched, matplotlib off screen."""
    matplotlib = pytest.importorskip("matplotlib")
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with warnings.catch_warnings(), arviz_log() as logged:
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", category=matplotlib.MatplotlibDeprecationWarning)
        yield
    plt.close("all")
    assert logged == []


def test_calibration_netcdf_layout(calibration_nc):
    idata = calibration_nc
    assert list(idata.observed_data.data_vars) == ["summaries"]
    assert set(idata.constant_data.data_vars) == {"snapshot_index", "summary_sd"}
    assert idata.constant_data.attrs["semantics"] == SEMANTICS["constant_data"]
    # the filter's jittered sites are diagnosed, against the damage caps
    assert list(idata.sample_stats["site"].values) == ["width_um", "depth_um", "width_rate", "depth_rate"]
    assert idata.attrs["collapsed_min"].dtype == np.float64


def test_az_summary_kind_stats(calibration_nc, strict):
    table = az.summary(calibration_nc, kind="stats")
    assert "width_um[11.0]" in table.index and "width_rate[0.0, spall]" in table.index
    assert list(table.columns) == ["mean", "sd", "hdi_3%", "hdi_97%"]


def test_az_summary_default_kind_needs_chains(calibration_nc):
    """Why the documented call is kind="stats": r_hat needs two chains, which a filter has not
    (and the check of the others would miss an arviz log record)."""
    with arviz_log() as logged, warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        table = az.summary(calibration_nc, var_names=["width_um"])
    assert any("Shape validation failed" in m for m in logged) and table["r_hat"].isna().all()


def test_az_plot_posterior(calibration_nc, strict):
    axes = az.plot_posterior(calibration_nc, var_names=["width_um", "width_rate"], coords={"time_min": [11.0]})
    assert axes.size == 3  # width, and the rate of each stage


def test_az_plot_ppc(calibration_nc, strict):
    ax = az.plot_ppc(calibration_nc)
    assert ax is not None
    az.plot_ppc(calibration_nc, coords={"summary": ["log_rms_v"]})


def test_az_plot_trace(calibration_nc, strict):
    axes = az.plot_trace(calibration_nc)
    assert axes.shape == (len(calibration_nc.posterior.data_vars), 2)
