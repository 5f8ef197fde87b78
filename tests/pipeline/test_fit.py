"""`probrul fit` end to end on a tiny simulated task: outputs, the calibration cache, variants,
dropped and degenerate bearings, and the CLI's exit status."""

import dataclasses
import json

import arviz as az
import numpy as np
import pytest
import torch

from probrul.cli import main
from probrul.config import load_task
from probrul.data.record import write_npz
from probrul.errors import ConfigError, ProbrulError
from probrul.pipeline import calibrate as calibrate_story
from probrul.pipeline.fit import fit_task
from probrul.pipeline.simulate import simulate_life

# crack width rates (um/min at 1 mm) of four 30-minute lives, one snapshot a minute
LIVES = {"Bearing1_1": 30.0, "Bearing1_2": 45.0, "Bearing1_3": 35.0, "Bearing2_1": 40.0}
FIXED_FPT = {"Bearing1_1": 8, "Bearing1_2": 10, "Bearing1_3": 8, "Bearing2_1": 12}  # minutes
DRAWS = 50  # posterior predictive draws (200 by default): each costs a guide draw and a forward pass
TINY = """
[calibration]
particles = 8
ensemble = 1
[network]
iterations = 20
batch_size = 32
image_size = 40
cnn_channels = [4, 8]
gru_hidden = 8
seq_len = 4
"""


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """The CPUs are shared: one torch thread is faster than two contending ones (module scope,
    and asked for by the module fixtures, so that it is in force before they run torch)."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory, one_thread):
    """PRONOSTIA-named simulated lives (snapshots of 40 ms, to be quick), and Bearing2_2: white
    noise, on which the FPT rule never fires."""
    root = tmp_path_factory.mktemp("data")
    for k, (name, rate) in enumerate(LIVES.items()):
        life = simulate_life(minutes=30, cadence_s=60, seed=k, n_samples=1024, fixed={
            "initial_width_um": 100.0, "initial_depth_um": 5.0, "width_rate": [rate, 60.0], "depth_rate": [10.0, 30.0]})
        write_npz(dataclasses.replace(life, dataset="PRONOSTIA", bearing=name), root / "femto" / f"{name}.npz")
    noise = np.random.default_rng(0).standard_normal((2, *life.h.shape)).astype(np.float32) * 0.4
    healthy = dataclasses.replace(life, dataset="PRONOSTIA", bearing="Bearing2_2", h=noise[0], v=noise[1])
    write_npz(healthy, root / "femto" / "Bearing2_2.npz")
    return root


def task_file(tmp_path, data_dir, *, variant="full", source=("Bearing1_1", "Bearing1_2"), test="Bearing2_1",
              fixed=FIXED_FPT, name="T"):
    path = tmp_path / f"{name}.toml"
    bearings = {*source, "Bearing1_3", test}
    fixed = "{ " + ", ".join(f'"{b}" = {m}' for b, m in fixed.items() if b in bearings) + " }"
    path.write_text(f"""
