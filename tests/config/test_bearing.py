"""[bearing] (a user's rig in catalogue units, or a catalogued rig by name) and [data] in task
files: the schema, its messages, and how a task reads its bearings with them."""

import dataclasses

import numpy as np
import pytest

from probrul.bearings import fault_frequencies, get_bearing
from probrul.config import CATALOGUE_RIGS, load_data_spec, load_rig, load_task, require_task_data
from probrul.config.task import BearingRef, check_task_data
from probrul.data.record import BearingRecord
from probrul.errors import ConfigError, DataError

RIG = """\
[bearing]
name = "SKF 6205"
ball_diameter_mm = 7.94
pitch_diameter_mm = 39.04
n_balls = 9
clearance_um = 15
failure_threshold_g = 5.0
rpm = 1797
load_n = 2000
"""


def test_catalogue_names():
    femto = load_rig("femto")
    assert femto is CATALOGUE_RIGS["femto"] and femto.geometry is get_bearing("femto")
    assert (femto.rpm, femto.load_n, femto.failure_threshold_g) == (1800.0, 4000.0, 20.0)
    assert femto.note() is None and load_rig("xjtu").failure_threshold_g is None


def test_rig_file(tmp_path):
    (tmp_path / "rig.toml").write_text(RIG)
    rig = load_rig(str(tmp_path / "rig.toml"))
    assert rig.name == "SKF 6205" and rig.geometry.radial_clearance == pytest.approx(15e-6)
    assert rig.frequencies().bpfo == pytest.approx(fault_frequencies(rig.geometry, 1797).bpfo)
    assert "clearance_um" not in rig.defaulted and "contact_angle_deg" in rig.defaulted
    note = rig.note()
    assert note.startswith(f"{tmp_path / 'rig.toml'} [bearing] 'SKF 6205': not given, so derived or defaulted:")
    assert "dynamic_load_rating_n = 14023 (ISO 281" in note and "contact_angle_deg = 0" in note
    assert "clearance_um" not in note


def test_name_defaults_to_the_file_stem(tmp_path):
    (tmp_path / "pump3.toml").write_text("[bearing]\nball_diameter_mm = 7.94\npitch_diameter_mm = 39.04\nn_balls = 9\n")
    assert load_rig(tmp_path / "pump3.toml").name == "pump3"


BAD_RIGS = [
    ("typo", "ball_diameter_mm = 7.94\npitch_diameter_mm = 39.04\nn_balls = 9\nclearence_um = 10\n",
     "rig.toml: unknown key 'clearence_um' in [bearing] (did you mean 'clearance_um'?)"),
    ("type", "ball_diameter_mm = '7.94'\npitch_diameter_mm = 39.04\nn_balls = 9\n",
     "rig.toml: [bearing] ball_diameter_mm must be a number, was str '7.94'"),
    ("int", "ball_diameter_mm = 7.94\npitch_diameter_mm = 39.04\nn_balls = 9.5\n",
     "rig.toml: [bearing] n_balls must be an integer, was float 9.5"),
    ("missing", "ball_diameter_mm = 7.94\nn_balls = 9\n",
     "rig.toml: [bearing] is missing required key(s) pitch_diameter_mm"),
    ("value", "ball_diameter_mm = 7.94\npitch_diameter_mm = 39.04\nn_balls = 9\nclearance_um = -3\n",
     "rig.toml: [bearing] clearance_um must be >= 0, was -3.0"),
    ("geometry", "ball_diameter_mm = 40\npitch_diameter_mm = 39.04\nn_balls = 9\n",
     "rig.toml: [bearing] ball_diameter_mm (40) must be less than pitch_diameter_mm (39.04)"),
    ("failure", "ball_diameter_mm = 7.94\npitch_diameter_mm = 39.04\nn_balls = 9\nfailure_threshold_g = 0\n",
     "rig.toml: [bearing] failure_threshold_g must be a positive number, was 0.0"),
]


@pytest.mark.parametrize("body,match", [b[1:] for b in BAD_RIGS], ids=[b[0] for b in BAD_RIGS])
def test_bad_rig_files_name_file_and_key(tmp_path, body, match):
    (tmp_path / "rig.toml").write_text("[bearing]\n" + body)
    with pytest.raises(ConfigError) as info:
        load_rig(tmp_path / "rig.toml")
    assert str(info.value).endswith(match) and str(info.value).startswith(str(tmp_path))


def test_unknown_name_and_file_without_the_table(tmp_path):
    with pytest.raises(ConfigError, match="unknown bearing 'skf6205': choose femto, xjtu or a TOML file"):
        load_rig("skf6205")
    with pytest.raises(ConfigError, match="nothing.toml: no such bearing file"):
        load_rig(tmp_path / "nothing.toml")
    (tmp_path / "rig.toml").write_text("[bearings]\nn_balls = 9\n")
    with pytest.raises(ConfigError, match=r"rig\.toml: no \[bearing\] table"):
        load_rig(tmp_path / "rig.toml")


def _record(peaks_g, n=32):
    h = np.zeros((len(peaks_g), n), dtype=np.float32)
    h[:, 3] = peaks_g
    return BearingRecord("user", "b", 1800.0, 4000.0, 25600.0, 10.0 * np.arange(len(peaks_g)), h, -h,
                         get_bearing("femto"))


def test_failure_criterion_ends_the_life():
    rig = dataclasses.replace(load_rig("femto"), failure_threshold_g=20.0)
    cut = rig.end_of_life(_record([1, 2, 21, 5, 30]))
    assert cut.n_snapshots == 3 and cut.meta["failure"] == {"threshold_g": 20.0, "snapshot": 2, "time_s": 20.0,
                                                           "snapshots_recorded": 5}
    whole = _record([1, 2, 3])
    assert rig.end_of_life(whole) is whole  # never exceeded: the record's end is its end of life
    assert dataclasses.replace(rig, failure_threshold_g=None).end_of_life(_record([1, 50, 1])).n_snapshots == 3


