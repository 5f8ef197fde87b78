"""`probrul predict` on XJTU-SY's native layout (a folder of per-minute CSVs of 32768 rows per
bearing, under its condition's folder), written here from simulated lives on the XJTU-SY rig, so
that a user with the download runs the same commands. The rig has no absolute failure criterion
(XJTU-SY's is relative), so physics and trend learn theirs from the sources' ends."""

import json

import numpy as np
import pytest

from probrul.config import BearingRef, load_task
from probrul.data.readers import data_info
from probrul.pipeline.predict import predict_bearing
from probrul.pipeline.simulate import simulate_life
from tests.data.test_readers import write_xjtu_snapshot

# name: (minutes, crack width rate um/min per mm); each grows through a spall to its end
LIVES = {"Bearing1_1": (30, 100.0), "Bearing1_2": (36, 70.0), "Bearing1_3": (26, 130.0), "Bearing1_4": (32, 90.0)}
FPT_MIN = {"Bearing1_1": 12, "Bearing1_2": 16, "Bearing1_3": 10, "Bearing1_4": 13}


@pytest.fixture(scope="module")
def xjtu_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("xjtu-data")
    for k, (name, (minutes, rate)) in enumerate(LIVES.items()):
        life = simulate_life(bearing="xjtu", minutes=minutes, cadence_s=60, seed=k, n_samples=32768, noise_g=0.05,
                             progress=False, fixed={"initial_width_um": 100.0, "initial_depth_um": 5.0,
                                                    "width_rate": [rate, 60.0], "depth_rate": [10.0, 30.0]})
        folder = root / "xjtu" / "35Hz12kN" / name
        folder.mkdir(parents=True)
        for minute, (h, v) in enumerate(zip(life.h, life.v), start=1):
            write_xjtu_snapshot(folder / f"{minute}.csv", h, v, fmt="%.5f")
    return root


def _task(tmp_path, root):
    path = tmp_path / "X.toml"
    fixed = ", ".join(f'"{name}" = {minute}' for name, minute in FPT_MIN.items())
    path.write_text(f"""
[task]
name = "X"
dataset = "xjtu"
data = "{root}"
source = ["Bearing1_1", "Bearing1_2", "Bearing1_3"]
test = ["Bearing1_4"]
[fpt]
fixed_min = {{ {fixed} }}
[calibration]
particles = 30
ensemble = 2
""")
    return load_task(path)


@pytest.mark.slow
def test_every_predictor_answers_on_the_native_xjtu_layout(xjtu_root, tmp_path):
    """The four bearings are read in XJTU-SY's layout at its condition; physics, trend, level and
    the stack each give RUL draws at minute 20 of Bearing1_4. Physics fails its paths at the
    sources' simulated end-of-life peaks, not only at the damage caps (the rig has no criterion
    of its own), so its RUL ends within the life of the longest source, not at the horizon."""
    rows = data_info(xjtu_root / "xjtu", check=False)
    assert sorted(r["bearing"] for r in rows) == sorted(LIVES)
    assert {(r["rpm"], r["load_n"]) for r in rows} == {(2100.0, 12000.0)}

    task = _task(tmp_path, xjtu_root)
    cache = tmp_path / "cache"
    kw = dict(at_min=20.0, num_samples=80, cache_dir=cache, progress=False)
    bearing = BearingRef("xjtu", "Bearing1_4")
    physics = predict_bearing(task, bearing, method="physics", **kw)
    assert physics.draws_min.shape == (80,) and np.all(np.isfinite(physics.draws_min))
    assert "failed by the criterion" in physics.note and "from the ends of life of 3 source(s)" in physics.note
    assert np.median(physics.draws_min) < max(m for m, _ in LIVES.values())
    for method in ("trend", "level", "stack"):
        p = predict_bearing(task, bearing, method=method, **kw)
        assert p.method == method and p.fpt_min == FPT_MIN["Bearing1_4"]
        assert np.all(np.isfinite(p.draws_min)) and np.all(p.draws_min >= 0)
    assert "stack weights physics" in p.note


@pytest.mark.slow
def test_cli_predicts_an_xjtu_bearing(xjtu_root, tmp_path, capsys):
    from probrul.cli import main

    task = _task(tmp_path, xjtu_root).path
    out = tmp_path / "o"
    assert main(["predict", "Bearing1_4", "--task", str(task), "--at", "20", "--method", "level", "--out", str(out),
                 "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["bearing"] == "xjtu:Bearing1_4" and row["method"] == "level" and row["rul_min"] >= 0
    assert (out / "rul.png").is_file() and (out / "prediction.json").is_file()