[task]
name = "{name}"
dataset = "pronostia"
data = "{data_dir}"
source = {json.dumps(list(source))}
adaptation = ["Bearing1_3"]
test = ["{test}"]
[fpt]
baseline_max_fraction = 0.5
fixed_min = {fixed}
[variant]
name = "{variant}"
""" + TINY)
    return path


@pytest.fixture(scope="module")
def full_run(tmp_path_factory, data_dir, one_thread):
    tmp = tmp_path_factory.mktemp("full")
    task = load_task(task_file(tmp, data_dir))
    return task, tmp / "cache", fit_task(task, tmp / "out", cache_dir=tmp / "cache", num_samples=DRAWS, progress=False)


@pytest.mark.slow
def test_outputs_exist_and_load(full_run):
    task, cache, result = full_run
    assert sorted(p.name for p in result.out_dir.iterdir()) == ["metrics.json", "predictions.nc", "rul.png"]
    idata = az.from_netcdf(result.predictions_path)
    n = result.metrics["scored_snapshots"]
    assert n == 19  # minutes 12..30 of the test life
    assert idata.posterior_predictive["rul"].shape == (1, DRAWS, n)
    truth = idata.observed_data["rul"].values
    assert truth[0] == 1.0 and truth[-1] == 0.0 and np.all(np.diff(truth) < 0)
    np.testing.assert_allclose(idata.observed_data["time_min"].values, np.arange(12.0, 31.0))
    assert result.figure_path.stat().st_size > 10_000


@pytest.mark.slow
def test_metrics_json_has_every_key(full_run):
    _, _, result = full_run
    m = json.loads(result.metrics_path.read_text())
    for key in ("task", "variant", "seed", "degenerate", "bearings", "metrics", "trivial", "beats_trivial",
                "physics_weights", "timings_s", "scored_snapshots", "test_fpt_min"):
        assert key in m, key
    assert m["degenerate"] is False and m["degenerate_reasons"] == [] and m["test_fpt_min"] == 12.0
    assert {b["bearing"]: (b["fpt_min"], b["snapshots"]) for b in m["bearings"]} == {
        "pronostia:Bearing1_1": (8.0, 23), "pronostia:Bearing1_2": (10.0, 21), "pronostia:Bearing1_3": (8.0, 23),
        "pronostia:Bearing2_1": (12.0, 19)}
    for key in ("rmse", "mae", "picp", "mean_interval_width", "crps"):
        assert np.isfinite(m["metrics"][key])
    assert set(m["trivial"]) == {"constant", "mean_life"}
    assert m["trivial"]["mean_life"]["mean_source_life_min"] == 21.0  # (22 + 20) / 2 minutes after FPT
    assert sum(m["physics_weights"].values()) == pytest.approx(1.0)
    assert m["network"]["in_channels"] == 2 and m["network"]["n_features"] == 32  # measured + simulated


@pytest.mark.slow
def test_second_run_reads_the_cache(full_run, tmp_path, monkeypatch):
    task, cache, first = full_run
    assert len(list((cache / "calibration").glob("*.nc"))) == 4  # every bearing, for the simulated inputs

    def no_calibration(*args, **kwargs):
        raise AssertionError("calibrate() ran although its result is cached")

    monkeypatch.setattr(calibrate_story, "calibrate", no_calibration)
    again = fit_task(task, tmp_path / "again", cache_dir=cache, num_samples=DRAWS, progress=False)
    assert all(c["cached"] for c in again.metrics["calibrations"].values())
    np.testing.assert_allclose(again.samples, first.samples, atol=1e-6)  # same seed, same numbers


@pytest.mark.slow
def test_extended_physics_model_is_calibrated_and_simulated(data_dir, tmp_path):
    """``[calibration] model`` selects an extension of probrul.models.extensions for the fit: its
    calibration carries the extension's sites and the simulated inputs pass its sensor path."""
    path = task_file(tmp_path, data_dir, variant="V2")
    path.write_text(path.read_text().replace("particles = 8", 'particles = 8\nmodel = "extra_resonance"'))
    result = fit_task(load_task(path), tmp_path / "out", cache_dir=tmp_path / "cache", num_samples=DRAWS,
                      progress=False)
    assert result.metrics["physics_model"] == "extra_resonance" and not result.degenerate
    idata = az.from_netcdf(next(iter(result.metrics["calibrations"].values()))["path"])
    assert idata.posterior.attrs["config_model"] == "extra_resonance"
    assert {"resonance_hz", "resonance_damping"} <= set(idata.posterior.data_vars)
    assert np.isfinite(result.metrics["metrics"]["rmse"])


def test_plain_variant_needs_no_calibration_and_drops_a_source_without_fpt(data_dir, tmp_path):
    """V1: no calibration written; Bearing2_2 (its FPT never fires) is dropped, with a warning."""
    path = task_file(tmp_path, data_dir, variant="V1", source=("Bearing1_1", "Bearing1_2", "Bearing2_2"))
    result = fit_task(load_task(path), tmp_path / "out", cache_dir=tmp_path / "cache", num_samples=DRAWS,
                      progress=False)
    assert not (tmp_path / "cache").exists()
    m = json.loads(result.metrics_path.read_text())
    assert m["variant"] == "V1" and m["degenerate"] is False
    dropped = [b for b in m["bearings"] if not b["used"]]
    assert [b["bearing"] for b in dropped] == ["pronostia:Bearing2_2"] and dropped[0]["fpt_min"] is None
    assert "never fired" in m["warnings"][0]
    assert m["physics_weights"] is None and m["network"]["in_channels"] == 1