# --------------------------------------------------------------------------- tasks with [bearing] and [data]

def _write_bearing(folder, peaks, rows=64):
    folder.mkdir(parents=True)
    for k, peak in enumerate(peaks):
        x = np.full(rows, 0.1)
        x[5] = peak
        lines = ["ax,ay"] + [f"{a:.4f},{-a:.4f}" for a in x]
        (folder / f"{k:03d}.csv").write_text("\n".join(lines) + "\n")


TASK = """\
[task]
name = "pump"
data = "plant"
source = ["pump_a", "pump_b"]
adaptation = ["user:pump_c"]
test = ["pump_d"]

[fpt]
fixed_min = { pump_d = 1.0 }

[data]
fs_hz = 1000
h_column = "ax"
v_column = "ay"
interval_s = 60
rpm = 2950
""" + RIG.replace("rpm = 1797\n", "")


def test_task_with_its_own_rig_and_layout(tmp_path):
    for name, peaks in (("pump_a", [1, 2, 6, 1]), ("pump_b", [1, 1]), ("pump_c", [1]), ("pump_d", [1, 1, 1])):
        _write_bearing(tmp_path / "plant" / name, peaks)
    (tmp_path / "task.toml").write_text(TASK)
    task = load_task(tmp_path / "task.toml")
    assert task.bearing.name == "SKF 6205" and task.data_layout.rpm == 2950.0 and task.data_layout.load_n == 2000.0
    assert task.source == (BearingRef("user", "pump_a"), BearingRef("user", "pump_b"))
    assert task.fpt.fixed(BearingRef("user", "pump_d")) == 1.0
    assert check_task_data(task) == []
    paths = require_task_data(task)
    rec = task.load_record(paths[task.source[0]])
    assert rec.geometry is task.bearing.geometry and rec.rpm == 2950.0
    assert rec.n_snapshots == 3 and rec.meta["failure"]["snapshot"] == 2  # 6 g > 5 g: failed at the third
    assert task.load_record(paths[task.test[0]]).n_snapshots == 3


def test_task_with_a_missing_user_bearing(tmp_path):
    _write_bearing(tmp_path / "plant" / "pump_a", [1, 1])
    (tmp_path / "task.toml").write_text(TASK)
    task = load_task(tmp_path / "task.toml")
    assert [r.bearing for r in check_task_data(task)] == ["pump_b", "pump_c", "pump_d"]
    with pytest.raises(DataError, match="3 bearing.* not under .*plant in its \\[data\\] layout: pump_b, pump_c, pump_d"):
        require_task_data(task)


@pytest.mark.parametrize("change,match", [
    (("[bearing]", "[bearin]"), "unknown key 'bearin' (did you mean 'bearing'?)"),
    (('name = "SKF 6205"\n', 'name = "SKF 6205"\nrpm = -1\n'), "[bearing] rpm must be a positive number"),
    (('source = ["pump_a", "pump_b"]', 'source = ["pump a"]'), "[task] source: bearing id 'pump a' must be the name"),
    (('name = "pump"\n', 'name = "pump"\ndataset = "xjtu"\n'), "with a [data] table the bearings are read in its layout"),
    (('h_column = "ax"\n', 'h_column = "ax"\nfiles = "*.txt/"\n'), "[data] files must be a file-name glob"),
], ids=["table", "rpm", "id", "dataset", "files"])
def test_bad_task_tables_name_file_and_key(tmp_path, change, match):
    (tmp_path / "task.toml").write_text(TASK.replace(*change, 1))
    with pytest.raises(ConfigError) as info:
        load_task(tmp_path / "task.toml")
    assert match in str(info.value) and str(info.value).startswith(str(tmp_path / "task.toml"))


def test_data_without_a_rig_is_refused_in_a_task(tmp_path):
    (tmp_path / "task.toml").write_text(TASK.split("[bearing]")[0])
    with pytest.raises(ConfigError, match=r"a \[data\] table needs a \[bearing\] table"):
        load_task(tmp_path / "task.toml")


def test_a_task_without_the_new_tables_is_unchanged():
    task = load_task("tasks/F1.toml")
    assert task.bearing is None and task.data_layout is None and task.read_kwargs() == {"layout": None, "geometry": None}


def test_data_spec_of_a_layout_file(tmp_path):
    (tmp_path / "layout.toml").write_text("[data]\nfs_hz = 1000\nh_column = 'x'\nv_column = 'y'\ninterval_s = 1\n")
    spec = load_data_spec(tmp_path / "layout.toml")
    assert spec.rig is None and spec.read_kwargs()["geometry"] is None
    spec = load_data_spec(tmp_path / "layout.toml", bearing="xjtu")
    assert spec.layout.rpm == 2100.0 and spec.read_kwargs()["geometry"] is get_bearing("xjtu")


def test_failure_check_says_where_the_record_passes_the_criterion():
    rig = dataclasses.replace(load_rig("femto"), failure_threshold_g=20.0)
    check = rig.failure_check(_record([1, 2, 21, 5, 30, 4]))
    assert check.threshold_g == 20.0 and check.first_over_min == pytest.approx(20.0 / 60.0)
    assert check.snapshots_over == 2 and check.end_peak_g == pytest.approx(4.0)
    assert check.life_min == pytest.approx(_record([1, 2, 21, 5, 30, 4]).life_min)
    never = rig.failure_check(_record([1, 2, 3]))
    assert never.first_over_min is None and never.snapshots_over == 0
    assert dataclasses.replace(rig, failure_threshold_g=None).failure_check(_record([50])) is None
