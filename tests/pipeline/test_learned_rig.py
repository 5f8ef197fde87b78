"""Calibration and diagnosis on a learned rig, as a user runs them: the rig goes into the
netCDF, the CLI takes --rig, diagnose lists its forward-selection steps, and a record with no
healthy start stops with one line."""

import json

import arviz as az
import numpy as np
import pytest

from probrul.cli import main
from probrul.inference.calibrate import calibrate, calibration_inference_data
from probrul.inference.criticism import CriticismConfig, criticism_calibration
from probrul.models.rig import LearnedRig
from probrul.pipeline.diagnose import diagnose
from probrul.data.record import write_npz
from probrul.pipeline.simulate import simulate_life

LIFE = dict(minutes=16, cadence_s=60, n_samples=1280, seed=3, progress=False,
            fixed={"initial_width_um": 40.0, "initial_depth_um": 5.0, "width_rate": [0.4, 2.0], "depth_rate": [0.3, 1.5]})


@pytest.fixture(scope="module")
def life():
    return simulate_life(**LIFE)


def test_learned_rig_calibration_stores_the_rig(life, tmp_path):
    cfg = criticism_calibration(particles=8, ensemble=2, max_snapshots=14)
    cal = calibrate(life, cfg, progress=False)
    rig = cal.extra["rig"]
    assert rig.path.healthy.size == cfg.baseline_snapshots  # every raw snapshot of the baseline
    assert "channel_gain_h" in cal.result.particles
    path = tmp_path / "cal.nc"
    calibration_inference_data(cal).to_netcdf(path)
    back = LearnedRig.from_dataset(az.from_netcdf(path).rig)
    assert back.summary() == rig.path.summary()
    # a healthy snapshot of the background enters every simulation: the simulated RMS at the
    # first step is at least the measured healthy RMS
    assert np.all(cal.extra["recorded"][0, ..., 1] > np.log(rig.path.rms_g[1]) - 0.3)


def test_learned_rig_calibration_is_the_same_on_one_thread_as_on_two(life):
    """A LOBO's calibrations run on one-thread workers, ``probrul predict``'s in the user's
    process: the same seed must give the same posterior to the last bit, or a cached and a
    recomputed calibration would tell two stories (resampling turns any rounding difference
    into other paths)."""
    import numba
    import torch

    if numba.config.NUMBA_NUM_THREADS < 2:
        pytest.skip("numba is limited to one thread here")
    cfg = criticism_calibration(particles=8, ensemble=2, max_snapshots=14, seed=11)
    before = numba.get_num_threads(), torch.get_num_threads()
    runs = []
    try:
        for threads in (1, 2):
            numba.set_num_threads(threads)
            torch.set_num_threads(threads)
            runs.append(calibrate(life, cfg, progress=False).result)
    finally:
        numba.set_num_threads(before[0])
        torch.set_num_threads(before[1])
    one, two = runs
    assert one.particles.keys() == two.particles.keys()
    for site in one.particles:
        assert np.array_equal(np.asarray(one.particles[site]), np.asarray(two.particles[site])), site
    assert np.array_equal(np.asarray(one.log_weights), np.asarray(two.log_weights))


def test_diagnose_json_lists_forward_steps(life):
    cfg = CriticismConfig(calibration=criticism_calibration(particles=8, ensemble=2, max_snapshots=14),
                          extensions=("slip", "inner_race"), replicates=200, max_steps=2)
    d = diagnose(life, cfg, progress=False)
    out = d.to_json()
    assert out["rig"] == "learned"
    first = [s for s in out["steps"] if s["round"] == 1]
    assert [s["extension"] for s in first] == ["slip", "inner_race"]
    assert all({"delta_elpd", "se", "checks_fixed"} <= set(s["gain"]) for s in out["steps"])
    assert out["cause"] in ("none", "slip", "inner_race", "unexplained")
    assert (out["cause"] in ("slip", "inner_race")) == bool(d.kept)
    json.dumps(out)


def test_restarts_keep_the_island_of_the_largest_evidence(life):
    """Independent filters per model (``restarts``): the fit is the one whose evidence is the
    largest of the seeds' own single fits, its checks and pointwise increments included."""
    from dataclasses import replace

    from probrul.inference.criticism import fit_model

    one = CriticismConfig(calibration=criticism_calibration(particles=8, ensemble=2, max_snapshots=14, seed=5),
                          extensions=(), replicates=200, line_replicates=0)
    singles = [fit_model(life, "base", replace(one, calibration=replace(one.calibration, seed=s))) for s in (5, 6, 7)]
    pooled = fit_model(life, "base", replace(one, restarts=3))
    best = max(singles, key=lambda f: f.elpd)
    assert len({round(f.elpd, 6) for f in singles}) == 3  # the islands differ
    assert pooled.elpd == pytest.approx(best.elpd)
    np.testing.assert_allclose(pooled.elpd_pointwise, best.elpd_pointwise)
    assert pooled.failing == best.failing
    with pytest.raises(Exception, match="restarts"):
        CriticismConfig(restarts=0)


def test_cli_no_healthy_start_exits_2(tmp_path, capsys):
    rising = simulate_life(**{**LIFE, "fixed": {**LIFE["fixed"], "initial_width_um": 150.0,
                                                 "width_rate": [20.0, 40.0], "depth_rate": [10.0, 20.0]}})
    rising.h[:] = rising.h * np.linspace(1, 5, rising.h.shape[0])[:, None]
    rising.v[:] = rising.v * np.linspace(1, 5, rising.h.shape[0])[:, None]
    npz = write_npz(rising, tmp_path / "rising.npz")
    out = tmp_path / "diag"
    code = main(["diagnose", str(npz), "--out", str(out), "--particles", "6", "--max-snapshots", "12"])
    err = capsys.readouterr().err
    assert code == 2 and "no healthy part" in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_cli_learn_rig_report(tmp_path, capsys, life):
    npz = write_npz(life, tmp_path / "Bearing9_1.npz")
    out = tmp_path / "rig.md"
    assert main(["learn-rig", str(npz), "--out", str(out), "--healthy-min", "8"]) == 0
    text = out.read_text()
    assert "Regenerate: `probrul learn-rig" in text and (tmp_path / "rig" / f"{life.bearing}.png").exists()
    assert json.loads(out.with_suffix(".json").read_text())[life.bearing]["healthy_snapshots"] == 9
    assert main(["learn-rig", str(npz), "--out", str(tmp_path / "x.md"), "--healthy-min", "0.5"]) == 2
    assert "too few to learn the rig" in capsys.readouterr().err
