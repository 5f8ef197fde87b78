"""Calibration end to end: a simulated life with known damage is tracked inside its 90% band."""

import arviz as az
import numpy as np
import pytest

from probrul.cli import main
from probrul.data.readers import load_bearing
from probrul.errors import CalibrationError, ConfigError, DataError
from probrul.inference import calibrate as calibrate_module
from probrul.inference.calibrate import CalibrationConfig, calibrate, select_snapshots
from probrul.pipeline.simulate import simulate_life

FAST = dict(particles=100, ensemble=2)


@pytest.fixture(scope="module")
def life():
    """30 min of a crack that turns into a spall after about 10 min."""
    return simulate_life(
        minutes=30,
        cadence_s=60,
        fixed={"initial_width_um": 120.0, "initial_depth_um": 5.0, "width_rate": [40.0, 60.0], "depth_rate": [10.0, 30.0]},
        seed=3,
    )


@pytest.fixture(scope="module")
def tracked(life):
    return calibrate(life, CalibrationConfig(**FAST), progress=False)


def _inside(truth, samples, level=0.9):
    lo, hi = np.quantile(samples, [(1 - level) / 2, (1 + level) / 2], axis=1)
    return (truth >= lo) & (truth <= hi)


@pytest.mark.slow
@pytest.mark.parametrize(
    "site,coverage",
    # Depth is barely identified while the defect is a crack: the ball never reaches the bottom,
    # so the signal depends on the width alone (eqs. 11-12) and depth only on the stage bound.
    [("width_um", 0.8), ("depth_um", 0.5)],
)
def test_truth_inside_the_90_percent_band(life, tracked, site, coverage):
    truth = np.asarray(life.meta["truth"][site])
    assert np.asarray(life.meta["truth"]["spall"]).any()
    inside = _inside(truth, tracked.result.particles[site])
    assert inside.mean() >= coverage


@pytest.mark.slow
def test_calibrated_simulation_follows_the_measured_rms(tracked):
    measured = tracked.observed[:, 1]
    simulated = tracked.result.predicted[:, :, 1].mean(axis=1)
    assert np.corrcoef(measured, simulated)[0, 1] > 0.95


@pytest.mark.slow
def test_plain_sir_covers_the_truth_less_often(life):
    """Without the Liu-West kernel, rate walk and jumps (bare eq. 14 SIR) the cloud collapses
    onto a few ancestors and the width band misses the truth more often. One seed can go
    either way (seed 2 does), so: over 4 seeds, lower on average by a margin, and in most.
    Measured with 50 particles: coverage 0.90, 0.90, 0.84, 0.94 with the kernel, 0.23, 0.39,
    0.87, 0.35 without."""
    truth = np.asarray(life.meta["truth"]["width_um"])
    coverage = {"kernel": [], "plain": []}
    for seed in range(4):
        for name, extra in (("kernel", {}), ("plain", dict(shrinkage=1.0, rate_walk=0.0, jump_rate=0.0))):
            run = calibrate(life, CalibrationConfig(particles=50, ensemble=1, seed=seed, **extra), progress=False)
            coverage[name].append(_inside(truth, run.result.particles["width_um"]).mean())
    kernel, plain = np.array(coverage["kernel"]), np.array(coverage["plain"])
    assert plain.mean() < kernel.mean() - 0.15, coverage
    assert (plain < kernel).sum() >= 3, coverage


def test_same_seed_same_numbers(life):
    cfg = CalibrationConfig(particles=8, ensemble=1, max_snapshots=12)
    a = calibrate(life, cfg, progress=False)
    b = calibrate(life, cfg, progress=False)
    np.testing.assert_array_equal(a.result.particles["width_um"], b.result.particles["width_um"])
    np.testing.assert_array_equal(a.result.predicted, b.result.predicted)


