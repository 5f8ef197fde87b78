"""`probrul predict --method physics|life|stack` and the leave-one-bearing-out protocol at every
snapshot, on simulated lives (those of tests/pipeline/test_predict.py)."""

import dataclasses

import numpy as np
import pytest

from probrul.config import require_task_data
from probrul.errors import ConfigError
from probrul.pipeline.predict import predict_bearing
from probrul.pipeline.prognosis import PredictorPool
from tests.pipeline.test_predict import LIVES, _task, data_dir, junk_after, ref  # noqa: F401  (data_dir is a fixture)

SMALL_CALIBRATION = "\n[calibration]\nparticles = 30\nensemble = 2\n"


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _small(tmp_path, data_dir, **kwargs):  # noqa: F811
    if "Bearing2_2" in kwargs.get("source", ()):
        kwargs["adaptation"] = ()
    return _task(tmp_path, data_dir, extra=SMALL_CALIBRATION, **kwargs)


@pytest.mark.slow
def test_physics_prediction_reads_nothing_after_now(data_dir, tmp_path, cache):  # noqa: F811
    """The calibration of the whole record read at minute 20 is the record's up to 20: junk after
    it changes no draw."""
    task = _small(tmp_path, data_dir)
    first = predict_bearing(task, ref("Bearing1_3"), at_min=20.0, num_samples=60, method="physics", cache_dir=cache,
                            progress=False)
    assert first.method == "physics" and first.draws_min.shape == (60,) and np.all(first.draws_min >= 0)
    assert "simulated paths failed by the criterion" in first.note and first.fpt_min == 8
    assert "g of simulated peak, from the ends of life of 2 source(s)" in first.note

    altered = junk_after(tmp_path, data_dir, "Bearing1_3", 20)
    again = predict_bearing(dataclasses.replace(task, data=altered), ref("Bearing1_3"), at_min=20.0, num_samples=60,
                            method="physics", cache_dir=cache, progress=False)
    np.testing.assert_array_equal(again.draws_min, first.draws_min)


@pytest.mark.slow
def test_physics_fails_where_the_sources_simulated_peaks_ended(data_dir, tmp_path, cache):  # noqa: F811
    """Each path's criterion is one degrading source's simulated peak at its end of life, the
    sources on equal shares; Bearing2_2 (white noise, no FPT) gives none, and with no degrading
    source physics falls back on the rig's own criterion (PRONOSTIA's 20 g) and says so."""
    task = _small(tmp_path, data_dir)
    names = ("Bearing1_1", "Bearing1_2", "Bearing2_2")
    sources = tuple(map(ref, names))
    paths = require_task_data(dataclasses.replace(task, source=sources, adaptation=(), test=(ref("Bearing1_3"),)))
    pool = PredictorPool(task, paths, cache_dir=cache, num_samples=60, progress=False)
    criterion, what = pool.physics_criterion(ref("Bearing1_3"), sources)
    ends = [pool.end_peak_g(ref(n)) for n in names[:2]]
    assert criterion.shape == (60,) and sorted(np.unique(criterion)) == sorted(ends)
    assert [int(np.sum(criterion == e)) for e in ends] == [30, 30] and "from the ends of life of 2 source(s)" in what
    criterion, what = pool.physics_criterion(ref("Bearing1_3"), (ref("Bearing2_2"),))
    assert np.all(criterion == 20.0) and what == "no source degrades, so the rig's criterion of 20 g"


@pytest.mark.parametrize("method", ["trend", "level"])
def test_trend_and_level_predictions_read_nothing_after_now(data_dir, tmp_path, cache, method):  # noqa: F811
    """The trend reads the peaks since the FPT found by minute 20, the level the peaks up to
    minute 20, and only those."""
    task = _small(tmp_path, data_dir)
    kw = dict(at_min=20.0, num_samples=60, method=method, cache_dir=cache, progress=False)
    first = predict_bearing(task, ref("Bearing1_3"), **kw)
    assert first.method == method and first.fpt_min == 8 and first.note is None
    assert np.all(first.draws_min >= 0) and np.all(np.isfinite(first.draws_min))
    life = predict_bearing(task, ref("Bearing1_3"), **{**kw, "method": "life"})
    assert not np.array_equal(first.draws_min, life.draws_min)
    altered = junk_after(tmp_path, data_dir, "Bearing1_3", 20)
    again = predict_bearing(dataclasses.replace(task, data=altered), ref("Bearing1_3"), **kw)
    np.testing.assert_array_equal(again.draws_min, first.draws_min)


