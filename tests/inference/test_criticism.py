"""Model criticism: checks, multiple testing, the decision rule, and hidden-effect recovery.

The hidden-effect tests simulate a life with an effect the base model lacks, its magnitude and
seed drawn inside the test from a fixed master seed, run ``diagnose`` and require the right
cause, the magnitude within 20 % and a gain beyond two standard errors; null data must give
``none``. The scenario (a crack of 150 um growing at 20 um/min for 34 min, 0.4 g noise) is one
where the base filter tracks the truth on null data; the effect is what varies.
"""

import json

import numpy as np
import pytest

from probrul.cli import main
from probrul.errors import ConfigError
from probrul.inference.calibrate import CalibrationConfig, calibrate, warmup_power
from probrul.inference.criticism import (
    CAUSES,
    CriticismConfig,
    Predictive,
    benjamini_hochberg,
    criticism_calibration,
    predictive,
    best_step,
    decide,
    gain,
    rivals,
    run_checks,
)
from probrul.pipeline.diagnose import diagnose
from probrul.pipeline.simulate import simulate_life
from probrul.data.record import write_npz

MASTER_SEED = 20261213
SCENARIO = dict(
    minutes=34,
    cadence_s=60,
    noise_g=0.4,
    n_samples=1280,  # 50 ms snapshots: half the simulation time of PRONOSTIA's 100 ms
    fixed={"initial_width_um": 150.0, "initial_depth_um": 13.0, "width_rate": [20.0, 20.0], "depth_rate": [15.0, 15.0]},
)
# The data come from the paper's rig, white noise and all, and the test says so.
FAST = dict(particles=80, ensemble=2, noise_g=(0.4, 0.4), rig="paper")


# --------------------------------------------------------------------------- statistics


def test_benjamini_hochberg_textbook_example():
    p = np.array([0.01, 0.04, 0.03, 0.005])
    # sorted 0.005, 0.01, 0.03, 0.04 -> p m / rank = 0.02, 0.02, 0.04, 0.04 (already monotone)
    np.testing.assert_allclose(benjamini_hochberg(p), [0.02, 0.04, 0.04, 0.02])
    assert benjamini_hochberg(np.array([0.9, 0.95])).max() <= 1.0


def _synthetic_predictive(rng, shift=0.0, n=25, names=None, replicates=400):
    from probrul.models.likelihood import summary_names

    names = names or summary_names("criticism_checks")
    mean = rng.normal(size=(n, len(names)))
    sd = np.full((n, len(names)), 0.3)
    draws = mean + sd * rng.standard_normal((replicates, n, len(names)))
    observed = mean + sd * rng.standard_normal((n, len(names)))
    observed[:, names.index("log_rms_v")] += shift
    return Predictive(names, np.arange(n, dtype=float), observed, mean, sd, draws)


def test_checks_are_calibrated_and_find_a_shift():
    rng = np.random.default_rng(0)
    p = np.concatenate([[c.p_value for c in run_checks(_synthetic_predictive(rng), alpha=0.05)] for _ in range(20)])
    assert 0.01 < np.mean(p < 0.05) < 0.12  # two-sided tail probabilities of correct data: ~ uniform
    assert np.mean(p) == pytest.approx(0.5, abs=0.08)
    shifted = {c.name: c for c in run_checks(_synthetic_predictive(rng, shift=0.5, replicates=4000), alpha=0.05)}
    assert shifted["mean:log_rms_v"].failed
    assert not shifted["mean:kurtosis_v"].failed
    lo, hi = shifted["mean:log_rms_v"].simulated_90
    assert not lo <= shifted["mean:log_rms_v"].observed <= hi


def _g(delta, se=5.0, fixed=("mean:x",), reduced=(), broken=(), unresolved=()):
    return {"delta_elpd": delta, "se": se, "checks_fixed": list(fixed), "checks_reduced": list(reduced),
            "checks_broken": list(broken), "checks_unresolved": list(unresolved)}


