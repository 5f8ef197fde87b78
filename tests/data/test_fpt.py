"""Kurtosis first prediction time and its report."""

import json

import numpy as np
import pytest

from probrul.bearings import get_bearing
from probrul.cli import main
from probrul.data.fpt import FptRule, detect_fpt, fpt_results, fpt_rows
from probrul.data.record import BearingRecord, write_npz
from probrul.errors import ConfigError, DataError
from probrul.pipeline.fpt import fpt_report

N_SNAPSHOTS, N_SAMPLES = 300, 2560


def record(onset: int | None, *, channel: str = "h", seed: int = 0, bearing: str = "Bearing1_1") -> BearingRecord:
    """Gaussian noise (kurtosis 3); from snapshot ``onset`` on, one 8-sigma impulse every 128
    samples on ``channel`` (kurtosis about 17), like an outer-race spall's impacts."""
    rng = np.random.default_rng(seed)
    h = rng.normal(size=(N_SNAPSHOTS, N_SAMPLES)).astype(np.float32)
    v = rng.normal(size=(N_SNAPSHOTS, N_SAMPLES)).astype(np.float32)
    if onset is not None:
        (h if channel == "h" else v)[onset:, ::128] += 8.0
    return BearingRecord("PRONOSTIA", bearing, 1800.0, 4000.0, 25600.0, 10.0 * np.arange(N_SNAPSHOTS),
                         h, v, get_bearing("femto"))


def test_known_onset_found():
    result = detect_fpt(record(onset=200))
    assert result.fpt_snapshot == 200
    assert result.fpt_min == pytest.approx(200 * 10 / 60)
    assert result.life_min == pytest.approx(50.0) and result.rul_min == pytest.approx(50.0 - 200 / 6)
    assert result.lower < 3.0 < result.upper < 3.5  # the band brackets Gaussian kurtosis


@pytest.mark.parametrize("seed", [0, 1, 2], ids=["seed0", "seed1", "seed2"])
def test_healthy_record_never_fires(seed):
    result = detect_fpt(record(onset=None, seed=seed))
    assert result.fpt_snapshot is None and result.fpt_min is None and result.rul_min is None
    assert result.row()["status"] == "never"


def test_channel_choice():
    rec = record(onset=150, channel="v")
    assert detect_fpt(rec).fpt_snapshot is None
    assert detect_fpt(rec, FptRule(channel="v")).fpt_snapshot == 150


def test_isolated_spikes_do_not_fire():
    rec = record(onset=None)
    rec.h[150, ::128] += 8.0  # two impulsive snapshots: shorter than run_length = 3
    rec.h[152, ::128] += 8.0
    assert detect_fpt(rec).fpt_snapshot is None
    assert detect_fpt(rec, FptRule(run_length=1)).fpt_snapshot == 150


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"channel": "x"}, "channel must be 'h' or 'v'"),
        ({"baseline_snapshots": 5}, "baseline_snapshots must be an integer >= 10"),
        ({"baseline_max_fraction": 1.5}, r"baseline_max_fraction must be in \(0, 1\)"),
        ({"k_sigma": 0}, "k_sigma must be positive"),
        ({"run_length": 0}, "run_length must be an integer >= 1"),
    ],
    ids=["channel", "baseline", "fraction", "k_sigma", "run_length"],
)
def test_bad_rule(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        FptRule(**kwargs)


def test_too_short_record():
    rec = record(onset=None)
    short = BearingRecord(rec.dataset, "B", 1800.0, 4000.0, 25600.0, rec.t_s[:30], rec.h[:30], rec.v[:30], rec.geometry)
    with pytest.raises(DataError, match=r"B: 30 snapshots .* too few for the FPT rule"):
        detect_fpt(short)


def test_fpt_rows_and_cli(tmp_path, capsys):
    write_npz(record(onset=200), tmp_path / "a.npz")
    write_npz(record(onset=None, bearing="Bearing1_2"), tmp_path / "b.npz")
    rows = fpt_rows(tmp_path)
    assert [list(r)[:4] for r in rows] == [["bearing", "fpt_min", "fpt_snapshot", "life_min"]] * 2
    assert [(r["bearing"], r["fpt_snapshot"]) for r in rows] == [("Bearing1_1", 200), ("Bearing1_2", None)]
    assert main(["fpt", str(tmp_path), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == json.loads(json.dumps(rows))


def test_report(tmp_path, capsys):
    write_npz(record(onset=200), tmp_path / "data" / "a.npz")
    out = tmp_path / "reports" / "fpt.md"
    assert main(["fpt", str(tmp_path / "data"), "--report", str(out)]) == 0
    text = out.read_text()
    assert f"probrul fpt {tmp_path / 'data'} --report {out}" in text
    assert "| Bearing1_1 | 33.3 | 219.0 | -185.7 | 50.0 | 467.0 |" in text
    assert "![Bearing1_1](fpt/Bearing1_1.png)" in text and (out.parent / "fpt" / "Bearing1_1.png").stat().st_size > 0
    assert sorted(p.name for p in out.parent.iterdir()) == ["fpt", "fpt.md"]  # no temp files left
    assert "wrote" in capsys.readouterr().err


def test_report_without_plots_names_never(tmp_path):
    write_npz(record(onset=None, bearing="Bearing3_1"), tmp_path / "b.npz")
    fpt_report(tmp_path, tmp_path / "fpt.md", command="probrul fpt x --report y", plots=False)
    text = (tmp_path / "fpt.md").read_text()
    assert "| Bearing3_1 | never |" in text and "- Never fired: Bearing3_1." in text
    assert "Kurtosis over life" not in text


def test_report_sets_each_records_end_against_its_rigs_criterion(tmp_path):
    """PRONOSTIA's 20 g: a record that passes it at minute 20 and runs on to minute 50 is named,
    and the finding counts it as one the criterion did not end."""
    rec = record(onset=200)
    rec.h[120, 7] = 25.0
    write_npz(rec, tmp_path / "b.npz")
    fpt_report(tmp_path, tmp_path / "fpt.md", command="probrul fpt x --report y", plots=False)
    text = (tmp_path / "fpt.md").read_text()
    assert "## End of life against the rig's failure criterion" in text
    assert f"| Bearing1_1 | 20 | 20.0 | 1 | {rec.life_min:.1f} | {rec.life_min - 20.0:.1f} |" in text
    assert "- 0 of 1 records end within 5 min of first passing the criterion." in text


@pytest.mark.needs_data
def test_real_bearings_invariants(data_root):
    results = fpt_results(data_root / "femto")
    assert len(results) == 11
    for r in results:
        assert r.life_min > 0 and r.lower < r.upper
        if r.fpt_snapshot is not None:
            assert r.baseline_snapshots <= r.fpt_snapshot < len(r.kurtosis)
            assert 0 <= r.fpt_min < r.life_min
