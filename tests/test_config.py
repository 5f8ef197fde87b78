"""Task TOML loading: every shipped task, the paper's Table V, and each kind of bad file."""

from pathlib import Path

import pytest

from probrul.config import BearingRef, check_task_data, load_task, require_task_data
from probrul.errors import ConfigError, DataError

TASKS = sorted((Path(__file__).resolve().parents[1] / "tasks").glob("*.toml"))
MINIMAL = """
[task]
name = "T"
dataset = "pronostia"
source = ["Bearing1_1"]
test = ["Bearing1_2"]
"""


def task_file(tmp_path: Path, extra: str = "", base: str = MINIMAL) -> Path:
    path = tmp_path / "T.toml"
    path.write_text(base + extra)
    return path


def test_all_paper_and_pronostia_tasks_exist():
    assert [p.stem for p in TASKS] == [*(f"A{i}" for i in range(1, 7)), *(f"B{i}" for i in range(1, 9)),
                                       *(f"F{i}" for i in range(1, 7))]


@pytest.mark.parametrize("path", TASKS, ids=[p.stem for p in TASKS])
def test_every_task_loads(path):
    task = load_task(path)
    assert task.name == path.stem and task.source and task.adaptation and task.test
    assert hash(task) == hash(load_task(path))  # frozen and hashable
    assert not set(task.test) & set(task.source + task.adaptation)
    assert task.network.learning_rate == 5e-4 and task.network.batch_size == 256  # Table IV
    assert task.calibration.particles == 100 and task.variant.name == "full"


SHIPPED = sorted(p for p in (Path(__file__).resolve().parents[1] / "tasks").glob("*/*.toml"))


@pytest.mark.parametrize("path", SHIPPED, ids=[f"{p.parent.name}/{p.stem}" for p in SHIPPED])
def test_every_shipped_task_in_a_subfolder_loads(path):
    """The task files of criticism, the learned rig, the FPT channel, prediction and the protocols."""
    task = load_task(path)
    assert task.source and task.test and hash(task) == hash(load_task(path))


def test_the_conformal_lobo_template_differs_from_its_base_in_the_stack_alone():
    import dataclasses

    base = load_task(Path(__file__).resolve().parents[1] / "tasks/predict/PRONOSTIA-1.toml")
    other = load_task(Path(__file__).resolve().parents[1] / "tasks/predict/PRONOSTIA-1-conformal.toml")
    assert base.stack.interval == "auto" and other.stack.interval == "conformal"
    assert dataclasses.replace(other, name=base.name, path=base.path, stack=base.stack) == base


@pytest.mark.parametrize("path", sorted(Path(__file__).resolve().parents[1].glob("tasks/learned/*.toml")),
                         ids=lambda p: p.stem)
def test_a_learned_task_calibrates_each_bearing_with_the_model_diagnose_kept_for_it(path):
    """Issue 14, item 6: tasks/learned/ follow reports/criticism/<bearing>.json (its extended
    model, "base" where no step was kept), so the RUL results rest on the verdicts reported."""
    import json

    reports = Path(__file__).resolve().parents[1] / "reports" / "criticism"
    task = load_task(path)
    for ref in (*task.source, *task.adaptation, *task.test):
        verdict = json.loads((reports / f"{ref.bearing}.json").read_text())
        assert task.calibration_of(ref).model == (verdict["extended_model"] or "base"), ref.bearing


def test_table_v_cross_dataset_task():
    task = load_task(TASKS[[p.stem for p in TASKS].index("B6")])
    assert [str(r) for r in task.source] == [f"pronostia:Bearing1_{n}" for n in range(1, 5)]
    assert task.adaptation == (BearingRef("xjtu", "Bearing2_4"),)
    assert task.test == (BearingRef("xjtu", "Bearing2_2"),)


def test_pronostia_tasks_find_their_data(data_root, monkeypatch):
    monkeypatch.setenv("PROBRUL_DATA", str(data_root))
    for path in TASKS:
        if path.stem.startswith("F"):
            assert check_task_data(load_task(path)) == [], path.stem