def test_calibration_of_a_truncated_record_is_the_prefix_of_the_whole(life):
    """The filter is causal: calibrating the first 12 snapshots gives, at those snapshots, the
    numbers of the whole-record calibration (what the PHM 2012 protocol relies on)."""
    cfg = CalibrationConfig(particles=8, ensemble=1)
    whole = calibrate(life, cfg, progress=False)
    head = calibrate(life.head(12), cfg, progress=False)
    for site in ("width_um", "depth_um", "width_rate"):
        np.testing.assert_array_equal(head.result.particles[site], whole.result.particles[site][:12])
    np.testing.assert_array_equal(head.result.log_weights, whole.result.log_weights[:12])


def test_interrupted_run_resumes(life, tmp_path, monkeypatch):
    cfg = CalibrationConfig(particles=8, ensemble=1, max_snapshots=14)
    whole = calibrate(life, cfg, progress=False)
    original = calibrate_module.SimulatorLikelihood.__call__

    def dies_at_12(self, state, observed, t):
        if t == 12:
            raise KeyboardInterrupt
        return original(self, state, observed, t)

    ckpt = tmp_path / "run.ckpt"
    monkeypatch.setattr(calibrate_module.SimulatorLikelihood, "__call__", dies_at_12)
    with pytest.raises(KeyboardInterrupt):
        calibrate(life, cfg, checkpoint_path=ckpt, progress=False)
    monkeypatch.setattr(calibrate_module.SimulatorLikelihood, "__call__", original)
    resumed = calibrate(life, cfg, checkpoint_path=ckpt, progress=False)
    np.testing.assert_array_equal(resumed.result.particles["depth_um"], whole.result.particles["depth_um"])
    np.testing.assert_array_equal(resumed.result.ess, whole.result.ess)


def test_cadence_selection(life):
    assert select_snapshots(life, 60.0).tolist() == list(range(31))
    assert select_snapshots(life, 180.0).tolist() == list(range(0, 31, 3))
    assert len(select_snapshots(life, 60.0, max_snapshots=5)) == 5


def test_collapse_is_reported_with_the_snapshot(life, monkeypatch):
    sharp = calibrate_module.student_t_log_likelihood
    calls = []

    def impossible_at_snapshot_11(sim, observed, noise, **kwargs):
        calls.append(1)  # one call per snapshot, in order
        ll = sharp(sim, observed, noise, **kwargs)
        return ll - np.inf if len(calls) == 12 else ll

    monkeypatch.setattr(calibrate_module, "student_t_log_likelihood", impossible_at_snapshot_11)
    with pytest.raises(CalibrationError, match=r"snapshot 11 \(t = 11 min\)"):
        calibrate(life, CalibrationConfig(particles=4, ensemble=1, max_snapshots=14), progress=False)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(particles=1), "particles"),
        (dict(likelihood="mse"), "likelihood"),
        (dict(location="cage"), "location"),
        (dict(summary_set="all"), "summary set"),
        (dict(cadence_s=0), "cadence"),
        (dict(size_log_sd_floor=-0.1), "size_log_sd_floor must be a number >= 0"),
        (dict(min_log_sd=float("nan")), "min_log_sd must be a number >= 0"),
        (dict(model="slip", held_sites=("slip",)), r"held_sites \['slip'\] are not sites of model 'slip': choose among \['slip_ratio'\]"),
    ],
    ids=["particles", "likelihood", "location", "summaries", "cadence", "size-floor", "floor", "held"],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        CalibrationConfig(**kwargs)


def test_too_few_snapshots(life):
    with pytest.raises(DataError, match="noise baseline"):
        calibrate(life, CalibrationConfig(cadence_s=600), progress=False)


def test_cli_writes_netcdf_that_arviz_reads(tmp_path, life, capsys):
    from probrul.data.record import write_npz

    data = write_npz(life, tmp_path / "life.npz")
    out = tmp_path / "cal.nc"
    argv = ["calibrate", str(data), "--particles", "8", "--ensemble", "1", "--max-snapshots", "12", "--out", str(out), "--json"]
    assert main(argv) == 0
    assert '"snapshots": 12' in capsys.readouterr().out
    idata = az.from_netcdf(out)
    assert {"posterior", "posterior_predictive", "observed_data", "sample_stats"} <= set(idata.groups())
    assert idata.posterior["width_um"].dims == ("chain", "draw", "time_min")
    assert len(az.summary(idata, var_names=["depth_um"])) == 12
    assert not (tmp_path / "cal.nc.ckpt").exists()
    assert main([*argv[:-1], "--likelihood", "correlation"]) == 0
    assert load_bearing(data).n_snapshots == 31


