"""`probrul simulate` writes the shared layout, which every reader and command takes back."""

import json

import numpy as np
import pytest

from probrul.cli import main
from probrul.data.readers import load_bearing


def _json(capsys):
    return json.loads(capsys.readouterr().out)


def test_signal_round_trips_through_data_info(tmp_path, capsys):
    out = tmp_path / "outer.npz"
    argv = ["simulate", "--bearing", "xjtu", "--defect", "outer", "--stage", "spall", "--width-mm", "1.0",
            "--depth-um", "20", "--duration-s", "0.2", "--noise-g", "0.01", "--seed", "3", "--out", str(out)]
    assert main(argv) == 0
    capsys.readouterr()
    assert main(["data", "info", str(out), "--json"]) == 0
    info = _json(capsys)
    assert info["rpm"] == 2100.0 and info["load_n"] == 12000.0 and info["snapshots"] == 1
    record = load_bearing(out)
    assert record.h.shape == (1, 5120) and record.geometry.n_balls == 8
    assert np.std(record.v) > 0.1  # the spall signal, not just the noise
    assert main(argv) == 0  # same seed, same file contents
    assert np.array_equal(load_bearing(out).v, record.v)


def test_ball_defect_from_the_cli_rings_at_twice_bsf(tmp_path):
    from probrul.bearings import fault_frequencies
    from probrul.signal import envelope_spectrum, peak_frequency

    out = tmp_path / "ball.npz"
    assert main(["simulate", "--defect", "ball", "--width-mm", "0.5", "--depth-um", "20", "--duration-s", "0.5",
                 "--noise-g", "0.01", "--out", str(out)]) == 0
    record = load_bearing(out)
    freqs, spec = envelope_spectrum(record.v[0].astype(float), record.fs_hz)
    bsf = fault_frequencies(record.geometry, record.rpm).bsf
    # within 3 %: the cage-rate sidebands (2 BSF +- FTF) lie 6 % away and may be as strong
    assert peak_frequency(freqs, spec, 2 * bsf, rel_window=0.03) == pytest.approx(2 * bsf, rel=0.01)


def test_life_round_trips_and_keeps_the_truth(tmp_path, capsys):
    out = tmp_path / "life.npz"
    assert main(["simulate", "--life", "--minutes", "20", "--cadence-s", "120", "--defect", "inner",
                 "--initial-width-um", "100", "--initial-depth-um", "4", "--seed", "2", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["data", "info", str(out), "--json"]) == 0
    info = _json(capsys)
    assert info["snapshots"] == 11 and info["life_min"] == pytest.approx(22.0)
    truth = load_bearing(out).meta["truth"]
    assert truth["width_um"][0] == pytest.approx(100.0)
    assert np.all(np.diff(truth["width_um"]) > 0)


@pytest.mark.parametrize(
    "extra,match",
    [
        (["--defect", "outer"], "needs --width-mm"),
        (["--defect", "outer", "--width-mm", "1", "--depth-um", "5", "--rpm", "-1"], "rpm"),
        (["--defect", "outer", "--width-mm", "1", "--depth-um", "5", "--duration-s", "0"], "duration_s"),
        (["--life", "--defect", "none"], "needs a defect"),
        (["--life", "--defect", "outer", "--minutes", "-3"], "minutes"),
    ],
    ids=["no-size", "rpm", "duration", "life-healthy", "life-minutes"],
)
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, extra, match):
    out = tmp_path / "x.npz"
    assert main(["simulate", *extra, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1
    assert not out.exists()