@pytest.mark.parametrize(
    "gains,step",
    [
        ({"slip": _g(50.0, fixed=())}, None),
        ({"slip": _g(50.0, fixed=(), reduced=("mean:x",))}, "slip"),
        ({"slip": _g(8.0, unresolved=("mean:y",))}, None),
        ({"slip": _g(8.0)}, "slip"),
        ({"slip": _g(-8.0)}, "slip"),
        ({"slip": _g(-12.0)}, None),
        ({"slip": _g(30.0), "inner_race": _g(60.0)}, "inner_race"),
        ({"slip": _g(30.0), "inner_race": _g(60.0, broken=["mean:y"])}, "slip"),
        ({"slip": _g(-5.0), "growth_change": _g(300.0, unresolved=("line:bpfo_order",))}, "slip"),
    ],
    ids=["removes-nothing", "reduced-counts", "gain-within-2se-leaving-a-misfit", "explains-all-within-2se",
         "explains-all-losing-under-2se", "explains-all-losing-over-2se", "largest-gain", "new-misfit-disqualifies",
         "fewest-misfits-left-first"],
)
def test_forward_step_rule(gains, step):
    assert best_step(gains, gain_se=2.0) == step


def test_steps_the_data_cannot_tell_from_the_kept_one_are_its_rivals():
    """Three steps remove the base's misfit: two score alike snapshot by snapshot (a rival of the
    kept one), the third 40 nats lower at every snapshot (no rival, though it gains over the base
    beyond 2 SE too); a step that leaves a misfit the kept one removes is no rival either."""
    from types import SimpleNamespace

    def fit(elpd, failing=()):
        checks = [SimpleNamespace(name=n, discrepancy=9.0 if n in failing else 0.1) for n in ("mean:x", "mean:y")]
        return SimpleNamespace(elpd_pointwise=np.asarray(elpd, float), failing=tuple(failing), checks=checks, informed=())

    rng = np.random.default_rng(0)
    base = fit(rng.normal(-100.0, 5.0, 40), failing=("mean:x",))
    wobble = rng.normal(0.0, 1.0, 40)
    fits = {"growth_change": fit(base.elpd_pointwise + 100.0 + wobble),
            "dormant_onset": fit(base.elpd_pointwise + 100.0 - wobble),
            "shaft_modulation": fit(base.elpd_pointwise + 60.0),
            "slip": fit(base.elpd_pointwise + 100.0, failing=("mean:x",))}
    gains = {name: gain(base, f) for name, f in fits.items()}
    chosen = best_step(gains, gain_se=2.0)
    assert chosen in ("growth_change", "dormant_onset")
    assert rivals(fits, gains, chosen, gain_se=2.0) == sorted({"growth_change", "dormant_onset"} - {chosen})


