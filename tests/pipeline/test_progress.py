"""Progress and expectations (issue 17): bars on stderr that change no number, stdout that stays
clean JSON, and the up-front statement of the calibrations a fit must run."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import h5py
import numpy as np
import pytest

import probrul.pipeline.fit as fit
import probrul.pipeline.simulate as simulate
from probrul.bearings import get_bearing
from probrul.cli import main
from probrul.config import BearingRef, CalibrationConfig
from probrul.data.record import BearingRecord, write_npz
from probrul.errors import OutputError
from probrul.features.inputs import snapshot_inputs

LIFE = dict(minutes=40, cadence_s=60, defect="outer", seed=3,
            fixed={"initial_width_um": 50.0, "initial_depth_um": 5.0, "width_rate": [2.0, 6.0],
                   "depth_rate": [1.0, 4.0]})


def test_a_life_in_batches_is_the_life_in_one_batch(monkeypatch):
    batched = simulate.simulate_life(**LIFE, progress=True)
    monkeypatch.setattr(simulate, "LIFE_BATCH", 10_000)
    whole = simulate.simulate_life(**LIFE, progress=False)
    np.testing.assert_array_equal(batched.h, whole.h)
    np.testing.assert_array_equal(batched.v, whole.v)


def test_inputs_in_chunks_are_the_inputs_in_one_call():
    x = np.random.default_rng(0).standard_normal((fit.INPUT_CHUNK + 7, 2560))
    f, v = fit._snapshot_inputs(x, 25600.0, 16, "test", progress=True)
    f1, v1 = snapshot_inputs(x, 25600.0, image_size=16)
    np.testing.assert_array_equal(f, f1)
    np.testing.assert_array_equal(v, v1)


def _task(record, name="T"):
    calibration = CalibrationConfig(particles=10, ensemble=2)
    return SimpleNamespace(name=name, calibration=calibration, calibration_of=lambda ref: calibration, priors=None,
                           load_record=lambda path: record)


def _life(path: Path, updates: int = 30):
    return SimpleNamespace(ref=BearingRef("pronostia", "Bearing1_1"), path=path, calibration_updates=updates)


def _record(n: int = 12) -> BearingRecord:
    h = np.random.default_rng(1).standard_normal((n, 2560)).astype(np.float32)
    return BearingRecord("PRONOSTIA", "Bearing1_1", 1800.0, 4000.0, 25600.0, 10.0 * np.arange(n), h, h,
                         get_bearing("femto"), {})


def test_fit_states_the_calibrations_it_must_run_with_an_estimate(tmp_path, capsys):
    rec = _record()
    path = write_npz(rec, tmp_path / "Bearing1_1.npz")
    missing = fit.announce_calibrations([_life(path)], _task(rec), tmp_path / "cache")
    assert missing == ["pronostia:Bearing1_1"]
    err = capsys.readouterr().err
    assert "1 calibration(s) not cached" in err and "30 updates" in err and "an estimate" in err
    assert "measured now" in err and "10 particles x 2 ensemble" in err
    assert not (tmp_path / "cache").exists()  # checked, not made


def test_the_estimate_uses_a_cached_calibrations_speed(tmp_path, capsys):
    rec = _record()
    path = write_npz(rec, tmp_path / "Bearing1_1.npz")
    cached = tmp_path / "cache" / "calibration" / "other-0123.nc"
    cached.parent.mkdir(parents=True)
    with h5py.File(cached, "w") as f:
        g = f.create_group("posterior")
        g.attrs.update(seconds_per_update=2.0, config_particles=100, config_ensemble=5)
    fit.announce_calibrations([_life(path, updates=600)], _task(rec), tmp_path / "cache")
    err = capsys.readouterr().err
    # 600 updates x 10 particles x 2 ensemble x (2 s / 500 simulations) = 48 s
    assert "about 48 s in all" in err and "other-0123.nc" in err


def test_nothing_to_run_says_nothing(tmp_path, capsys, monkeypatch):
    rec = _record()
    path = write_npz(rec, tmp_path / "Bearing1_1.npz")
    task = _task(rec)
    key = fit.calibration_key(task.calibration, None, path, record=rec)  # the key cached_calibration reads
    cached = fit.calibration_path(tmp_path / "cache", "pronostia-Bearing1_1", key)
    cached.parent.mkdir(parents=True)
    cached.touch()
    assert fit.announce_calibrations([_life(path)], task, tmp_path / "cache") == []
    assert capsys.readouterr().err == ""


def test_an_unwritable_cache_fails_before_calibrating(tmp_path):
    rec = _record()
    path = write_npz(rec, tmp_path / "Bearing1_1.npz")
    (tmp_path / "cache").write_text("a file, not a folder")
    with pytest.raises(OutputError, match=r"\$PROBRUL_CACHE"):
        fit.announce_calibrations([_life(path)], _task(rec), tmp_path / "cache", progress=False)


@pytest.mark.slow
def test_json_keeps_stdout_clean_and_progress_on_stderr(tmp_path, capsys):
    life = write_npz(simulate.simulate_life(**LIFE, progress=False), tmp_path / "life.npz")
    assert main(["calibrate", str(life), "--particles", "8", "--ensemble", "2", "--max-snapshots", "14",
                 "--out", str(tmp_path / "life.nc"), "--json"]) == 0
    captured = capsys.readouterr()
    assert json.loads(captured.out)["snapshots"] == 14
    assert "calibrate" in captured.err  # the bar, also with --json
