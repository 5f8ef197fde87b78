"""A user's own layout (``GenericLayout``, ``GenericReader``): files the tests write, read through
the library and through ``probrul data info --data-layout``."""

import json
import sys

import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.cli import main
from probrul.data.layouts import GenericLayout
from probrul.data.readers import bearing_paths, data_info, load_bearing
from probrul.errors import ConfigError, DataError

FS = 1000.0
ROWS = 64
FEMTO = get_bearing("femto")


def per_file_folder(folder, n=4, *, rows=ROWS, names=None, header="t_s,ax,ay", minutes=10, scale=1.0):
    """``folder/snap_<minute>min.csv``: a time column (s), then ax = k + i/1000 and ay = -ax, in g x scale."""
    folder.mkdir(parents=True, exist_ok=True)
    truth = []
    for k in range(n):
        minute = k * minutes
        ax = k + np.arange(rows) / 1000.0
        truth.append(ax)
        name = (names or [f"snap_{m:03d}min.csv" for m in range(0, n * minutes, minutes)])[k]
        lines = [header] + [f"{60.0 * minute + i / FS:.4f},{a * scale:.6f},{-a * scale:.6f}" for i, a in enumerate(ax)]
        (folder / name).write_text("\n".join(lines) + "\n")
    return np.array(truth)


def layout(**kw):
    return GenericLayout(**{"fs_hz": FS, "h_column": "ax", "v_column": "ay", "rpm": 1500.0, "load_n": 900.0, **kw})


def test_one_snapshot_per_file_times_from_the_file_names(tmp_path):
    truth = per_file_folder(tmp_path / "run1")
    lay = layout(time_regex=r"snap_(\d+)min", time_unit_s=60.0)
    rec = load_bearing(tmp_path / "run1", layout=lay, geometry=FEMTO)
    assert rec.h.shape == (4, ROWS) and rec.h.dtype == np.float32
    np.testing.assert_allclose(rec.h, truth, atol=1e-6)
    np.testing.assert_allclose(rec.v, -truth, atol=1e-6)
    np.testing.assert_allclose(rec.t_s, [0.0, 600.0, 1200.0, 1800.0])
    assert (rec.bearing, rec.dataset, rec.rpm, rec.load_n, rec.fs_hz) == ("run1", "user", 1500.0, 900.0, FS)
    assert rec.geometry is FEMTO and rec.life_min == pytest.approx(40.0)
    assert rec.meta["layout"]["time_regex"] == r"snap_(\d+)min"


def test_times_from_a_column_set_the_order(tmp_path):
    # names sort a, b, c, d but the time column says d, c, b, a
    per_file_folder(tmp_path / "run", names=["d.csv", "c.csv", "b.csv", "a.csv"])
    rec = load_bearing(tmp_path / "run", layout=layout(time_column="t_s"), geometry=FEMTO)
    np.testing.assert_allclose(rec.t_s, [0.0, 600.0, 1200.0, 1800.0])
    np.testing.assert_allclose(rec.h[:, 0], [0.0, 1.0, 2.0, 3.0], atol=1e-6)  # snapshot k at minute 10 k


def test_date_time_file_names(tmp_path):
    names = ["pump_20240301-120000.csv", "pump_20240301-121000.csv", "pump_20240301-130000.csv"]
    per_file_folder(tmp_path / "pump", n=3, names=names)
    lay = layout(time_regex=r"_(\d{8}-\d{6})\.csv", time_format="%Y%m%d-%H%M%S")
    rec = load_bearing(tmp_path / "pump", layout=lay, geometry=FEMTO)
    np.testing.assert_allclose(rec.t_s, [0.0, 600.0, 3600.0])


def test_fixed_interval_in_natural_name_order_and_units(tmp_path):
    names = [f"s{k}.csv" for k in (1, 2, 10, 11)]  # plain sorting would put s10 before s2
    truth = per_file_folder(tmp_path / "run", names=names, scale=9.80665)
    rec = load_bearing(tmp_path / "run", layout=layout(interval_s=30.0, unit="m/s2"), geometry=FEMTO)
    np.testing.assert_allclose(rec.t_s, [0.0, 30.0, 60.0, 90.0])
    np.testing.assert_allclose(rec.h, truth, atol=1e-5)  # m/s^2 -> g


