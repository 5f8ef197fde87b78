"""Readers of the shared .npz, native PRONOSTIA and native XJTU-SY layouts."""

import doctest
import json
import time
from pathlib import Path

import numpy as np
import pytest

import probrul.data.layouts as layouts
from probrul.cli import main
from probrul.data.readers import (
    data_info,
    find_bearing,
    load_bearing,
    load_bearings,
    resolve_data_path,
)
from probrul.data.record import BearingRecord, write_npz
from probrul.bearings import fault_frequencies, get_bearing
from probrul.errors import ConfigError, DataError

RNG = np.random.default_rng(0)
XJTU_HEADER = "Horizontal_vibration_signals,Vertical_vibration_signals"


def write_acc(path: Path, h: np.ndarray, v: np.ndarray, sep: str = ",") -> None:
    """One native PRONOSTIA acc_XXXXX.csv: hour, minute, second, microsecond, h, v."""
    clock = np.tile([9, 39, 39, 65664], (h.size, 1))
    np.savetxt(path, np.column_stack([clock, h, v]), fmt=["%d"] * 4 + ["%.3f"] * 2, delimiter=sep)


def pronostia_folder(parent: Path, name: str = "Bearing1_1", numbers=(1, 2, 3), sep: str = ",") -> Path:
    folder = parent / name
    folder.mkdir(parents=True)
    for n in numbers:
        write_acc(folder / f"acc_{n:05d}.csv", np.full(2560, 0.001 * n), -np.full(2560, 0.001 * n), sep)
    (folder / "temp_00001.csv").write_text("9,39,39,0,30.5\n")  # must be ignored
    return folder


def write_xjtu_snapshot(path: Path, h: np.ndarray, v: np.ndarray, fmt: str = "%.3f") -> None:
    """One native XJTU-SY minute file: the header, then h and v in g, a sample a row; np.savetxt's
    text, from one %-format of the whole file (savetxt formats row by row, ~10x slower)."""
    rows = f"{fmt},{fmt}\n" * len(h)
    path.write_text(f"{XJTU_HEADER}\n" + rows % tuple(np.column_stack([h, v]).ravel().tolist()))


def xjtu_folder(root: Path, condition: str = "35Hz12kN", name: str = "Bearing1_1", minutes=(1, 2, 10)) -> Path:
    folder = root / condition / name
    folder.mkdir(parents=True)
    for m in minutes:
        write_xjtu_snapshot(folder / f"{m}.csv", np.arange(32768) % 7 * 0.01 + m, -np.arange(32768) % 5 * 0.01)
    return folder


def simulated_record(bearing_type: str | None = "xjtu", dataset: str = "simulated") -> BearingRecord:
    h = RNG.normal(size=(4, 64)).astype(np.float32)
    meta = {} if bearing_type is None else {"bearing_type": bearing_type}
    return BearingRecord(dataset, "sim1", 2100.0, 12000.0, 25600.0, 60.0 * np.arange(4), h, 2 * h,
                         get_bearing(bearing_type or "femto"), meta)


# --------------------------------------------------------------------------- PRONOSTIA


@pytest.mark.parametrize("sep", [",", ";"], ids=["comma", "semicolon-like-Bearing1_4"])
def test_pronostia_folder(tmp_path, sep):
    rec = load_bearing(pronostia_folder(tmp_path, "Bearing1_4", numbers=(3, 2, 10), sep=sep))
    assert (rec.dataset, rec.bearing, rec.rpm, rec.load_n, rec.fs_hz) == ("PRONOSTIA", "Bearing1_4", 1800, 4000, 25600)
    assert rec.geometry is get_bearing("femto")
    assert rec.h.shape == rec.v.shape == (3, 2560) and rec.h.dtype == np.float32
    np.testing.assert_array_equal(rec.t_s, [0.0, 10.0, 80.0])  # by file number, not by clock
    np.testing.assert_allclose(rec.h[:, 0], [0.002, 0.003, 0.010], atol=1e-6)
    np.testing.assert_allclose(rec.v[:, 0], [-0.002, -0.003, -0.010], atol=1e-6)


@pytest.mark.parametrize(
    "name, rpm, load_n",
    [("Bearing1_1", 1800, 4000), ("Bearing2_3", 1650, 4200), ("Bearing3_1", 1500, 5000)],
    ids=["condition1", "condition2", "condition3"],
)
def test_pronostia_condition_from_folder_name(tmp_path, name, rpm, load_n):
    (row,) = data_info(pronostia_folder(tmp_path, name, numbers=(1, 2)))
    assert (row["rpm"], row["load_n"], row["snapshots"], row["life_min"]) == (rpm, load_n, 2, 20 / 60)


