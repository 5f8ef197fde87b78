"""A rig defined only in TOML: `probrul simulate --bearing rig.toml` puts an outer-race spall's
envelope peak at the BPFO of the rig's own geometry, and every reader gets the rig back."""

import dataclasses
import json

import numpy as np
import pytest

from probrul.bearings import fault_frequencies, geometry_from_catalogue, get_bearing
from probrul.cli import main
from probrul.config import CalibrationConfig
from probrul.data.readers import load_bearing
from probrul.pipeline.calibrate import calibration_key
from probrul.signal import envelope_spectrum, peak_frequency

RIG = """\
[bearing]
name = "SKF 6205 pump"
ball_diameter_mm = 7.94
pitch_diameter_mm = 39.04
n_balls = 9
contact_angle_deg = 0
rpm = 1797
load_n = 2000
"""


def test_toml_rig_outer_race_spall_peaks_at_its_own_bpfo(tmp_path, capsys):
    (tmp_path / "rig.toml").write_text(RIG)
    out = tmp_path / "outer.npz"
    assert main(["simulate", "--bearing", str(tmp_path / "rig.toml"), "--defect", "outer", "--stage", "spall",
                 "--width-mm", "1.0", "--depth-um", "20", "--duration-s", "1.0", "--seed", "0", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "not given, so derived or defaulted" in err and "clearance_um = 30" in err  # the defaults are said
    record = load_bearing(out)
    geometry, _ = geometry_from_catalogue("SKF 6205 pump", ball_diameter_mm=7.94, pitch_diameter_mm=39.04, n_balls=9)
    assert record.geometry == geometry and record.rpm == 1797.0 and record.load_n == 2000.0
    bpfo = fault_frequencies(geometry, 1797.0).bpfo  # 107.36 Hz = 3.585 x shaft
    assert bpfo == pytest.approx(107.36, abs=0.01)
    freqs, spec = envelope_spectrum(record.v[0].astype(float), record.fs_hz, pad_to=2**17)
    assert peak_frequency(freqs, spec, bpfo) == pytest.approx(bpfo, rel=0.01)
    # and it is the strongest line below 3 BPFO, not the catalogued bearings' (femto: 168 Hz at 1797 rpm)
    low = (freqs > 5) & (freqs < 3 * bpfo * 0.98)
    assert freqs[low][np.argmax(spec[low])] == pytest.approx(bpfo, rel=0.01)
    assert abs(fault_frequencies(get_bearing("femto"), 1797.0).bpfo / bpfo - 1) > 0.5

    # data info derives and prints the rig's fault frequencies, from the record's own geometry
    assert main(["data", "info", str(out), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["bpfo_hz"] == pytest.approx(bpfo) and row["bearing"] == "sim_SKF_6205_pump_outer"
    ff = fault_frequencies(geometry, 1797.0)
    assert (row["ftf_hz"], row["bpfi_hz"], row["bsf_hz"]) == pytest.approx((ff.ftf, ff.bpfi, ff.bsf))


def test_data_info_of_another_rig(tmp_path, capsys):
    (tmp_path / "rig.toml").write_text(RIG)
    out = tmp_path / "femto.npz"
    assert main(["simulate", "--duration-s", "0.05", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["data", "info", str(out), "--bearing", str(tmp_path / "rig.toml"), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["rpm"] == 1800.0 and row["bpfo_hz"] == pytest.approx(3.5848 * 30.0, rel=1e-3)  # the 6205 at 1800 rpm
    assert load_bearing(out, geometry=get_bearing("xjtu")).geometry is get_bearing("xjtu")


def test_a_life_of_a_toml_rig_keeps_the_rig(tmp_path, capsys):
    (tmp_path / "rig.toml").write_text(RIG)
    out = tmp_path / "life.npz"
    assert main(["simulate", "--life", "--bearing", str(tmp_path / "rig.toml"), "--minutes", "4", "--cadence-s", "60",
                 "--defect", "outer", "--initial-width-um", "100", "--initial-depth-um", "4", "--seed", "1",
                 "--out", str(out)]) == 0
    record = load_bearing(out)
    assert record.n_snapshots == 5 and record.geometry.n_balls == 9 and record.meta["bearing_type"] == "SKF 6205 pump"


@pytest.mark.parametrize("body,match", [
    (RIG.replace("n_balls = 9", "n_balls = 9\nball_count = 9"), "rig.toml: unknown key 'ball_count' in [bearing]"),
    (RIG.replace("n_balls = 9", "n_balls = 1"), "rig.toml: [bearing] n_balls must be an integer >= 3, was 1"),
    (RIG.replace("rpm = 1797\n", ""), "names no rpm or load_n: give --rpm and --load-n"),
], ids=["unknown-key", "bad-value", "no-rpm"])
def test_simulate_bad_rig_one_line_exit_2(tmp_path, capsys, body, match):
    (tmp_path / "rig.toml").write_text(body)
    assert main(["simulate", "--bearing", str(tmp_path / "rig.toml"), "--out", str(tmp_path / "x.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err and not (tmp_path / "x.npz").exists()


def test_simulate_unknown_bearing_name(tmp_path, capsys):
    assert main(["simulate", "--bearing", "skf6205", "--out", str(tmp_path / "x.npz")]) == 2
    assert "unknown bearing 'skf6205': choose femto, xjtu or a TOML file" in capsys.readouterr().err


def test_the_calibration_cache_key_knows_the_rig(tmp_path):
    out = tmp_path / "sim.npz"
    assert main(["simulate", "--duration-s", "0.05", "--out", str(out)]) == 0
    record = load_bearing(out)
    other = dataclasses.replace(record, geometry=get_bearing("xjtu"))
    cfg = CalibrationConfig()
    assert calibration_key(cfg, {}, out, record=record) != calibration_key(cfg, {}, out, record=other)
    assert calibration_key(cfg, {}, out, record=record) == calibration_key(cfg, {}, out, record=load_bearing(out))


# --------------------------------------------------------------------------- a user's data and rig, downstream

LAYOUT = """\
[data]
fs_hz = 25600
h_column = "ax"
v_column = "ay"
interval_s = 60
""" + RIG + "failure_threshold_g = 6.0\n"


def _user_bearing(folder, n, rows=1024, seed=0):
    """n snapshot CSVs whose amplitude grows e-fold over the life (peaks pass 6 g near the end)."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(seed)
    for k in range(n):
        x = rng.standard_normal((rows, 2)) * 0.3 * np.exp(3 * k / n)
        np.savetxt(folder / f"{k:04d}.csv", x, delimiter=",", header="ax,ay", comments="", fmt="%.4f")


@pytest.mark.parametrize("command", ["calibrate", "diagnose", "fpt"])
def test_data_commands_read_a_user_layout_with_its_rig(tmp_path, monkeypatch, capsys, command):
    import probrul.data.fpt
    import probrul.pipeline.calibrate
    import probrul.pipeline.diagnose
    from probrul.errors import ProbrulError

    _user_bearing(tmp_path / "pump_a", 12)
    (tmp_path / "layout.toml").write_text(LAYOUT)
    seen = []

    def capture(record, *args, **kwargs):
        seen.append(record)
        raise ProbrulError("captured")

    target = {"calibrate": (probrul.pipeline.calibrate, "run_calibration"),
              "diagnose": (probrul.pipeline.diagnose, "diagnose"), "fpt": (probrul.data.fpt, "detect_fpt")}[command]
    monkeypatch.setattr(*target, capture)
    argv = [command, str(tmp_path / "pump_a"), "--data-layout", str(tmp_path / "layout.toml")]
    argv += ["--out", str(tmp_path / "x.nc")] if command == "calibrate" else []
    argv += ["--out", str(tmp_path / "diag")] if command == "diagnose" else []
    assert main(argv) == 2 and "captured" in capsys.readouterr().err
    (record,) = seen
    assert record.bearing == "pump_a" and record.n_snapshots == 12 and record.h.shape == (12, 1024)
    assert record.geometry.name == "SKF 6205 pump" and record.geometry.n_balls == 9 and record.rpm == 1797.0


@pytest.mark.slow
def test_fit_a_task_of_a_user_rig_and_layout(tmp_path, capsys):
    for k, (name, n) in enumerate((("pump_a", 30), ("pump_b", 26), ("pump_c", 20), ("pump_d", 24))):
        _user_bearing(tmp_path / "plant" / name, n, seed=k)
    task = tmp_path / "task.toml"
    task.write_text('[task]\nname = "pump"\ndata = "plant"\nsource = ["pump_a", "pump_b"]\nadaptation = ["pump_c"]\n'
                    'test = ["pump_d"]\n\n[fpt]\nfixed_min = { pump_a = 5, pump_b = 5, pump_c = 5, pump_d = 5 }\n\n'
                    '[network]\niterations = 2\nimage_size = 40\nseq_len = 4\n\n[variant]\nname = "V1"\n\n' + LAYOUT)
    assert main(["fit", str(task), "--out", str(tmp_path / "out"), "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["test"] == "user:pump_d" and not row["degenerate"] and np.isfinite(row["rmse"])
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())
    lives = {b["bearing"]: b["life_min"] for b in metrics["bearings"]}
    assert lives["user:pump_a"] < 30.0  # cut at the rig's failure criterion (6 g), not the 30 files