def test_defaults_and_overrides(tmp_path):
    task = load_task(task_file(tmp_path, base="seed = 7\n" + MINIMAL, extra="""
[calibration]
particles = 50
cadence_s = 30
[fpt]
k_sigma = 4
fixed_min = { "Bearing1_1" = 219 }
[network]
cnn_channels = [8, 16, 32]
[variant]
name = "V4"
[stack]
interval = "mixture"
"""))
    assert task.seed == 7 and task.calibration.seed == 7 and task.calibration.particles == 50
    assert task.calibration.cadence_s == 30.0 and isinstance(task.calibration.cadence_s, float)
    assert task.fpt.rule.k_sigma == 4.0 and task.fpt.fixed(BearingRef("pronostia", "Bearing1_1")) == 219.0
    assert task.fpt.fixed(BearingRef("pronostia", "Bearing1_2")) is None
    assert task.network.cnn_channels == (8, 16, 32) and task.stack.interval == "mixture"
    assert load_task(task_file(tmp_path)).stack.interval == "auto"
    assert task.variant.snr_db == 10.0 and task.variant.bias is None and task.variant.augment


def test_calibration_table_is_the_calibrate_config(tmp_path):
    """[calibration] builds the class calibrate() takes: its defaults, every key of it, no twin."""
    from probrul.inference.calibrate import CalibrationConfig

    plain = load_task(task_file(tmp_path))
    assert plain.calibration == CalibrationConfig()  # seed 0 = the file's default seed
    task = load_task(task_file(tmp_path, base="seed = 3\n" + MINIMAL,
                               extra="[calibration]\njump_rate = 0.02\nnoise_g = [0.4, 0.5]\n"))
    assert isinstance(task.calibration, CalibrationConfig)
    assert task.calibration.jump_rate == 0.02 and task.calibration.noise_g == (0.4, 0.5)
    assert task.calibration.seed == 3
    assert load_task(task_file(tmp_path, base="seed = 3\n" + MINIMAL, extra="[calibration]\nseed = 9\n")).calibration.seed == 9


def test_a_calibration_preset_is_overridden_by_the_tables_keys_and_models_go_per_bearing(tmp_path):
    """preset = "criticism" gives diagnose's settings (less its recorded summaries); a key of the
    table wins over the preset; models gives the bearings it names their own model."""
    from probrul.inference.criticism import criticism_calibration

    task = load_task(task_file(tmp_path, '[calibration]\npreset = "criticism"\nparticles = 40\n'
                                         'models = { "Bearing1_2" = "slip+growth_change" }\n'))
    assert task.calibration == criticism_calibration(particles=40, record_set=None)
    assert task.calibration.rig == "learned" and task.calibration.response == "linear"
    assert task.calibration_of(BearingRef("pronostia", "Bearing1_1")) == task.calibration
    assert task.calibration_of(BearingRef("pronostia", "Bearing1_2")).model == "slip+growth_change"
    assert load_task(task_file(tmp_path)).calibration_of(BearingRef("pronostia", "Bearing1_1")).model == "base"


def test_data_path_is_relative_to_the_task_file(tmp_path):
    base = MINIMAL.replace('name = "T"', 'name = "T"\ndata = "data"')
    assert load_task(task_file(tmp_path, base=base)).data_root() == tmp_path / "data"


def test_priors_are_checked_by_the_priors_module(tmp_path):
    ok = load_task(task_file(tmp_path, '[priors]\nwidth_rate = { dist = "LogNormal", loc = 3.0, scale = 0.5 }\n'))
    assert ok.priors["width_rate"]["dist"] == "LogNormal"
    with pytest.raises(ConfigError, match=r"T\.toml: \[priors\] unknown prior site 'width_rat'"):
        load_task(task_file(tmp_path, '[priors]\nwidth_rat = { dist = "LogNormal", loc = 3.0, scale = 0.5 }\n'))
    with pytest.raises(ConfigError, match="scale must be > 0"):
        load_task(task_file(tmp_path, '[priors]\nwidth_rate = { dist = "LogNormal", loc = 3.0, scale = -1 }\n'))