def test_test_bearing_without_fpt_is_degenerate(data_dir, tmp_path):
    result = fit_task(load_task(task_file(tmp_path, data_dir, test="Bearing2_2")), tmp_path / "out",
                      cache_dir=tmp_path / "cache", progress=False)
    m = json.loads(result.metrics_path.read_text())
    assert m["degenerate"] is True and "never fired" in m["degenerate_reasons"][0]
    assert m["scored_snapshots"] == 0 and m["metrics"] is None and m["test_fpt_min"] is None
    assert [p.name for p in result.out_dir.iterdir()] == ["metrics.json"]
    assert not (tmp_path / "cache").exists()  # nothing to score, nothing calibrated


def test_short_test_life_is_scored_but_flagged_by_the_cli(data_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "cache"))
    path = task_file(tmp_path, data_dir, fixed={**FIXED_FPT, "Bearing2_1": 27})
    argv = ["fit", str(path), "--out", str(tmp_path / "out"), "--variant", "dann", "--seed", "4", "--json"]
    assert main(argv) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["variant"] == "dann" and row["seed"] == 4 and row["degenerate"] is True and row["scored"] == 4
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert "fewer than 6" in m["degenerate_reasons"][0]  # minutes 27..30, fewer than seq_len + 2
    assert np.isfinite(m["metrics"]["rmse"]) and not (tmp_path / "cache").exists()


@pytest.mark.slow
def test_held_out_source_interval_trains_without_each_source_and_widens(data_dir, tmp_path, monkeypatch, capsys):
    """`--interval held_out_source`: one training on all sources, then one without each source
    bearing (its labels unseen), and the test draws widened by the held-out error."""
    from probrul.pipeline import fit

    path = task_file(tmp_path, data_dir, variant="V1")
    plain = fit_task(load_task(path), tmp_path / "plain", num_samples=DRAWS, progress=False)
    seen, train = [], fit.train_prepared

    def recording(prepared, task, **kwargs):
        seen.append(sorted(len(r.rul) for r in prepared.regions))
        return train(prepared, task, **kwargs)

    monkeypatch.setattr(fit, "train_prepared", recording)
    assert main(["fit", str(path), "--out", str(tmp_path / "out"), "--interval", "held_out_source", "--json"]) == 0
    capsys.readouterr()
    assert seen == [[21, 23], [21], [23]]  # Bearing1_1 (23 snapshots) held out, then Bearing1_2 (21)
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    interval = m["interval"]
    assert interval["method"] == "held_out_source" and plain.metrics["interval"] == {"method": "posterior"}
    assert [r["bearing"] for r in interval["held_out"]] == ["pronostia:Bearing1_1", "pronostia:Bearing1_2"]
    assert all(r["rmse"] > 0 for r in interval["held_out"])
    # each held-out training also scored on the test bearing: a different net, a different RMSE
    without = [r["test_rmse_without"] for r in interval["held_out"]]
    assert all(np.isfinite(without)) and interval["posterior_metrics"]["rmse"] not in without and without[0] != without[1]
    assert interval["noise_sd"] > 0  # 20 iterations cannot fit a held-out life
    assert m["metrics"]["mean_interval_width"] > plain.metrics["metrics"]["mean_interval_width"]
    assert m["metrics"]["mean_interval_width"] > interval["posterior_metrics"]["mean_interval_width"]
    assert "interval calibration" in m["timings_s"]
    # --interval conformal: the same held-out predictions calibrate a conformal distribution instead
    assert main(["fit", str(path), "--out", str(tmp_path / "conf"), "--interval", "conformal", "--json"]) == 0
    capsys.readouterr()
    c = json.loads((tmp_path / "conf" / "metrics.json").read_text())
    assert c["interval"]["method"] == "conformal" and c["interval"]["n_calibration"] == 21 + 23
    assert [r["bearing"] for r in c["interval"]["held_out"]] == [r["bearing"] for r in interval["held_out"]]
    assert c["metrics"]["mean_interval_width"] != c["interval"]["posterior_metrics"]["mean_interval_width"]
    draws = az.from_netcdf(tmp_path / "conf" / "predictions.nc").posterior_predictive["rul"].values
    assert np.all((draws >= 0) & (draws <= 1))