def test_decision_names_the_first_kept_step_of_an_adequate_model():
    assert decide((), ["slip"]) == "none"
    assert decide(("mean:x",), []) == "unexplained"
    assert decide(("mean:x",), ["growth_change", "slip"]) == "growth_change"
    # a selected model still failing 3 of 10 checks names nothing under a 90 % gate
    assert decide(("mean:x",), ["slip"], selected_failing=("a", "b", "c"), n_checks=10, adequacy=0.9) == "unexplained"
    assert decide(("mean:x",), ["slip"], selected_failing=("a",), n_checks=10, adequacy=0.9) == "slip"


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(calibration=CalibrationConfig()), "criticism needs"),
        (dict(extensions=("base",)), "not an extension"),
        (dict(extensions=("wobble",)), "unknown model"),
        (dict(alpha=1.5), "alpha"),
        (dict(replicates=10), "replicates"),
        (dict(line_replicates=5), "line_replicates"),
    ],
    ids=["calibration", "base", "unknown", "alpha", "replicates", "line-replicates"],
)
def test_bad_criticism_config(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        CriticismConfig(**kwargs)


def test_calibration_options_criticism_relies_on(tmp_path):
    life = simulate_life(minutes=12, fixed=SCENARIO["fixed"], seed=1, effects=["slip=0.05"])
    cfg = criticism_calibration(particles=6, ensemble=2, max_snapshots=12, model="slip", noise_g=(0.4, 0.4))
    cal = calibrate(life, cfg, progress=False)
    assert cal.extra["recorded"].shape[:3] == (12, 6, 2)
    assert cal.noise_g == (0.4, 0.4)
    assert cal.result.particles["slip_ratio"].shape == (12, 6)
    with pytest.raises(ConfigError, match="checkpoint"):
        calibrate(life, cfg, checkpoint_path=tmp_path / "x.ckpt", progress=False)
    assert warmup_power(cfg, 0) == pytest.approx(0.1) and warmup_power(cfg, 9) == 1.0
    assert warmup_power(CalibrationConfig(), 0) == 1.0
    for bad, match in ((dict(model="wobble"), "unknown model"), (dict(noise_g=(0.4,)), "noise_g"),
                       (dict(warmup_temper=0.0), "warmup_temper"), (dict(model_variance="x"), "model_variance")):
        with pytest.raises(ConfigError, match=match):
            CalibrationConfig(**bad)


def test_band_energies_and_shaft_lines_carry_the_drift_of_a_real_background():
    """``band_bias_sd`` widens the replicated band energies, ``shaft_bias_sd`` the shaft lines,
    and each only them: the persistent bias adds its variance to each replicate's mean."""
    life = simulate_life(minutes=14, fixed=SCENARIO["fixed"], seed=1)
    cal = calibrate(life, criticism_calibration(particles=6, ensemble=2, max_snapshots=14, noise_g=(0.4, 0.4),
                                                rig="paper"), progress=False)
    spread = {}
    for biases in ((None, None), (0.2, None), (None, 0.5)):
        pred = predictive(cal, life, replicates=2000, rng=np.random.default_rng(0), band_bias_sd=biases[0],
                          shaft_bias_sd=biases[1])
        spread[biases] = pred.draws.mean(axis=1).std(axis=0)  # of each replicate's mean over snapshots
    bands = np.array([n.startswith("bandlog_") for n in pred.names])
    shafts = np.array([n.startswith("shaft_") for n in pred.names])
    assert bands.sum() == 16 and shafts.sum() == 2
    for key, cols, bias in (((0.2, None), bands, 0.2), ((None, 0.5), shafts, 0.5)):
        gained = spread[key][cols] ** 2 - spread[None, None][cols] ** 2
        np.testing.assert_allclose(gained, bias**2 - 0.05**2, rtol=0.5)  # in place of bias_sd's 0.05^2
        np.testing.assert_allclose(spread[key][~cols], spread[None, None][~cols], rtol=1e-12)
    assert CriticismConfig().shaft_bias_sd == 0.5
    assert CriticismConfig().band_bias_sd == 0.2


# --------------------------------------------------------------------------- hidden effects


def _diagnose(effects, seed, fixed=None, **config):
    life = simulate_life(**{**SCENARIO, "fixed": {**SCENARIO["fixed"], **(fixed or {})}}, seed=seed, effects=effects)
    cfg = CriticismConfig(calibration=criticism_calibration(**FAST, seed=seed), **config)
    return life, diagnose(life, cfg, progress=False)


def _rng(test_index):
    return np.random.default_rng([MASTER_SEED, test_index])


def _assert_found(d, cause):
    assert d.misfits, "the base model should fail checks on data with a hidden effect"
    assert d.cause == cause, (d.cause, {n: (g["delta_elpd"], g["se"], d.candidates[n].failing) for n, g in d.gains.items()})
    gain = d.gains[cause]
    assert gain["delta_elpd"] > 2 * gain["se"] > 0
    assert set(gain["checks_fixed"]) | set(gain["checks_reduced"]) == {c.name for c in d.misfits}
    assert not gain["checks_broken"]
    out = d.to_json()
    assert out["cause"] == cause and out["extended_model"] == cause and out["gain"]["delta_elpd"] == gain["delta_elpd"]
    json.dumps(out)


@pytest.mark.slow
def test_null_data_gives_none():
    seed = int(_rng(0).integers(1 << 16))
    _, d = _diagnose([], seed, always_fit_extensions=False)
    assert d.cause == "none", [c.name for c in d.misfits]
    assert d.to_json()["misfits"] == [] and d.to_json()["gain"] is None


@pytest.mark.slow
def test_hidden_slip():
    rng = _rng(1)
    slip, seed = float(rng.uniform(0.02, 0.07)), int(rng.integers(1 << 16))
    _, d = _diagnose([f"slip={slip}"], seed)
    _assert_found(d, "slip")
    assert d.candidates["slip"].estimate["slip_ratio"] == pytest.approx(slip, rel=0.2)


@pytest.mark.slow
def test_hidden_inner_race_defect():
    rng = _rng(2)
    width, seed = float(rng.uniform(120.0, 180.0)), int(rng.integers(1 << 16))
    life, d = _diagnose(["inner_race=1"], seed, fixed={"initial_width_um": width})
    _assert_found(d, "inner_race")
    final = life.meta["truth"]["width_um"][-1]
    assert d.candidates["inner_race"].estimate["final_width_um"] == pytest.approx(final, rel=0.2)


@pytest.mark.slow
def test_hidden_extra_resonance():
    rng = _rng(3)
    f_n, zeta = float(np.exp(rng.uniform(np.log(2000.0), np.log(4500.0)))), float(rng.uniform(0.015, 0.04))
    seed = int(rng.integers(1 << 16))
    _, d = _diagnose([f"extra_resonance={f_n},{zeta}"], seed)
    _assert_found(d, "extra_resonance")
    assert d.candidates["extra_resonance"].estimate["resonance_hz"] == pytest.approx(f_n, rel=0.2)


@pytest.mark.slow
def test_hidden_growth_change():
    rng = _rng(4)
    tau, kappa = float(rng.uniform(16.0, 21.0)), float(rng.uniform(2.0, 3.0))
    seed = int(rng.integers(1 << 16))
    _, d = _diagnose([f"growth_change={tau},{kappa}"], seed)
    _assert_found(d, "growth_change")
    est = d.candidates["growth_change"].estimate
    assert est["growth_factor"] == pytest.approx(kappa, rel=0.2)
    assert est["change_time_min"] == pytest.approx(tau, rel=0.2)


# --------------------------------------------------------------------------- command line


def test_cli_simulate_effect_then_diagnose(tmp_path, capsys):
    data = tmp_path / "hidden.npz"
    assert main([
        "simulate", "--life", "--defect", "outer", "--minutes", "12", "--initial-width-um", "150", "--initial-depth-um", "13",
        "--width-rate", "20", "20", "--depth-rate", "15", "15", "--effect", "slip=0.05", "--seed", "3",
        "--out", str(data),
    ]) == 0
    out, js = tmp_path / "diag", tmp_path / "d.json"
    assert main([
        "diagnose", str(data), "--particles", "8", "--ensemble", "2", "--max-snapshots", "12", "--extensions",
        "slip", "--replicates", "200", "--noise-g", "0.4", "0.4", "--out", str(out), "--json", str(js),
    ]) == 0
    result = json.loads(js.read_text())
    assert {"misfits", "cause", "estimate", "gain", "base_model", "extended_model"} <= set(result)
    assert result["cause"] in CAUSES and result["base_model"] == "base"
    for m in result["misfits"]:
        assert {"check", "observed", "simulated_90", "p_value"} <= set(m) and len(m["simulated_90"]) == 2
    name = result["bearing"]
    report = (out / f"{name}.md").read_text()
    assert "Misfits of the base model" in report and "Benjamini-Hochberg" in report
    assert (out / name / "envelope.png").stat().st_size > 0 and (out / name / "trajectories.png").stat().st_size > 0
    assert name in capsys.readouterr().out


@pytest.mark.slow
def test_cli_diagnose_several_bearings_as_executor_units(tmp_path, capsys):
    """A folder of bearings: one unit each (report, figures, JSON last); a rerun skips them."""
    data = tmp_path / "data"
    for k in (1, 2):
        assert main(["simulate", "--life", "--defect", "outer", "--minutes", "12", "--initial-width-um", "150",
                     "--initial-depth-um", "13", "--seed", str(k), "--out", str(data / f"Bearing9_{k}.npz")]) == 0
    out = tmp_path / "diag"
    argv = ["diagnose", str(data), "--particles", "6", "--ensemble", "2", "--max-snapshots", "12", "--extensions",
            "slip", "--replicates", "100", "--noise-g", "0.4", "0.4", "--out", str(out), "--scheduler", "serial"]
    capsys.readouterr()
    assert main(argv) == 0
    printed, err = capsys.readouterr()
    assert "2 done" in err
    names = sorted(p.stem for p in out.glob("*.json"))  # the records' own ids (a simulated life's)
    assert len(names) == 2
    for name in names:
        result = json.loads((out / f"{name}.json").read_text())
        assert result["bearing"] == name and result["cause"] in CAUSES
        assert (out / f"{name}.md").is_file() and name in printed
    assert main(argv) == 0 and "0 done, 2 skipped" in capsys.readouterr().err
    assert main([*argv, "--json", str(tmp_path / "one.json")]) == 2
    assert "get a JSON each" in capsys.readouterr().err


@pytest.mark.parametrize(
    "argv,match",
    [
        (["simulate", "--life", "--defect", "outer", "--effect", "wobble=1"], "NAME=VALUE"),
        (["simulate", "--defect", "outer", "--effect", "slip=0.03"], "add --life"),
        (["simulate", "--life", "--defect", "outer", "--effect", "slip=0.03", "--effect", "slip=0.04"], "twice"),
    ],
    ids=["unknown-effect", "without-life", "twice"],
)
def test_cli_bad_effect_exits_2(tmp_path, capsys, argv, match):
    assert main([*argv, "--minutes", "3", "--out", str(tmp_path / "x.npz")]) == 2
    assert match in capsys.readouterr().err
    assert not (tmp_path / "x.npz").exists()


def test_cli_diagnose_missing_data_exits_2(tmp_path, capsys):
    assert main(["diagnose", str(tmp_path / "nope.npz"), "--out", str(tmp_path / "d")]) == 2
    assert "nope.npz" in capsys.readouterr().err


def test_cli_diagnose_linear_response_on_the_papers_rig_exits_2(tmp_path, capsys):
    life = simulate_life(minutes=12, fixed=SCENARIO["fixed"], seed=1)
    path = write_npz(life, tmp_path / "life.npz")
    out = tmp_path / "d"
    assert main(["diagnose", str(path), "--out", str(out), "--rig", "paper", "--response", "linear"]) == 2
    assert 'needs rig = "learned"' in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


def test_simulate_help_documents_every_effect(capsys):
    from probrul.models.extensions import EFFECTS

    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    text = capsys.readouterr().out
    assert all(f"{name}=" in text for name in EFFECTS)


def test_summary_table_of_several_diagnoses(tmp_path):
    from probrul.reports.criticism import summary_table

    rows = [
        {"bearing": "B1", "cause": "unexplained", "misfits": [{}, {}, {}], "candidates": {
            "slip": {"delta_elpd": 12.4, "se": 3.0, "checks_fixed": ["a"], "checks_reduced": ["b"], "checks_broken": ["c"]}}},
        {"bearing": "B2", "cause": "none", "misfits": [], "candidates": {}},
    ]
    paths = []
    for r in rows:
        paths.append(tmp_path / f"{r['bearing']}.json")
        paths[-1].write_text(json.dumps(r))
    table = summary_table(paths).splitlines()
    assert table[2] == "| B1 | `unexplained` | none | 3 | 3 | +12 (3); 2; `c` |"
    assert table[3] == "| B2 | `none` | none | 0 | 0 | not fitted |"


def test_rig_table_sets_the_two_rigs_side_by_side(tmp_path):
    from probrul.reports.criticism import rig_table

    def write(folder, failing, elpd):
        folder.mkdir(exist_ok=True)
        row = {"bearing": "B1", "misfits": [{}] * failing, "checks": [{}] * 31, "base_elpd": elpd}
        (folder / "B1.json").write_text(json.dumps(row))
        return folder / "B1.json"

    table = rig_table([write(tmp_path / "p", 27, -3000.0)], [write(tmp_path / "l", 20, -1000.0)]).splitlines()
    assert table[2] == "| B1 | 31 | 27 | 20 | -3000 | -1000 |"
