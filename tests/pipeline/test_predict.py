"""`probrul predict`: a bearing in service, its record up to --at, and its RUL."""

import dataclasses
import json

import numpy as np
import pytest
import torch

from probrul.config import BearingRef, load_task
from probrul.data.readers import load_bearing
from probrul.data.record import write_npz
from probrul.errors import ConfigError, DataError
from probrul.inference.decision import Loss
from probrul.pipeline.predict import predict, predict_bearing
from probrul.pipeline.simulate import simulate_life

# (life in minutes, crack width rate in um/min at 1 mm) of the simulated lives
LIVES = {"Bearing1_1": (30, 30.0), "Bearing1_2": (40, 45.0), "Bearing1_3": (35, 35.0)}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    """Simulated PRONOSTIA-named lives (40 ms snapshots), and Bearing2_2: white noise, no FPT."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("data")
    for k, (name, (minutes, rate)) in enumerate(LIVES.items()):
        life = simulate_life(minutes=minutes, cadence_s=60, seed=k, n_samples=1024, fixed={
            "initial_width_um": 100.0, "initial_depth_um": 5.0, "width_rate": [rate, 60.0], "depth_rate": [10.0, 30.0]})
        write_npz(dataclasses.replace(life, dataset="PRONOSTIA", bearing=name), root / "femto" / f"{name}.npz")
    noise = np.random.default_rng(0).standard_normal((2, *life.h.shape)).astype(np.float32) * 0.4
    write_npz(dataclasses.replace(life, dataset="PRONOSTIA", bearing="Bearing2_2", h=noise[0], v=noise[1]),
              root / "femto" / "Bearing2_2.npz")
    yield root
    torch.set_num_threads(n)


def _task(tmp_path, data_dir, *, source=("Bearing1_1", "Bearing1_2"), test="Bearing1_3", adaptation=("Bearing2_2",),
          extra=""):
    path = tmp_path / "T.toml"
    path.write_text(f"""
