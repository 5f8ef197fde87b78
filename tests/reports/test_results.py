"""The results table from metrics.json files: means over seeds, degenerate tasks, verdicts."""

from pathlib import Path

import pytest

from probrul.pipeline.grid import Cell
from probrul.reports.results import markdown, summarize, write_results

BEARINGS = [{"bearing": "pronostia:Bearing2_1", "role": "test", "fpt_min": None, "snapshots": 0, "used": False}]


def _cell(task, variant, seed, rmse=None, degenerate=False):
    m = {"task": task, "variant": variant, "seed": seed, "bearings": BEARINGS, "degenerate": degenerate,
         "degenerate_reasons": ["test bearing: the FPT rule never fired"] if degenerate else [],
         "scored_snapshots": 0 if degenerate else 10, "metrics": None}
    if rmse is not None:
        m.update(metrics={"rmse": rmse, "mae": rmse, "picp": 0.9, "mean_interval_width": 0.3, "crps": 0.1},
                 trivial={"constant": {"rmse": 0.3, "mae": 0.25}, "mean_life": {"rmse": 0.4, "mae": 0.35}},
                 beats_trivial=rmse < 0.25, network={"iterations": 300})
    return Cell(task, variant, seed, Path("."), m)


def test_means_verdicts_and_degenerate_tasks():
    cells = [_cell("A", "full", 0, 0.1), _cell("A", "full", 1, 0.2), _cell("A", "V1", 0, 0.3),
             _cell("B", "full", 0, degenerate=True)]
    summary = summarize(cells)
    assert summary["A"]["variants"]["full"]["mean"][0] == pytest.approx(0.15)
    assert summary["A"]["variants"]["full"]["beats"] == 2 and summary["B"]["variants"] == {}
    text = markdown(summary, variants=["full", "V1"], seeds=[0, 1], command="probrul results")
    assert "| full | 0.150 ± 0.071 |" in text and "| V1 | 0.300 |" in text
    assert "Not run (grid cut to the time available): V1 seed 1." in text
    assert "**Degenerate task**" in text and "Nothing was trained: no score." in text
    assert "- A: full (physics) RMSE 0.150 against V1 (no physics) 0.300: physics helps here." in text
    assert "on 1 of 1 non-degenerate tasks (A), by more than the seeds' spread on 0 (none)" in text  # V1: one seed


def test_held_out_interval_is_stated_with_its_noise_and_the_picp_before_widening():
    cells = [_cell("A", "full", s, 0.2) for s in (0, 1)] + [_cell("A", "V1", 0, 0.3)]
    for cell, sd in zip(cells[:2], (0.1, 0.2)):
        cell.metrics["interval"] = {"method": "held_out_source", "noise_sd": sd,
                                    "held_out": [{"bearing": "pronostia:Bearing1_1", "test_rmse_without": 0.2 + sd},
                                                 {"bearing": "pronostia:Bearing1_2", "test_rmse_without": 0.5}],
                                    "posterior_metrics": {"rmse": 0.3, "picp": 0.4 + sd}}
    text = markdown(summarize(cells), variants=["full", "V1"], seeds=[0, 1], command="probrul results")
    assert "Intervals: held_out_source, posterior" in text  # V1 ran without (an older metrics.json)
    assert "- A full: RMSE 0.300 (before widening) (misses <= 0.1); PICP 0.900" in text  # not the widened 0.200
    assert ("- Test RMSE of full trained without each source (mean over seeds; 0.300 with all, before widening): "
            "Bearing1_1 0.350, Bearing1_2 0.500.") in text
    # the widened mean 0.200 would read as beating V1's 0.300; before widening they tie
    assert "full (physics) RMSE 0.300 against V1 (no physics) 0.300, both before widening: physics does not help" in text
    assert "full 0.150 (RMSE 0.300, PICP 0.55)" in text and "V1 0." not in text.split("Intervals:")[1].split("\n")[0]