def test_snapshot_samples_keeps_the_first_rows_of_each_file(tmp_path):
    per_file_folder(tmp_path / "run", rows=ROWS)
    rec = load_bearing(tmp_path / "run", layout=layout(interval_s=60.0, snapshot_samples=16), geometry=FEMTO)
    assert rec.h.shape == (4, 16)


def test_one_long_file_cut_into_snapshots(tmp_path):
    n_rows = 5 * 100 + 37  # 5 snapshots of 100 rows, 37 rows dropped
    x = np.arange(n_rows, dtype=float)
    np.savetxt(tmp_path / "run7.csv", np.column_stack([x, -x]), delimiter=";", fmt="%.1f")
    lay = layout(snapshots="long", snapshot_samples=100, columns=("ax", "ay"), delimiter=";")
    rec = load_bearing(tmp_path / "run7.csv", layout=lay, geometry=FEMTO)
    assert rec.h.shape == (5, 100) and rec.bearing == "run7" and rec.meta["dropped_rows"] == 37
    np.testing.assert_array_equal(rec.h[2], x[200:300])
    np.testing.assert_allclose(rec.t_s, np.arange(5) * 100 / FS)  # a continuous recording by default


def test_long_file_times_from_a_column(tmp_path):
    rows = ["minute,ax,ay"] + [f"{10 * (i // 50)},{i},{-i}" for i in range(200)]
    (tmp_path / "life.csv").write_text("\n".join(rows) + "\n")
    lay = layout(snapshots="long", snapshot_samples=50, time_column="minute", time_unit_s=60.0)
    rec = load_bearing(tmp_path / "life.csv", layout=lay, geometry=FEMTO)
    np.testing.assert_allclose(rec.t_s, [0.0, 600.0, 1200.0, 1800.0])


def test_a_folder_of_bearings_and_data_info(tmp_path):
    per_file_folder(tmp_path / "root" / "run2")
    per_file_folder(tmp_path / "root" / "run10", n=2)
    (tmp_path / "root" / "notes.txt").write_text("not data")
    lay = layout(interval_s=60.0)
    assert [p.name for _, p in bearing_paths(tmp_path / "root", layout=lay, geometry=FEMTO)] == ["run2", "run10"]
    rows = data_info(tmp_path / "root", layout=lay, geometry=FEMTO)
    assert [(r["bearing"], r["snapshots"]) for r in rows] == [("run2", 4), ("run10", 2)]
    assert rows[0]["bpfo_hz"] == pytest.approx(6.5 * 25 * (1 - 3.5 / 25.6))  # femto at 1500 rpm


def test_the_built_in_readers_never_guess_a_user_layout(tmp_path):
    per_file_folder(tmp_path / "run")
    with pytest.raises(DataError, match="no bearing found"):
        data_info(tmp_path)


def test_a_layout_needs_a_rig(tmp_path):
    per_file_folder(tmp_path / "run")
    with pytest.raises(DataError, match="does not tell the bearing; give one"):
        load_bearing(tmp_path / "run", layout=layout(interval_s=60.0))


def test_parquet_long_file(tmp_path):
    pa = pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    x = np.arange(300, dtype=float)
    pq.write_table(pa.table({"ax": x, "ay": -x, "other": x * 0}), tmp_path / "run.parquet")
    lay = layout(snapshots="long", snapshot_samples=100, files="*.parquet", interval_s=10.0)
    rec = load_bearing(tmp_path / "run.parquet", layout=lay, geometry=FEMTO)
    assert rec.h.shape == (3, 100) and rec.t_s[-1] == 20.0
    np.testing.assert_array_equal(rec.v[1], -x[100:200])
    bad = layout(snapshots="long", snapshot_samples=100, files="*.parquet", h_column="acc_x")
    with pytest.raises(DataError, match=r"run\.parquet: no column 'acc_x'; the file has 'ax', 'ay', 'other'"):
        load_bearing(tmp_path / "run.parquet", layout=bad, geometry=FEMTO)