def test_extended_model_takes_its_own_priors(tmp_path):
    text = '[calibration]\nmodel = "extra_resonance"\n[priors]\nresonance_hz = { dist = "LogUniform", low = 2e3, high = 4e3 }\n'
    task = load_task(task_file(tmp_path, text))
    assert task.calibration.model == "extra_resonance"
    assert task.priors["resonance_hz"]["high"] == 4e3


@pytest.mark.parametrize(
    "extra, match",
    [
        ("[calibration]\npartciles = 10\n", r"T\.toml: unknown key 'partciles' in \[calibration\] \(did you mean 'particles'\?\)"),
        ("[calibraton]\n", r"unknown key 'calibraton' \(did you mean 'calibration'\?\)"),
        ("[network]\nlearning_rate = \"fast\"\n", r"\[network\] learning_rate must be a number, was str 'fast'"),
        ("[calibration]\nparticles = 1.5\n", r"particles must be an integer, was float 1.5"),
        ("[calibration]\nparticles = true\n", r"particles must be an integer, was bool"),
        ("[network]\ncnn_channels = 8\n", r"cnn_channels must be a list of integers"),
        ("[calibration]\nparticles = 0\n", r"\[calibration\] particles must be >= 2, was 0"),
        ("[calibration]\nensemble = 0\n", r"\[calibration\] ensemble must be positive"),
        ("[calibration]\nmax_snapshots = 10\n", r"\[calibration\] max_snapshots is not a task setting"),
        ("[calibration]\nlikelihood = \"l2\"\n", r"\[calibration\] likelihood must be one of"),
        ("[calibration]\nmodel = \"slipp\"\n", r"\[calibration\] unknown model 'slipp'; choose one of base, slip"),
        ("[calibration]\nmodel = \"slip\"\n[priors]\nresonance_hz = { dist = \"LogUniform\", low = 1e3, high = 5e3 }\n",
         r"\[priors\].*resonance_hz"),
        ("[calibration]\nsummary_set = \"rms\"\n", r"unknown summary set 'rms'"),
        ("[fpt]\nk_sigma = -1\n", r"\[fpt\] FptRule.k_sigma must be positive"),
        ("[fpt]\nfixed_min = { \"Bearing1_3\" = 5 }\n", r"not a bearing of this task"),
        ("[variant]\nname = \"V7\"\n", r"variant name must be one of full, V1"),
        ("[variant]\nname = \"V1\"\nsnr_db = 10\n", r"snr_db applies only to variants V4, V6"),
        ("[variant]\nname = \"V5\"\nbias = 2.0\n", r"bias must be in \(-1, 1\)"),
        ("[network]\nn_features = 40\n", r"n_features must be in 1..32"),
        ("[network]\ninterval = \"split\"\n", r"\[network\] interval must be one of 'posterior', 'held_out_source', 'conformal'"),
        ("[network]\nelapsed_input = \"yes\"\n", r"\[network\] elapsed_input must be true or false, was str 'yes'"),
        ("[task.x]\n", r"unknown key 'x' in \[task\]"),
        ("[calibration]\npreset = \"diagnose\"\n", r"\[calibration\] preset must be one of criticism"),
        ("[calibration]\nmodels = { \"Bearing1_3\" = \"slip\" }\n", r"models names pronostia:Bearing1_3, which is not"),
        ("[calibration]\nmodels = { \"Bearing1_1\" = \"slipp\" }\n", r"\[calibration\] models: .*slipp"),
        ("[calibration]\nmodels = \"slip\"\n", r"models must be a table like"),
        ("[stack]\ninterval = \"always\"\n", r"\[stack\] interval must be one of 'auto', 'conformal', 'mixture'"),
        ("[stack]\nintervals = \"auto\"\n", r"unknown key 'intervals' in \[stack\] \(did you mean 'interval'\?\)"),
    ],
    ids=["typo-key", "typo-section", "str-for-float", "float-for-int", "bool-for-int", "scalar-for-list",
         "range", "ensemble", "not-a-task-key", "likelihood", "model", "prior-of-another-model", "summary-set", "fpt-rule",
         "fixed-min-stranger", "variant", "variant-param", "bias-range", "n-features", "interval", "elapsed-input", "nested-unknown",
         "preset", "models-stranger", "models-unknown-model", "models-not-a-table", "stack-interval", "stack-typo"],
)
def test_bad_values(tmp_path, extra, match):
    with pytest.raises(ConfigError, match=match):
        load_task(task_file(tmp_path, extra))