def test_condition_overrides(tmp_path):
    rec = load_bearing(pronostia_folder(tmp_path, "MyBearing", numbers=(1,)), rpm=1000, load_n=123)
    assert (rec.rpm, rec.load_n) == (1000.0, 123.0)


# --------------------------------------------------------------------------- XJTU-SY


def test_xjtu_folder_window_and_numeric_order(tmp_path):
    folder = xjtu_folder(tmp_path)
    rec = load_bearing(folder)
    assert (rec.dataset, rec.rpm, rec.load_n, rec.geometry) == ("XJTU-SY", 2100, 12000, get_bearing("xjtu"))
    assert rec.h.shape == (3, 2560)
    np.testing.assert_array_equal(rec.t_s, [0.0, 60.0, 540.0])  # 1, 2, 10: numeric, not lexicographic
    np.testing.assert_allclose(rec.h[:, 0], [1.0, 2.0, 10.0])
    assert load_bearing(folder, window=100).h.shape == (3, 100)
    with pytest.raises(ConfigError, match="window must be an integer in 1..32768"):
        load_bearing(folder, window=40000)


@pytest.mark.parametrize(
    "condition, rpm, load_n",
    [("35Hz12kN", 2100, 12000), ("37.5Hz11kN", 2250, 11000), ("40Hz10kN", 2400, 10000)],
    ids=["C1", "C2", "C3"],
)
def test_xjtu_condition_from_parent_folder(tmp_path, condition, rpm, load_n):
    folder = tmp_path / condition / "Bearing1_1"
    folder.mkdir(parents=True)
    for m in (1, 2):  # without the content check data info reads names only, so the files may be empty
        (folder / f"{m}.csv").touch()
    (row,) = data_info(folder, check=False)
    assert (row["dataset"], row["rpm"], row["load_n"], row["life_min"]) == ("XJTU-SY", rpm, load_n, 2.0)


def test_xjtu_root_lists_all_bearings_sorted(tmp_path):
    xjtu_folder(tmp_path, "40Hz10kN", "Bearing3_1", minutes=(1,))
    xjtu_folder(tmp_path, "35Hz12kN", "Bearing1_2", minutes=(1, 2))
    recs = load_bearings(tmp_path)
    assert [(r.bearing, r.rpm, r.n_snapshots) for r in recs] == [("Bearing1_2", 2100, 2), ("Bearing3_1", 2400, 1)]


# --------------------------------------------------------------------------- .npz layout


def test_write_npz_round_trip(tmp_path):
    rec = simulated_record("xjtu")
    back = load_bearing(write_npz(rec, tmp_path / "sim.npz"))
    assert (back.dataset, back.bearing, back.rpm, back.load_n, back.fs_hz) == ("simulated", "sim1", 2100, 12000, 25600)
    assert back.geometry is get_bearing("xjtu") and back.meta["bearing_type"] == "xjtu"
    np.testing.assert_array_equal(back.h, rec.h)
    np.testing.assert_array_equal(back.v, rec.v)
    np.testing.assert_array_equal(back.t_s, rec.t_s)
    assert back.life_min == rec.life_min == 4.0


def test_npz_geometry_defaults_by_dataset(tmp_path):
    back = load_bearing(write_npz(simulated_record(None, "PRONOSTIA"), tmp_path / "p.npz"))
    assert back.geometry is get_bearing("femto")


def test_folder_of_npz_sorted_naturally(tmp_path):
    for name in ("Bearing1_10", "Bearing1_2"):
        write_npz(simulated_record(), tmp_path / f"{name}.npz")
        rec = load_bearing(tmp_path / f"{name}.npz")
        assert rec.bearing == "sim1"  # meta names the bearing, not the file
    rows = data_info(tmp_path)
    assert len(rows) == 2 and list(rows[0]) == ["bearing", "dataset", "rpm", "load_n", "snapshots", "life_min", "fs_hz",
                                                "ftf_hz", "bpfo_hz", "bpfi_hz", "bsf_hz"]
    json.dumps(rows)  # flat and JSON-able


def test_docstring_example_runs():
    assert doctest.testmod(layouts).failed == 0


# --------------------------------------------------------------------------- data root