def test_missing_data_exits_2_and_writes_nothing(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    path = task_file(tmp_path, tmp_path / "empty")
    assert main(["fit", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith("probrul: error: ") and "not under" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.slow
def test_results_grid_fits_resumes_and_tabulates(data_dir, tmp_path, capsys, monkeypatch):
    """`probrul results`: fits each cell once, then reads it; the table carries mean ± sd over
    seeds, the trivial rows, each bearing's FPT, and names the cells that were not run."""
    from probrul.pipeline import grid

    task = task_file(tmp_path, data_dir, variant="V1")
    runs, out = tmp_path / "runs", tmp_path / "results.md"
    argv = ["results", str(task), "--variants", "V1", "--seeds", "0", "1", "--runs", str(runs), "--out", str(out),
            "--scheduler", "serial"]
    assert main(argv) == 0
    first = {p: p.stat().st_mtime_ns for p in runs.glob("T/V1/seed*/metrics.json")}
    assert len(first) == 2
    table = out.stat().st_mtime_ns

    def no_fit(*args, **kwargs):
        raise ProbrulError("a cell with its metrics.json was fitted again")

    monkeypatch.setattr(grid, "fit_task", no_fit)
    # A third seed must be fitted and fails: named, the other cells kept, the table left as it was.
    assert main([*argv[:5], "0", "1", "2", *argv[7:]]) == 2
    err = capsys.readouterr().err
    assert "T V1 seed 2" in err and "fitted again" in err and "the table is not written" in err
    assert out.stat().st_mtime_ns == table and not (runs / "T" / "V1" / "seed2" / "metrics.json").exists()
    assert main(argv) == 0
    assert {p: p.stat().st_mtime_ns for p in runs.glob("T/V1/seed*/metrics.json")} == first
    seeds = [json.loads(p.read_text())["metrics"]["rmse"] for p in sorted(first)]
    text = out.read_text()
    assert f"| V1 | {np.mean(seeds):.3f} ± {np.std(seeds, ddof=1):.3f} |" in text
    assert "| trivial: constant |" in text and "Bearing2_1 (test, FPT 12.0 min, 19 snapshots)" in text
    assert "probrul results" in text and "--seeds 0 1" in text
    assert main([*argv[:3], "full,V1", *argv[4:], "--no-fit"]) == 0
    assert "Not run (grid cut to the time available): full seed 0, full seed 1." in out.read_text()
    assert main(["results", str(task), "--variants", "V9"]) == 2
    assert "--variants: unknown V9" in capsys.readouterr().err


@pytest.mark.slow
def test_phm2012_protocol_reads_nothing_after_truncation(data_dir, tmp_path, capsys):
    """`probrul phm2012` on a miniature protocol: Bearing1_3 cut at 20 of its 30 snapshots is
    predicted from Bearing1_1/1_2; changing its snapshots after the cut changes nothing (the
    whole-record calibration is read only before it); Bearing2_1, whose condition has no
    learning bearing with an FPT, falls back to the mean-life rule and says so."""
    import shutil

    from probrul.data.readers import load_bearing
    from probrul.pipeline.phm2012 import predict_protocol
    from probrul.reports.phm2012 import write_report

    protocol = {"Bearing1_3": (20, 600.0), "Bearing2_1": (None, 100.0)}
    learning = ("Bearing1_1", "Bearing1_2", "Bearing2_2")
    altered = tmp_path / "altered"
    shutil.copytree(data_dir, altered)
    rec = load_bearing(altered / "femto" / "Bearing1_3.npz")
    noise = np.random.default_rng(1).standard_normal(rec.h[20:].shape).astype(np.float32) * 5.0
    write_npz(dataclasses.replace(rec, h=np.concatenate([rec.h[:20], noise]), v=np.concatenate([rec.v[:20], noise])),
              altered / "femto" / "Bearing1_3.npz")
    preds = []
    for root in (data_dir, altered):
        template = dataclasses.replace(load_task(task_file(tmp_path, root, name=f"P{len(preds)}")), seed=0)
        preds.append(predict_protocol(template, protocol=protocol, learning_set=learning, cache_dir=tmp_path / "cache",
                                      progress=False))
    a, b = preds
    assert [p.bearing for p in a] == ["Bearing1_3", "Bearing2_1"]
    assert a[0].method == "bddn full" and a[0].learning == ("Bearing1_1", "Bearing1_2")
    assert a[0].t_now_s == 1200.0 and a[0].fpt_s == 480.0 and a[0].predicted_s >= 0
    assert a[0].predicted_s == b[0].predicted_s and a[0].interval_s == b[0].interval_s
    assert a[0].rms_rise == b[0].rms_rise and np.isfinite(a[0].rms_rise)
    assert a[0].mean_life_s == pytest.approx(60.0 * 22.0 - (1200.0 - 480.0))  # lives of 31 min: (23 + 21) / 2 after FPT
    assert a[0].learning_life_s == a[1].learning_life_s == pytest.approx(60.0 * 31.0)  # all three learning bearings
    assert a[0].life_s is None  # the simulated lives are all alike: no life model to say it
    # nothing to train on (Bearing2_2 never fires the FPT rule) and the simulated lives are all alike, so no
    # life model either: the mean-life rule, said so
    assert a[1].method == "mean-life rule" and "no life model" in a[1].note
    text = write_report(a, tmp_path / "phm.md", command="probrul phm2012", template=template).read_text()
    assert f"| Bearing1_3 | 20 | 1200 | 480 | {a[0].rms_rise:.2f} |" in text and "**Score**" in text
    assert "elapsed time since FPT as an input: no)" in text
    assert "Trivial strategies (issue 15) on the same 2 bearings" in text and "RUL = 0 0.0312" in text


@pytest.mark.slow
def test_elapsed_input_is_the_time_since_fpt_in_mean_source_lives(data_dir, tmp_path, monkeypatch, capsys):
    """`--elapsed-input`: every window's last column is the time since its bearing's FPT over the
    mean source life after FPT, the same clock as the mean-life rule, and the fit records it."""
    from probrul.config import override_task
    from probrul.pipeline.fit import mean_source_life, prepare_task

    path = task_file(tmp_path, data_dir, variant="V1")
    task = override_task(load_task(path), elapsed_input=True)
    prepared = prepare_task(task, progress=False)
    scale = mean_source_life(prepared.sources)
    assert scale == pytest.approx(np.mean([s.t_min[-1] - s.t_min[0] for s in prepared.sources]))
    test_features = prepared.test_inputs[0]
    np.testing.assert_allclose(test_features[:, -1, -1], (prepared.test.t_min - prepared.test.t_min[0]) / scale,
                               rtol=1e-6)
    for region, life in zip(prepared.regions, prepared.sources):
        assert region.features[0, -1, -1] == 0.0 and region.features[-1, -1, -1] == pytest.approx(
            (life.t_min[-1] - life.t_min[0]) / scale)

    monkeypatch.setenv("PROBRUL_CACHE", str(tmp_path / "cache"))
    assert main(["fit", str(path), "--out", str(tmp_path / "out"), "--elapsed-input", "--json"]) == 0
    capsys.readouterr()
    m = json.loads((tmp_path / "out" / "metrics.json").read_text())
    assert m["network"]["elapsed_input"] is True
    assert m["network"]["n_features"] == test_features.shape[2] - 1  # the GRU's features, without the clock


def test_without_source_is_the_task_that_never_had_that_source(data_dir, tmp_path):
    """The held-out interval's trainings see no trace of the held-out bearing: leaving a source
    out gives the inputs of a task file without it (ranking, min-max bounds, elapsed clock all
    refitted), and the held-out bearing is scaled as an unseen one."""
    from probrul.config import override_task
    from probrul.pipeline.fit import mean_source_life, prepare_task

    def prepared(**kwargs):
        task = override_task(load_task(task_file(tmp_path, data_dir, variant="V1", **kwargs)), elapsed_input=True)
        return task, prepare_task(task, progress=False)

    task, full = prepared()
    _, alone = prepared(source=("Bearing1_2",), name="alone")
    rest, held = full.without_source(0, task.network)
    assert [str(s.ref) for s in rest.sources] == ["pronostia:Bearing1_2"] and rest.weights is None
    for got, want in ((rest.regions[0].features, alone.regions[0].features), (rest.target[0], alone.target[0]),
                      (rest.target[1], alone.target[1]), (rest.test_inputs[0], alone.test_inputs[0])):
        np.testing.assert_array_equal(got, want)
    assert not np.array_equal(rest.test_inputs[0], full.test_inputs[0])  # the bounds moved with the sources
    held_life = full.sources[0]
    assert len(held.rul) == len(held_life.rul) and held.rul[0] == 1.0
    # its clock runs in units of the other source's life, so it may pass 1
    assert held.features[-1, -1, -1] == pytest.approx(
        (held_life.t_min[-1] - held_life.t_min[0]) / mean_source_life(rest.sources))
    with pytest.raises(ConfigError, match="none can be left out"):
        alone.without_source(0, task.network)


@pytest.mark.slow
def test_without_source_refits_the_eq28_weights(data_dir, tmp_path):
    """With three sources, leaving one out gives the eq. 28 weights of a task file without it:
    their standardisation and kernel bandwidth pool the remaining samples only, which is not the
    three-source weights renormalised."""
    from probrul.pipeline.fit import prepare_task

    fixed = {**FIXED_FPT, "Bearing2_2": 10}

    def prepared(source, name):
        task = load_task(task_file(tmp_path, data_dir, source=source, test="Bearing2_2", fixed=fixed, name=name))
        return task, prepare_task(task, cache_dir=tmp_path / "cache", progress=False)

    task, three = prepared(("Bearing1_1", "Bearing1_2", "Bearing2_1"), "three")
    _, two = prepared(("Bearing1_1", "Bearing2_1"), "two")
    rest, _ = three.without_source(1, task.network)
    np.testing.assert_allclose(rest.weights, two.weights, rtol=1e-12)
    renormalised = three.weights[[0, 2]] / three.weights[[0, 2]].sum()
    assert not np.allclose(renormalised, two.weights, rtol=1e-6)


@pytest.mark.parametrize("fpt, flagged", [(28, True), (26, False)], ids=["last-10-percent", "earlier"])
def test_test_fpt_in_the_last_tenth_of_life_is_flagged(data_dir, tmp_path, fpt, flagged):
    """A test bearing whose FPT falls after 90 % of its life (PRONOSTIA's Bearing2_1: 139.3 of
    151.8 min) is scored but flagged; as a source, or cut short by the PHM protocol, it is not."""
    from probrul.pipeline.fit import _life

    task = load_task(task_file(tmp_path, data_dir, fixed={**FIXED_FPT, "Bearing2_1": fpt}))
    ref = task.test[0]
    path = data_dir / "femto" / "Bearing2_1.npz"
    life = _life(ref, "test", path, task, min_snapshots=2)
    assert len(life.t_min) == 31 - fpt and life.used is not flagged
    assert (life.note is not None and "last 10% of the life" in life.note) is flagged
    assert _life(ref, "source", path, task, min_snapshots=2).used
    assert _life(ref, "test", path, task, min_snapshots=2, keep=30).used  # the protocol's truncation


def test_phm2012_methods_that_train_nothing_learn_from_every_learning_bearing(data_dir, tmp_path):
    """`probrul phm2012 --method life`: the life model takes every learning bearing, whatever its
    condition, where the network takes those of the test bearing's condition."""
    from probrul.pipeline.phm2012 import predict_protocol

    template = dataclasses.replace(load_task(task_file(tmp_path, data_dir, name="PL")), seed=0)
    learning = ("Bearing1_1", "Bearing1_2", "Bearing2_2")
    (p,) = predict_protocol(template, protocol={"Bearing1_3": (20, 600.0)}, learning_set=learning, method="life",
                            cache_dir=tmp_path / "cache", progress=False)
    assert p.learning == learning and p.t_now_s == 1200.0
    # the simulated lives are alike, so no life model can be fitted: the mean-life rule, said so
    assert (p.method, p.predicted_s >= 0) in {("life", True), ("mean-life rule", True)}
    assert p.method == "life" or "no life model" in p.note


@pytest.mark.slow
def test_a_fit_on_diagnoses_settings_calibrates_each_bearing_with_its_model_on_the_learned_rig(data_dir, tmp_path):
    """preset = "criticism" and a per-bearing model: the named bearing's calibration is its model's
    on the learned rig, the others the base's, and the fit trains on inputs simulated from them."""
    path = task_file(tmp_path, data_dir, variant="V2")
    path.write_text(path.read_text().replace("[calibration]\n", '[calibration]\npreset = "criticism"\n'
                                             'models = { "Bearing1_2" = "slip" }\n'))
    result = fit_task(load_task(path), tmp_path / "out", cache_dir=tmp_path / "cache", num_samples=DRAWS,
                      progress=False)
    assert result.metrics["physics_models"] == {"pronostia:Bearing1_2": "slip"} and not result.degenerate
    for name, entry in result.metrics["calibrations"].items():
        attrs = az.from_netcdf(entry["path"]).posterior.attrs
        assert attrs["config_rig"] == "learned"
        assert attrs["config_model"] == ("slip" if name == "pronostia:Bearing1_2" else "base")
    assert np.isfinite(result.metrics["metrics"]["rmse"])