@pytest.mark.parametrize(
    "task_table, match",
    [
        ('name = "T"\nsource = ["Bearing1_1"]\ntest = ["Bearing1_2"]', r"'Bearing1_1' names no dataset"),
        ('name = "T"\nsource = ["xjtu:Bearing4_1"]\ntest = ["xjtu:Bearing1_2"]', r"xjtu has Bearing1_1..1_5"),
        ('name = "T"\nsource = ["femto:Bearing1_1"]\ntest = ["xjtu:Bearing1_2"]', r"unknown dataset 'femto'"),
        ('name = "T"\nsource = ["B1_1"]\ntest = ["xjtu:Bearing1_2"]', r"must look like 'pronostia:Bearing1_1'"),
        ('name = "T"\ndataset = "pronostia"\nsource = ["Bearing1_1"]\ntest = ["Bearing1_1"]',
         r"pronostia:Bearing1_1 is listed in source and test"),
        ('name = "T"\ndataset = "pronostia"\nsource = []\ntest = ["Bearing1_1"]', r"source must list at least one"),
        ('name = "T"\ndataset = "pronostia"\ntest = ["Bearing1_1"]', r"missing required key\(s\) source"),
        ('name = "T"\ndataset = "ims"\nsource = ["Bearing1_1"]\ntest = ["Bearing1_2"]', r"dataset must be one of pronostia, xjtu"),
    ],
    ids=["no-dataset", "xjtu-range", "bad-dataset", "paper-id", "test-in-source", "empty-source",
         "missing-source", "task-dataset"],
)
def test_bad_bearings(tmp_path, task_table, match):
    with pytest.raises(ConfigError, match=match):
        load_task(task_file(tmp_path, base=f"[task]\n{task_table}\n"))


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match=r"nope\.toml: no such task file"):
        load_task(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match=r"T\.toml: not valid TOML"):
        load_task(task_file(tmp_path, base="[task\n"))
    with pytest.raises(ConfigError, match=r"T\.toml: no \[task\] table"):
        load_task(task_file(tmp_path, base="seed = 1\n"))
    with pytest.raises(ConfigError, match=r"T\.toml: \[calibration\] must be a table, was int 3"):
        load_task(task_file(tmp_path, base="calibration = 3\n" + MINIMAL))
    with pytest.raises(ConfigError, match=r"T\.toml: seed must be an integer"):
        load_task(task_file(tmp_path, base="seed = \"zero\"\n" + MINIMAL))


def test_missing_xjtu_data_says_where_to_put_it(tmp_path, monkeypatch):
    monkeypatch.setenv("PROBRUL_DATA", str(tmp_path / "root"))
    base = '[task]\nname = "X"\nsource = ["xjtu:Bearing1_1"]\ntest = ["xjtu:Bearing1_2", "pronostia:Bearing1_1"]\n'
    task = load_task(task_file(tmp_path, base=base))
    assert check_task_data(task) == list(task.bearings)
    with pytest.raises(DataError, match=r"3 bearing\(s\) of task X not under .*root: xjtu:Bearing1_1.*"
                                        r"<root>/xjtu/35Hz12kN/Bearing1_1/1\.csv.*PROBRUL_DATA=<root>"):
        require_task_data(task)
    # the native XJTU-SY layout, as unzipped one folder deeper, is found (only file names are read)
    for bearing in ("Bearing1_1", "Bearing1_2"):
        folder = tmp_path / "root" / "xjtu" / "XJTU-SY_Bearing_Datasets" / "35Hz12kN" / bearing
        folder.mkdir(parents=True)
        (folder / "1.csv").write_text("")
    assert check_task_data(task) == [BearingRef("pronostia", "Bearing1_1")]