@pytest.mark.slow
def test_stack_is_weighed_and_made_conformal_on_the_sources(data_dir, tmp_path, cache):  # noqa: F811
    """Three sources, of which two have an FPT to be held out at."""
    task = _small(tmp_path, data_dir, source=("Bearing1_1", "Bearing1_2", "Bearing2_2"))
    p = predict_bearing(task, ref("Bearing1_3"), at_min=20.0, num_samples=60, method="stack", cache_dir=cache,
                        progress=False)
    assert p.method == "stack" and np.all(np.isfinite(p.draws_min)) and np.all(p.draws_min >= 0)
    assert "stack weights physics" in p.note and ", level " in p.note
    # Either way the note says what the held-out bearings chose.
    assert ("conformal on 2 held-out source bearing(s)" in p.note
            or "no conformal step: it did not lower the held-out CRPS" in p.note)
    life = predict_bearing(task, ref("Bearing1_3"), at_min=20.0, num_samples=60, method="life", cache_dir=cache,
                           progress=False)
    assert life.method == "life" and np.all(life.draws_min >= 0)


@pytest.mark.slow
@pytest.mark.parametrize("interval, says", [("conformal", "conformal on 2 held-out source bearing(s)"),
                                            ("mixture", 'no conformal step ([stack] interval = "mixture")')])
def test_the_stack_interval_forces_or_skips_the_conformal_step(data_dir, tmp_path, cache, interval, says):  # noqa: F811
    from probrul.config import StackConfig

    task = _small(tmp_path, data_dir, source=("Bearing1_1", "Bearing1_2", "Bearing2_2"))
    p = predict_bearing(dataclasses.replace(task, stack=StackConfig(interval)), ref("Bearing1_3"), at_min=20.0,
                        num_samples=60, method="stack", cache_dir=cache, progress=False)
    assert p.note.endswith(says) and np.all(np.isfinite(p.draws_min)) and np.all(p.draws_min >= 0)


def test_stacking_needs_three_sources(data_dir, tmp_path, cache):  # noqa: F811
    task = _small(tmp_path, data_dir)
    with pytest.raises(ConfigError, match="at least 3 source bearings, got 2"):
        predict_bearing(task, ref("Bearing1_3"), at_min=20.0, num_samples=20, method="stack", cache_dir=cache,
                        progress=False)


@pytest.mark.slow
def test_leave_one_bearing_out_at_every_snapshot(data_dir, tmp_path, cache, monkeypatch):  # noqa: F811
    """Each bearing with an FPT is scored at every calibrated snapshot after it, by physics, life,
    onset and stack; the white-noise bearing is listed as not scored; the report comes out of the
    CLI, which finds every unit done and reruns none."""
    from probrul.cli import main
    from probrul.pipeline import lobo as story

    task = _small(tmp_path, data_dir)
    rows = story.lobo(task, num_samples=40, cache_dir=cache, progress=False, scheduler="serial")
    by_name = {r.bearing: r for r in rows}
    assert not by_name["pronostia:Bearing2_2"].methods and "never fires" in by_name["pronostia:Bearing2_2"].note
    for name, (minutes, _) in LIVES.items():
        r = by_name[f"pronostia:{name}"]
        assert set(r.methods) == {"physics", "trend", "life", "onset", "level", "stack"}
        assert set(r.weights) == {"physics", "trend", "life", "onset", "level"}
        for s in r.methods.values():
            assert s.now_min.size == pytest.approx(r.end_min - r.fpt_min, abs=1.5)  # a snapshot a minute
            assert np.all((s.now_min > r.fpt_min) & (s.now_min < r.end_min)) and np.all(s.crps >= 0)
            np.testing.assert_allclose(s.true_min, r.end_min - s.now_min)
            np.testing.assert_allclose(s.r_median - s.r_true, (s.median_min - s.true_min) / (r.end_min - r.fpt_min))
            assert set(s.checkpoints) == {0.25, 0.5, 0.75} and np.all(s.width[0.5] <= s.width[0.95])
    assert sorted(p.name for p in cache.glob("lobo/*/physics/*")) == [f"{n}.npz" for n in sorted(LIVES)]

    def no_rerun(*args):
        raise AssertionError("a LOBO unit ran again although its output was kept")

    monkeypatch.setattr(story, "physics_unit", no_rerun)
    monkeypatch.setenv("PROBRUL_CACHE", str(cache))
    out = tmp_path / "lobo.md"
    assert main(["results", "--protocol", "lobo", str(task.path), "--methods", "life,stack", "--num-samples", "40",
                 "--out", str(out)]) == 0
    text = out.read_text()
    assert "| pronostia:Bearing1_3 |" in text and "**stack**:" in text and "of 3 scored bearings (4 in the root)" in text
    assert "| RMSE | MAE | RMSE 0.5 | RMSE mean-life |" in text and "| method | RMSE | MAE |" in text
    # each bearing's line says what its held-out bearings chose for the conformal step, and why
    assert "; conformal (held-out CRPS" in text or "; no conformal step (held-out CRPS" in text
    assert (tmp_path / "lobo-reliability.png").is_file()