def test_resolve_data_path_precedence(tmp_path, monkeypatch):
    repo_root = Path(__file__).resolve().parents[2]  # tests/data/test_readers.py -> repository
    default = repo_root.parent / "shared" / "data"
    monkeypatch.delenv("PROBRUL_DATA", raising=False)
    assert resolve_data_path(None) == default
    monkeypatch.setenv("PROBRUL_DATA", "")
    assert resolve_data_path(None) == default
    monkeypatch.setenv("PROBRUL_DATA", str(tmp_path))
    assert resolve_data_path(None) == tmp_path
    assert resolve_data_path(tmp_path / "x.npz") == tmp_path / "x.npz"  # explicit beats env


def test_bearing_id_resolved_in_data_root(tmp_path, monkeypatch):
    folder = pronostia_folder(tmp_path / "Learning_set", "Bearing1_1", numbers=(1,))
    pronostia_folder(tmp_path / "Learning_set", "Bearing1_2", numbers=(1,))
    monkeypatch.setenv("PROBRUL_DATA", str(tmp_path))
    assert find_bearing(tmp_path, "Bearing1_1") == folder
    assert resolve_data_path("Bearing1_1") == folder
    assert main(["data", "info", "Bearing1_2", "--json"]) == 0


# --------------------------------------------------------------------------- bad input


def _bad_row(tmp_path):
    folder = pronostia_folder(tmp_path, numbers=(1, 2))
    write_acc(folder / "acc_00002.csv", np.zeros(2559), np.zeros(2559))
    return folder


def _bad_cell(token: str, file_name: str = "acc_00002.csv"):
    def build(tmp_path):
        folder = pronostia_folder(tmp_path, numbers=(1, 2))
        lines = (folder / file_name).read_text().splitlines()
        lines[5] = f"9,39,39,65664,{token},0.1"
        (folder / file_name).write_text("\n".join(lines) + "\n")
        return folder
    return build


def _five_columns(tmp_path):
    folder = pronostia_folder(tmp_path, numbers=(1,))
    np.savetxt(folder / "acc_00001.csv", np.zeros((2560, 5)), delimiter=",")
    return folder


def _only_temp_files(tmp_path):
    folder = tmp_path / "Bearing1_1"
    folder.mkdir()
    (folder / "temp_00001.csv").write_text("9,39,39,0,30.5\n")
    return folder


def _xjtu_bad_header(tmp_path):
    folder = xjtu_folder(tmp_path, minutes=(1,))
    path = folder / "1.csv"
    path.write_text(path.read_text().replace(XJTU_HEADER, "h,v", 1))
    return folder


def _xjtu_short(tmp_path):
    folder = xjtu_folder(tmp_path, minutes=(1,))
    np.savetxt(folder / "1.csv", np.zeros((32767, 2)), delimiter=",", header=XJTU_HEADER, comments="")
    return folder


def _npz_missing_meta(tmp_path):
    np.savez(tmp_path / "x.npz", h=np.zeros((2, 4)), v=np.zeros((2, 4)), t_s=np.arange(2.0))
    return tmp_path / "x.npz"


def _npz_no_geometry(tmp_path):
    return write_npz(simulated_record(None), tmp_path / "sim.npz")


def _npz_nan(tmp_path):
    rec = simulated_record()
    rec.h[1, 3] = np.nan
    return write_npz(rec, tmp_path / "sim.npz")


def _binary_file(tmp_path):
    folder = pronostia_folder(tmp_path, numbers=(1,))
    (folder / "acc_00001.csv").write_bytes(bytes(range(128, 256)) * 10)
    return folder


def _unknown_condition(tmp_path):
    return pronostia_folder(tmp_path, "Bearing7_1", numbers=(1,))