def test_cli_missing_data_exits_2(tmp_path, capsys):
    assert main(["calibrate", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "x.nc")]) == 2
    assert "nope.npz" in capsys.readouterr().err
    assert not (tmp_path / "x.nc").exists()


def test_python_and_toml_priors_calibrate_to_the_same_numbers(life):
    """Issue 17: dist.LogNormal(3.0, 0.5) (float32) and its TOML table (float64) gave width-rate
    means of [32.8, 23.3] against [18.1, 24.1]. Every prior is now float64 (probrul.models.priors)."""
    import pyro.distributions as dist

    cfg = CalibrationConfig(particles=8, ensemble=1, max_snapshots=12)
    python = calibrate(life, cfg, priors={"width_rate": dist.LogNormal(3.0, 0.5),
                                          "initial_depth_um": dist.Uniform(1.3, 13.0)}, progress=False)
    toml = calibrate(life, cfg, priors={"width_rate": {"dist": "LogNormal", "loc": 3.0, "scale": 0.5},
                                        "initial_depth_um": {"dist": "Uniform", "low": 1.3, "high": 13.0}},
                     progress=False)
    np.testing.assert_allclose(python.result.log_evidence, toml.result.log_evidence, rtol=1e-12)
    for site in ("width_um", "depth_um", "width_rate", "depth_rate"):
        assert python.result.particles[site].dtype == np.float64
        np.testing.assert_allclose(python.result.weighted_mean(site), toml.result.weighted_mean(site), rtol=1e-12)


def test_flags_reach_the_netcdf_the_row_and_the_report(life, tmp_path, monkeypatch):
    """Issue 17's Bearing1_3: every particle at the width cap, and a likelihood that no longer
    tells them apart (here: flat, and a 1 um cap). The ESS says N; the flags say what happened."""
    from probrul.pipeline.calibrate import calibration_report, run_calibration

    monkeypatch.setattr(calibrate_module, "damage_caps_um", lambda geometry, location="outer": (1.0, 1750.0))
    monkeypatch.setattr(calibrate_module, "student_t_log_likelihood", lambda sims, *a, **k: np.zeros(len(sims)))
    cfg = CalibrationConfig(particles=8, ensemble=1, max_snapshots=12)
    run = run_calibration(life, cfg, tmp_path / "capped.nc", progress=False)
    stats = run.idata.sample_stats
    np.testing.assert_allclose(stats["ess"].values[0, 0], 8.0)
    np.testing.assert_array_equal(stats["distinct"].sel(site="width_um").values[0, 0], [8] + [1] * 11)
    np.testing.assert_array_equal(stats["distinct"].sel(site="depth_um").values[0, 0], 8)
    np.testing.assert_array_equal(run.idata.attrs["collapsed_min"], np.arange(1.0, 12.0))
    np.testing.assert_array_equal(run.idata.attrs["at_bound_min"], np.arange(0.0, 12.0))  # the prior starts above 1 um
    flags = "collapsed 1-11 min (11 of 12 snapshots); at a bound 0-11 min (12 of 12 snapshots)"
    assert run.row()["flags"] == flags
    data = tmp_path / "life.npz"
    from probrul.data.record import write_npz

    write_npz(life, data)
    fits = calibration_report([run.path], data, tmp_path / "report.md", command="probrul calibration-report")
    np.testing.assert_array_equal(fits[0].collapsed_min, np.arange(1.0, 12.0))
    text = (tmp_path / "report.md").read_text()
    assert f"flagged snapshots: {flags}" in text
    assert "| 11 | 12 |" in text  # the table's collapsed and at-bound counts