@pytest.mark.slow
def test_leave_one_bearing_out_on_a_cluster_gives_the_serial_numbers(data_dir, tmp_path, cache):  # noqa: F811
    """Physics runs and calibrations on a LocalCluster of 2 workers (into a fresh cache) score
    every bearing exactly as in this process."""
    from probrul.pipeline.lobo import lobo

    task = _small(tmp_path, data_dir)
    kw = dict(methods=("physics", "stack"), num_samples=40, progress=False)
    serial = lobo(task, cache_dir=cache, scheduler="serial", **kw)
    fresh = tmp_path / "cache"
    on_cluster = lobo(task, cache_dir=fresh, scheduler="local", workers=2, **kw)
    assert len(list(fresh.glob("calibration/*.nc"))) == len(LIVES)
    assert [r.bearing for r in on_cluster] == [r.bearing for r in serial]
    for a, b in zip(serial, on_cluster):
        assert a.weights == b.weights and set(a.methods) == set(b.methods)
        for method, s in a.methods.items():
            for name in ("now_min", "median_min", "crps", "lower_min", "upper_min"):
                np.testing.assert_array_equal(getattr(b.methods[method], name), getattr(s, name), err_msg=name)


@pytest.mark.parametrize("n, onset", [(500, 300), (120, 80)])
def test_the_fpt_found_by_now_is_the_rules_on_the_record_so_far(tmp_path, n, onset):
    """`onset` reads the FPT of the record up to now only: on a long record (the whole record's
    baseline) and on a short one (its own, smaller baseline) it equals the rule run on the prefix."""
    from probrul.bearings import get_bearing
    from probrul.config import BearingRef, load_task
    from probrul.data.fpt import detect_fpt
    from probrul.data.record import BearingRecord, write_npz
    from probrul.pipeline.prognosis import PredictorPool

    rng = np.random.default_rng(0)
    h = rng.standard_normal((n, 256)).astype(np.float32)
    h[onset:, ::37] += 25.0  # impulses: kurtosis far out of the healthy band
    rec = BearingRecord("PRONOSTIA", "Bearing1_1", 1800.0, 4000.0, 25600.0, np.arange(n) * 10.0, h, h.copy(),
                        get_bearing("femto"), {})
    write_npz(rec, tmp_path / "femto" / "Bearing1_1.npz")
    path = tmp_path / "T.toml"
    path.write_text(f'[task]\nname = "T"\ndataset = "pronostia"\ndata = "{tmp_path}"\nsource = ["Bearing1_1"]\n'
                    'test = ["Bearing1_2"]\n')
    task = load_task(path)
    ref = BearingRef("pronostia", "Bearing1_1")
    pool = PredictorPool(task, {ref: tmp_path / "femto" / "Bearing1_1.npz"}, cache_dir=tmp_path, progress=False)
    for given in range(40, n + 1, 7):
        now = given * 10.0 / 60.0
        expected = detect_fpt(rec.head(given), task.fpt.rule).fpt_min if task.fpt.rule.can_judge(given) else None
        assert pool.fpt_by(ref, now) == expected, given
    assert pool.fpt_by(ref, n * 10.0 / 60.0) == pytest.approx(onset * 10.0 / 60.0)


@pytest.mark.parametrize("unit", ["physics_unit", "bddn_unit"])
def test_a_lobo_unit_refuses_to_run_other_code_than_the_command_planned(tmp_path, unit):
    """A worker whose probrul differs would file its output under the planner's key: it says so first."""
    from probrul.config import BearingRef, load_task
    from probrul.pipeline import lobo as story

    task = load_task("tasks/predict/PRONOSTIA-1.toml")
    ref = BearingRef("pronostia", "Bearing1_3")
    args = {"physics_unit": (task, ref, tmp_path / "missing.npz"), "bddn_unit": (task, ref, 10.0)}[unit]
    with pytest.raises(ConfigError, match="install the same probrul on every worker"):
        getattr(story, unit)(*args, 40, tmp_path, "0" * 64, tmp_path / "out.npz")
    assert not (tmp_path / "out.npz").exists()


def test_the_lobo_units_are_shared_by_templates_that_differ_in_name_or_stack_alone(tmp_path):
    """tasks/predict/PRONOSTIA-1-conformal.toml reuses PRONOSTIA-1's units; any other setting does not."""
    from probrul.config import StackConfig
    from probrul.pipeline.lobo import lobo_dir

    path = tmp_path / "b.npz"
    path.write_bytes(b"record")
    base = _task(tmp_path, tmp_path)
    paths = {ref("Bearing1_1"): path}
    key = lobo_dir(base, paths, 40, tmp_path)
    same = dataclasses.replace(base, name="other", path=tmp_path / "other.toml", stack=StackConfig("conformal"))
    assert lobo_dir(same, paths, 40, tmp_path) == key
    assert lobo_dir(dataclasses.replace(base, seed=1), paths, 40, tmp_path) != key
    assert lobo_dir(base, paths, 41, tmp_path) != key