def test_parquet_without_pyarrow_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # import pyarrow -> ImportError
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    (tmp_path / "run.parquet").write_bytes(b"PAR1")
    lay = layout(snapshots="long", snapshot_samples=10, format="parquet", files="*.parquet")
    with pytest.raises(DataError, match=r"run\.parquet: reading Parquet needs pyarrow: pip install pyarrow"):
        load_bearing(tmp_path / "run.parquet", layout=lay, geometry=FEMTO)


# --------------------------------------------------------------------------- bad files


def _missing_column(folder):
    per_file_folder(folder, header="t_s,acc_x,ay")
    return r"snap_000min\.csv: no column 'ax'; the file has 't_s', 'acc_x', 'ay'"


def _text_cell(folder):
    per_file_folder(folder)
    f = folder / "snap_020min.csv"
    f.write_text(f.read_text().replace("2.003000", "oops", 1))
    return r"snap_020min\.csv: could not convert string 'oops'"


def _short_file(folder):
    per_file_folder(folder)
    f = folder / "snap_030min.csv"
    f.write_text("\n".join(f.read_text().splitlines()[:-5]) + "\n")
    return r"snap_030min\.csv: 59 rows, but snap_000min\.csv has 64"


def _nan(folder):
    per_file_folder(folder)
    f = folder / "snap_010min.csv"
    f.write_text(f.read_text().replace("1.002000", "nan", 1))
    return r"h holds NaN or inf \(first at index \(1, 2\)\)"


def _unmatched_name(folder):
    per_file_folder(folder)
    (folder / "extra.csv").write_text("t_s,ax,ay\n0,0,0\n")
    return r"extra\.csv: the file name does not match time_regex"


def _same_time(folder):
    per_file_folder(folder, names=["snap_000min.csv", "snap_010min.csv", "snap_10min.csv", "snap_030min.csv"])
    return r"snap_010min\.csv and snap_10min\.csv have the same snapshot time 600 s"


BAD_FILES = [_missing_column, _text_cell, _short_file, _nan, _unmatched_name, _same_time]


@pytest.mark.parametrize("make", BAD_FILES, ids=[f.__name__.strip("_") for f in BAD_FILES])
def test_bad_files_name_the_file(tmp_path, make):
    match = make(tmp_path / "run")
    lay = layout(time_regex=r"snap_(\d+)min", time_unit_s=60.0)
    with pytest.raises(DataError, match=match):
        load_bearing(tmp_path / "run", layout=lay, geometry=FEMTO)


BAD_LAYOUTS = [
    ("no-times", {}, "say when each snapshot was taken"),
    ("two-times", {"interval_s": 1.0, "time_column": "t"}, "one source of snapshot times, not time_column and interval_s"),
    ("long-no-samples", {"snapshots": "long", "interval_s": 1.0}, "needs snapshot_samples"),
    ("long-regex", {"snapshots": "long", "snapshot_samples": 10, "time_regex": "(\\d+)"}, "use time_column or interval_s"),
    ("mode", {"snapshots": "chunks", "interval_s": 1.0}, "snapshots must be one of 'per_file', 'long'"),
    ("unit", {"unit": "G", "interval_s": 1.0}, "unit must be one of 'g', 'mg', 'm/s2'"),
    ("fs", {"fs_hz": 0.0, "interval_s": 1.0}, "fs_hz must be a positive number"),
    ("regex", {"time_regex": "snap_(\\d+"}, "is not a valid regex"),
    ("regex-group", {"time_regex": "snap_\\d+"}, "needs a group holding the time"),
    ("format-alone", {"interval_s": 1.0, "time_format": "%Y"}, "time_format reads the date-time"),
    ("columns", {"interval_s": 1.0, "columns": ("t", "x")}, "h_column 'ax' is not one of columns"),
    ("same-channel", {"interval_s": 1.0, "v_column": "ax"}, "h_column and v_column must differ"),
    ("glob-folder", {"interval_s": 1.0, "files": "sub/*.csv"}, "files must be a file-name glob"),
]


@pytest.mark.parametrize("change,match", [c[1:] for c in BAD_LAYOUTS], ids=[c[0] for c in BAD_LAYOUTS])
def test_bad_layouts_name_the_key(change, match):
    with pytest.raises(ConfigError, match=match.replace("(", r"\(").replace("+", r"\+")):
        layout(**change)


