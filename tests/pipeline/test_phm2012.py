import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.data.fpt import FptRule
from probrul.data.record import BearingRecord
from probrul.inference.phm2012 import RECENT_SNAPSHOTS, rms_rise


def _record(amplitude: np.ndarray) -> BearingRecord:
    """White noise of RMS ``amplitude`` (n_snapshots,) on h, unit RMS on v."""
    noise = np.random.default_rng(0).standard_normal((amplitude.size, 2560))
    noise /= np.sqrt(np.mean(noise**2, axis=1, keepdims=True))
    return BearingRecord(dataset="PRONOSTIA", bearing="Bearing1_3", rpm=1800.0, load_n=4000.0, fs_hz=25600.0,
                         t_s=10.0 * np.arange(amplitude.size), h=(noise * amplitude[:, None]).astype(np.float32),
                         v=noise.astype(np.float32), geometry=get_bearing("femto"))


def test_rms_rise_compares_the_last_given_snapshots_with_the_healthy_baseline():
    """RMS tripled over the last RECENT_SNAPSHOTS of 400 given: 3 on h, 1 on v (flat); snapshots
    after the given ones (RMS 10) change nothing; a flat given record gives 1."""
    amplitude = np.ones(500)
    amplitude[400 - RECENT_SNAPSHOTS : 400] = 3.0
    amplitude[400:] = 10.0
    record = _record(amplitude)
    assert rms_rise(record, 400, FptRule()) == pytest.approx(3.0, rel=1e-3)
    assert rms_rise(record, 400, FptRule(channel="v")) == pytest.approx(1.0, rel=1e-3)
    assert rms_rise(record, 400 - RECENT_SNAPSHOTS, FptRule()) == pytest.approx(1.0, rel=1e-3)


def test_every_protocol_bearing_has_its_truncation_count():
    """The challenge's full test set runs past truncation: each test bearing needs its count."""
    from probrul.inference.phm2012 import PROTOCOL

    assert len(PROTOCOL) == 11 and all(isinstance(given, int) and given > 0 for given, _ in PROTOCOL.values())


@pytest.mark.needs_data
def test_protocol_agrees_with_the_metadata_of_the_shared_files(data_root):
    import json

    from probrul.inference.phm2012 import PROTOCOL

    checked = 0
    for name, (given, actual) in PROTOCOL.items():
        path = data_root / "femto" / f"{name}.npz"
        if not path.is_file():
            continue
        meta = json.loads(str(np.load(path)["meta"]))
        assert (meta["n_snapshots_truncated_test_set"], meta["official_rul_s_at_truncation"]) == (given, actual), name
        checked += 1
    assert checked >= 1


def test_trivial_strategies_are_zero_the_mean_life_left_and_half_of_it():
    """RUL = 0 is 100 % early on every bearing (A = 0.5^5); the mean learning life minus now stops
    at 0 past it; half is half."""
    from probrul.inference.phm2012 import trivial_strategies
    from probrul.metrics import phm2012_score

    guesses = trivial_strategies(np.array([1000.0, 5000.0]), 3000.0)
    assert list(guesses) == ["RUL = 0", "mean learning life minus now", "half of that"]
    np.testing.assert_array_equal(guesses["mean learning life minus now"], [2000.0, 0.0])
    np.testing.assert_array_equal(guesses["half of that"], [1000.0, 0.0])
    assert phm2012_score(np.array([500.0, 80.0]), guesses["RUL = 0"]).score == pytest.approx(0.5**5)


def test_the_report_scores_the_trivial_strategies_on_its_own_bearings(tmp_path):
    """The report's line scores the trivial strategies on the bearings it has, and says whether
    probrul is above each: one exact prediction of two is above RUL = 0 but not above a rule
    that happens to be exact on both."""
    from probrul.config import load_task
    from probrul.pipeline.phm2012 import Prediction
    from probrul.reports.phm2012 import markdown

    kw = dict(given=10, fpt_s=None, learning=("Bearing1_1",), method="life given survival", median_s=None,
              interval_s=None, mean_life_s=0.0, rms_rise=1.0, learning_life_s=3000.0)
    # the learning bearings live 3000 s: half of what is left at 1000 s and 2000 s is 1000 s and 500 s
    preds = [Prediction(bearing="Bearing1_3", t_now_s=1000.0, actual_s=1000.0, predicted_s=1000.0, **kw),
             Prediction(bearing="Bearing1_4", t_now_s=2000.0, actual_s=500.0, predicted_s=5000.0, **kw)]
    task = tmp_path / "t.toml"
    task.write_text('[task]\nname = "t"\ndataset = "pronostia"\nsource = ["Bearing1_1"]\ntest = ["Bearing1_3"]\n')
    text = markdown(preds, command="probrul phm2012", template=load_task(task))
    line = next(row for row in text.splitlines() if row.startswith("Trivial strategies"))
    assert "on the same 2 bearings" in line and "living 3000 s" in line
    assert "RUL = 0 0.0312" in line and "half of that 1.0000" in line
    assert line.endswith("probrul is not above every one of them.")
    assert "life given survival alone" not in text  # no life prediction given: no column to score


def test_the_report_scores_the_life_given_survival_beside_every_prediction(tmp_path):
    """With a life-given-survival prediction on each bearing the table shows it and its A, and
    the score line gives its mean: exact on one bearing (A 1) and 100 % early on the other."""
    from probrul.config import load_task
    from probrul.pipeline.phm2012 import Prediction
    from probrul.reports.phm2012 import markdown

    kw = dict(given=10, fpt_s=None, learning=("Bearing1_1",), method="stack", median_s=None, interval_s=None,
              mean_life_s=0.0, rms_rise=1.0, learning_life_s=None)
    preds = [Prediction(bearing="Bearing1_3", t_now_s=1000.0, actual_s=1000.0, predicted_s=1000.0, life_s=1000.0, **kw),
             Prediction(bearing="Bearing1_4", t_now_s=2000.0, actual_s=500.0, predicted_s=500.0, life_s=0.0, **kw)]
    task = tmp_path / "t.toml"
    task.write_text('[task]\nname = "t"\ndataset = "pronostia"\nsource = ["Bearing1_1"]\ntest = ["Bearing1_3"]\n')
    text = markdown(preds, command="probrul phm2012", template=load_task(task))
    assert "| life given survival (s) | A life |" in text
    assert "| 0.031 | 1000 | 1.000 |" in text and "| 0.031 | 0 | 0.031 |" in text  # A rule, life, A life
    assert f"life given survival alone {(1.0 + 0.5**5) / 2:.4f}" in text
    assert "Trivial strategies" not in text  # no learning life given