BAD_INPUTS = [
    ("missing-path", lambda p: p / "nope", r"nope: no such file or folder"),
    ("no-snapshots", _only_temp_files, r"Bearing1_1: no snapshots in this folder"),
    ("2559-rows", _bad_row, r"acc_00002\.csv: 2559 rows x 6 columns, expected 2560 x 6"),
    ("non-numeric", _bad_cell("abc"), r"acc_00002\.csv: could not convert string 'abc'"),
    ("nan", _bad_cell("nan"), r"acc_00002\.csv: h_acc holds NaN or inf \(first at index \(5,\)\)"),
    ("inf", _bad_cell("inf", "acc_00001.csv"), r"acc_00001\.csv: h_acc holds NaN or inf"),
    ("five-columns", _five_columns, r"acc_00001\.csv: 2560 rows x 5 columns, expected 2560 x 6"),
    ("xjtu-header", _xjtu_bad_header, r"1\.csv: header 'h,v', expected 'Horizontal_vibration_signals,"),
    ("xjtu-32767-rows", _xjtu_short, r"1\.csv: 32767 rows x 2 columns, expected 32768 x 2"),
    ("npz-missing-meta", _npz_missing_meta, r"x\.npz: missing arrays \['meta'\]"),
    ("npz-no-geometry", _npz_no_geometry, r"sim\.npz: cannot tell the bearing geometry.*add meta 'bearing_type'"),
    ("npz-nan", _npz_nan, r"sim\.npz: h holds NaN or inf \(first at index \(1, 3\)\)"),
    ("binary-csv", _binary_file, r"acc_00001\.csv: cannot read it as text"),
    ("unknown-condition", _unknown_condition, r"Bearing7_1: the folder names do not tell the operating condition"),
]


@pytest.mark.parametrize("build, match", [b[1:] for b in BAD_INPUTS], ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_raises_data_error(tmp_path, build, match):
    with pytest.raises(DataError, match=match):
        load_bearing(build(tmp_path))


def test_folder_without_bearings(tmp_path):
    with pytest.raises(DataError, match="no bearing found"):
        load_bearings(_only_temp_files(tmp_path))


def test_unknown_bearing_id(tmp_path):
    pronostia_folder(tmp_path, numbers=(1,))
    with pytest.raises(DataError, match=r"no bearing 'Bearing9_9' in it"):
        find_bearing(tmp_path, "Bearing9_9")


@pytest.mark.parametrize(
    "argv_tail, match",
    [(["nope"], "no such file or folder"), (["Bearing1_1", "--rpm", "-5"], "rpm must be a positive number")],
    ids=["missing", "bad-override"],
)
def test_cli_bad_input_exit_2_one_line(tmp_path, capsys, monkeypatch, argv_tail, match):
    monkeypatch.chdir(tmp_path)
    pronostia_folder(tmp_path, numbers=(1,))
    assert main(["data", "info", *argv_tail]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("probrul: error: ") and match in err


def test_cli_data_info_default_root(tmp_path, capsys, monkeypatch):
    write_npz(simulated_record(), tmp_path / "femto" / "sim.npz")
    monkeypatch.setenv("PROBRUL_DATA", str(tmp_path))
    assert main(["data", "info", "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    ff = fault_frequencies(get_bearing("xjtu"), 2100.0)
    assert row == {"bearing": "sim1", "dataset": "simulated", "rpm": 2100.0, "load_n": 12000.0,
                   "snapshots": 4, "life_min": 4.0, "fs_hz": 25600.0,
                   "ftf_hz": ff.ftf, "bpfo_hz": ff.bpfo, "bpfi_hz": ff.bpfi, "bsf_hz": ff.bsf}


# --------------------------------------------------------------------------- real data

README_LIVES = {"Bearing1_1": 467.2, "Bearing1_2": 145.2, "Bearing1_3": 395.8, "Bearing1_4": 238.0,
                "Bearing1_5": 410.5, "Bearing1_6": 408.0, "Bearing1_7": 376.5, "Bearing2_1": 151.8,
                "Bearing2_2": 132.8, "Bearing3_1": 85.8, "Bearing3_3": 72.3}


@pytest.mark.needs_data
def test_real_data_info_matches_readme(data_root):
    rows = data_info(data_root / "femto")
    assert [r["bearing"] for r in rows] == list(README_LIVES)
    for r in rows:
        assert r["dataset"] == "PRONOSTIA" and r["fs_hz"] == 25600
        assert r["life_min"] == pytest.approx(README_LIVES[r["bearing"]], abs=0.05)
        assert r["snapshots"] * 10 / 60 == pytest.approx(r["life_min"])


@pytest.mark.needs_data
def test_real_npz_loads_fast(data_root):
    start = time.perf_counter()
    rec = load_bearing(data_root / "femto" / "Bearing1_1.npz")
    assert time.perf_counter() - start < 2.0
    assert rec.h.shape == rec.v.shape == (2803, 2560) and rec.h.dtype == np.float32
    assert (rec.rpm, rec.load_n, rec.geometry) == (1800, 4000, get_bearing("femto"))