# --------------------------------------------------------------------------- the command line

LAYOUT_TOML = """\
[data]
fs_hz = 1000
h_column = "ax"
v_column = "ay"
time_regex = 'snap_(\\d+)min'
time_unit_s = 60
rpm = 2950

[bearing]
name = "pump 6205"
ball_diameter_mm = 7.94
pitch_diameter_mm = 39.04
n_balls = 9
load_n = 1200
"""


def test_cli_data_info_with_a_layout_file(tmp_path, capsys):
    per_file_folder(tmp_path / "pump" / "run1")
    per_file_folder(tmp_path / "pump" / "run2", n=3)
    (tmp_path / "pump.toml").write_text(LAYOUT_TOML)
    assert main(["data", "info", str(tmp_path / "pump"), "--data-layout", str(tmp_path / "pump.toml"), "--json"]) == 0
    out = capsys.readouterr()
    rows = json.loads(out.out)
    assert [(r["bearing"], r["snapshots"], r["life_min"]) for r in rows] == [("run1", 4, 40.0), ("run2", 3, 30.0)]
    # rpm from [data], load_n from the rig's [bearing]; fault frequencies of the 6205 at 2950 rpm
    assert rows[0]["rpm"] == 2950.0 and rows[0]["load_n"] == 1200.0
    assert rows[0]["bpfo_hz"] == pytest.approx(3.5848 * 2950 / 60, rel=1e-3)
    assert "not given, so derived or defaulted: outer_race_diameter_mm" in out.err  # says which defaults
    # --bearing overrides the file's rig: femto's BPFO at 2950 rpm
    assert main(["data", "info", str(tmp_path / "pump" / "run1"), "--data-layout", str(tmp_path / "pump.toml"),
                 "--bearing", "femto", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["bpfo_hz"] == pytest.approx(6.5 * 2950 / 60 * (1 - 3.5 / 25.6))


def test_cli_long_file_and_a_task_file_as_layout(tmp_path, capsys):
    x = np.arange(1000.0)
    np.savetxt(tmp_path / "life.csv", np.column_stack([x, -x]), delimiter=",", header="ax,ay", comments="", fmt="%g")
    task = tmp_path / "task.toml"
    task.write_text('[task]\nname = "U1"\nsource = ["a"]\ntest = ["b"]\n\n[data]\nfs_hz = 1000\nh_column = "ax"\n'
                    'v_column = "ay"\nsnapshots = "long"\nsnapshot_samples = 250\nrpm = 1800\nload_n = 4000\n')
    assert main(["data", "info", str(tmp_path / "life.csv"), "--data-layout", str(task), "--bearing", "xjtu",
                 "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert (row["bearing"], row["snapshots"]) == ("life", 4)


@pytest.mark.parametrize("text,match", [
    ('[data]\nfs_hz = 1000\nh_colum = "ax"\nv_column = "ay"\ninterval_s = 1\n',
     "layout.toml: unknown key 'h_colum' in [data] (did you mean 'h_column'?)"),
    ('[data]\nfs_hz = "fast"\nh_column = "ax"\nv_column = "ay"\ninterval_s = 1\n',
     "layout.toml: [data] fs_hz must be a number, was str 'fast'"),
    ('[data]\nfs_hz = 1000\nh_column = "ax"\nv_column = "ay"\n',
     "layout.toml: [data] say when each snapshot was taken"),
    ('[data]\nfs_hz = 1000\nv_column = "ay"\ninterval_s = 1\n', "layout.toml: [data] is missing required key(s) h_column"),
    ('[layout]\nfs_hz = 1000\n', "layout.toml: no [data] table"),
    ('[data\n', "layout.toml: not valid TOML"),
], ids=["typo", "type", "no-times", "missing", "no-table", "not-toml"])
def test_cli_bad_layout_file_one_line_exit_2(tmp_path, capsys, text, match):
    per_file_folder(tmp_path / "run")
    (tmp_path / "layout.toml").write_text(text)
    assert main(["data", "info", str(tmp_path / "run"), "--data-layout", str(tmp_path / "layout.toml"),
                 "--bearing", "femto"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and match in err