def test_coverage_figure_only_where_intervals_were_widened(tmp_path):
    plain = [_cell("A", "full", 0, 0.2)]
    write_results(plain, tmp_path / "plain.md", variants=["full"], seeds=[0], command="probrul results")
    assert not (tmp_path / "plain-coverage.png").exists()
    widened = [_cell("A", "full", 0, 0.2)]
    widened[0].metrics["interval"] = {"method": "held_out_source", "noise_sd": 0.1, "held_out": [],
                                      "posterior_metrics": {"rmse": 0.3, "picp": 0.4}}
    path = write_results(widened, tmp_path / "wide.md", variants=["full"], seeds=[0], command="probrul results")
    assert (tmp_path / "wide-coverage.png").stat().st_size > 5_000
    assert "](wide-coverage.png)" in path.read_text()


def test_elapsed_input_is_stated_and_a_run_without_it_is_refitted(tmp_path):
    import json

    from probrul.pipeline.grid import _reusable

    cells = [_cell("A", "full", 0, 0.2), _cell("A", "full", 1, 0.2)]
    cells[0].metrics["network"]["elapsed_input"] = True
    assert "Elapsed time since FPT as an input: in some runs." in markdown(
        summarize(cells), variants=["full"], seeds=[0, 1], command="probrul results")
    cells[1].metrics["network"]["elapsed_input"] = True
    assert "Elapsed time since FPT as an input: yes." in markdown(
        summarize(cells), variants=["full"], seeds=[0, 1], command="probrul results")

    path = tmp_path / "metrics.json"
    path.write_text(json.dumps({"variant": "full", "seed": 0, "network": {"iterations": 300}}))  # older: no key
    assert _reusable(path, "full", 0, 300, None) is not None  # the flag not asked for: any run will do
    assert _reusable(path, "full", 0, 300, None, elapsed_input=False) is not None
    assert _reusable(path, "full", 0, 300, None, elapsed_input=True) is None


@pytest.mark.parametrize("scores, used, says", [
    ((0.5, 0.4), True, "; conformal (held-out CRPS 0.500 without, 0.400 with)"),
    ((0.5, 0.8), False, "; no conformal step (held-out CRPS 0.500 without, 0.800 with)"),
    (None, True, "; conformal ([stack] interval)"),
    (None, False, "; no conformal step ([stack] interval)"),
])
def test_each_lobo_stack_line_says_whether_the_conformal_step_was_taken_and_why(scores, used, says):
    from types import SimpleNamespace

    from probrul.reports.lobo import _conformal_note

    assert _conformal_note(SimpleNamespace(conformal_scores=scores, conformal_used=used)) == says


def test_lobo_scores_the_median_error_and_the_trivial_predictors_absolute_errors():
    """A bearing with an FPT at 100 min and its end at 200: at now = 150 (truth 0.5 of the life) draws
    with median 80 min err by +0.3, the constant 0.5 by 0, the mean-life rule (60 min after FPT,
    so 10 left) by 0.4; RMSE over two times is the root of the mean square."""
    import numpy as np

    from probrul.pipeline.lobo import _scores

    draws = np.array([[70.0, 20.0], [80.0, 30.0], [90.0, 40.0]])  # medians 80 and 30 min
    s = _scores("m", np.array([150.0, 175.0]), draws, 200.0, 100.0, 60.0, {}, None)
    from probrul.metrics import rmse

    np.testing.assert_allclose(s.r_median - s.r_true, [0.3, 0.05])
    np.testing.assert_allclose(s.crps_constant, [0.0, 0.25])
    np.testing.assert_allclose(s.crps_mean_life, [0.4, 0.25])
    np.testing.assert_allclose(s.r_mean_life, [0.1, 0.0])
    np.testing.assert_allclose(s.r_constant, [0.5, 0.5])
    assert rmse(s.r_true, s.r_median) == pytest.approx(np.sqrt((0.3**2 + 0.05**2) / 2))
    assert rmse(s.r_true, s.r_constant) == pytest.approx(np.sqrt(0.25**2 / 2))