[task]
name = "T"
dataset = "pronostia"
data = "{data_dir}"
source = {json.dumps(list(source))}
adaptation = {json.dumps(list(adaptation))}
test = ["{test}"]
[fpt]
baseline_max_fraction = 0.5
fixed_min = {{ "Bearing1_1" = 8, "Bearing1_2" = 10, "Bearing1_3" = 8 }}
[variant]
name = "V1"
[network]
iterations = 15
batch_size = 32
image_size = 40
cnn_channels = [4, 8]
gru_hidden = 8
seq_len = 4
{extra}""")
    return load_task(path)


def ref(name: str) -> BearingRef:
    return BearingRef("pronostia", name)


def junk_after(tmp_path, data_dir, bearing: str, keep: int):
    """A copy of the data root whose ``bearing`` has loud white noise after its first ``keep`` snapshots."""
    altered = tmp_path / "altered"
    (altered / "femto").mkdir(parents=True)
    for p in (data_dir / "femto").glob("*.npz"):
        rec = load_bearing(p)
        if rec.bearing == bearing:
            junk = np.random.default_rng(1).standard_normal(rec.h[keep:].shape).astype(np.float32) * 9.0
            rec = dataclasses.replace(rec, h=np.concatenate([rec.h[:keep], junk]),
                                      v=np.concatenate([rec.v[:keep], junk]))
        write_npz(rec, altered / "femto" / p.name)
    return altered


@pytest.mark.slow
def test_prediction_reads_nothing_after_at(data_dir, tmp_path):
    """A degraded bearing predicted by the network at minute 20; altering its snapshots after
    minute 20 changes nothing; JSON and PNG are written."""
    task = _task(tmp_path, data_dir)
    first, json_path, png = predict(task, ref("Bearing1_3"), tmp_path / "out", at_min=20.0, num_samples=40,
                                    progress=False, loss=Loss.parse("late-costs=4"))
    assert first.method == "bddn V1" and first.given == 20 and first.fpt_min == 8
    assert first.now_min == pytest.approx(20.0) and np.all(first.draws_min >= 0)
    assert first.interval_min[0] <= first.median_min <= first.interval_min[1]
    assert first.point_min <= first.median_min  # late predictions cost 4 times as much: predict early
    row = json.loads(json_path.read_text())
    assert row["rul_min"] == pytest.approx(first.point_min) and len(row["draws_min"]) == 40 and png.stat().st_size > 0

    altered = junk_after(tmp_path, data_dir, "Bearing1_3", 20)
    again = predict_bearing(dataclasses.replace(task, data=altered), ref("Bearing1_3"), at_min=20.0, num_samples=40,
                            progress=False, loss=Loss.parse("late-costs=4"))
    np.testing.assert_allclose(again.draws_min, first.draws_min)


def test_no_degradation_yet_gives_the_life_given_survival(data_dir, tmp_path):
    """White noise never fires the FPT rule: the RUL comes from the sources' lives given survival,
    and a bearing that has survived longer has less left."""
    task = _task(tmp_path, data_dir)
    early = predict_bearing(task, ref("Bearing2_2"), at_min=20.0, num_samples=400, progress=False)
    late = predict_bearing(task, ref("Bearing2_2"), at_min=34.0, num_samples=400, progress=False)
    assert early.method == late.method == "life given survival" and early.fpt_min is None
    assert "no FPT yet" in early.note and np.all(early.draws_min >= 0)
    assert late.median_min < early.median_min


def test_a_source_bearing_is_left_out_of_its_own_training(data_dir, tmp_path):
    task = _task(tmp_path, data_dir, source=("Bearing1_1", "Bearing1_3"), test="Bearing1_2")
    p = predict_bearing(task, ref("Bearing1_3"), at_min=20.0, num_samples=20, progress=False)
    assert p.sources == ("pronostia:Bearing1_1",) and "left out of its training" in p.note


@pytest.mark.parametrize("at, error, match", [
    (50.0, ConfigError, "outside the record"),
    (-1.0, ConfigError, "outside the record"),
    (3.0, DataError, "fewer than a window"),
])
def test_bad_times(data_dir, tmp_path, at, error, match):
    with pytest.raises(error, match=match):
        predict_bearing(_task(tmp_path, data_dir), ref("Bearing1_3"), at_min=at, progress=False)


@pytest.mark.parametrize("argv, match", [
    (["--at", "500"], "--at 500 min lies outside the record"),
    (["--at", "3"], "fewer than a window"),
    (["--loss", "late-costs=0"], "--loss late-costs=K needs a positive number"),
    (["--loss", "squared"], "--loss must be one of"),
])
def test_bad_input_through_the_cli_is_one_line_and_exit_2(data_dir, tmp_path, capsys, argv, match):
    from probrul.cli import main

    task = _task(tmp_path, data_dir).path
    out = tmp_path / "out"
    assert main(["predict", "Bearing1_3", "--task", str(task), "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1 and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_cli_prints_the_prediction_as_json(data_dir, tmp_path, capsys):
    from probrul.cli import main

    task = _task(tmp_path, data_dir).path
    assert main(["predict", "Bearing2_2", "--task", str(task), "--at", "20", "--out", str(tmp_path / "o"),
                 "--json"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["method"] == "life given survival" and row["rul_min"] > 0 and row["given_snapshots"] == 20
    assert (tmp_path / "o" / "rul.png").is_file()


@pytest.mark.slow
def test_leave_one_bearing_out_scores_the_network_at_its_checkpoints(data_dir, tmp_path, monkeypatch):
    """`probrul results --protocol lobo --methods bddn`: each bearing with an FPT predicted from the
    others by the network at 25, 50 and 75 % of its post-FPT life; the white-noise bearing is
    listed as not scored."""
    from probrul.cli import main
    from probrul.pipeline.lobo import lobo

    task = _task(tmp_path, data_dir)
    small = dataclasses.replace(task, network=dataclasses.replace(task.network, iterations=5))
    rows = lobo(small, methods=("bddn",), num_samples=30, cache_dir=tmp_path / "cache", progress=False,
                scheduler="serial")
    by_name = {r.bearing: r for r in rows}
    assert set(by_name) == {f"pronostia:{b}" for b in ("Bearing1_1", "Bearing1_2", "Bearing1_3", "Bearing2_2")}
    assert not by_name["pronostia:Bearing2_2"].methods and "never fires" in by_name["pronostia:Bearing2_2"].note
    for name in LIVES:
        r = by_name[f"pronostia:{name}"]
        s = r.methods["bddn"]
        assert s.checkpoints == {0.25: 0, 0.5: 1, 0.75: 2}
        np.testing.assert_allclose(s.now_min, r.fpt_min + (r.end_min - r.fpt_min) * np.array([0.25, 0.5, 0.75]),
                                   atol=1.0)
        np.testing.assert_allclose(s.true_min, r.end_min - s.now_min)
        assert np.all(s.crps >= 0) and set(s.covered) == {0.5, 0.8, 0.9, 0.95} and np.all(s.width[0.5] <= s.width[0.95])
    # the features kept across its trainings change no number: the last checkpoint, predicted afresh
    last = by_name["pronostia:Bearing1_3"].methods["bddn"]
    others = tuple(ref(b) for b in ("Bearing1_1", "Bearing1_2", "Bearing2_2"))
    alone = predict_bearing(dataclasses.replace(small, source=others), ref("Bearing1_3"), at_min=float(last.now_min[-1]),
                            num_samples=30, progress=False)
    assert np.median(alone.draws_min) == pytest.approx(last.median_min[-1])
    out = tmp_path / "lobo.md"
    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "cache"))  # its trainings are kept there: none runs again
    assert main(["results", "--protocol", "lobo", str(task.path), "--methods", "bddn", "--iterations", "5",
                 "--num-samples", "30", "--out", str(out)]) == 0
    assert len(list((tmp_path / "cache").glob("lobo/*/bddn/*.npz"))) == 9
    text = out.read_text()
    assert "| pronostia:Bearing1_3 |" in text and "of 3 scored bearings (4 in the root)" in text
    assert (tmp_path / "lobo-reliability.png").is_file()
