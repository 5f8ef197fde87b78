"""The learned rig on data probrul did not make: near-limit null cases of the independent
generator (an outer-race defect through modes probrul is not told, on real healthy PRONOSTIA
snapshots). The base model on the learned rig must fit them better than on the paper's rig, out
of sample (prequential ELPD, beyond two standard errors), and fail fewer checks."""

import numpy as np
import pytest

from probrul.data.readers import load_bearing
from probrul.inference.criticism import CriticismConfig, criticism_calibration, fit_model, gain
from tests.independent.generator import write_case

MASTER_SEED = 20261218


@pytest.mark.slow
@pytest.mark.parametrize("draw", [0, 1])
def test_learned_rig_fits_independent_nulls_better_than_the_papers(data_root, tmp_path, draw):
    seed = int(np.random.default_rng([MASTER_SEED, draw]).integers(1000))
    case = write_case(tmp_path, f"null_{seed}", effect="none", magnitude="hard", seed=seed, n_snapshots=40,
                      data_root=data_root)
    record = load_bearing(case.path)
    fits = {
        rig: fit_model(record, "base", CriticismConfig(calibration=criticism_calibration(rig=rig, particles=30),
                                                        replicates=500), progress=False)
        for rig in ("paper", "learned")
    }
    g = gain(fits["paper"], fits["learned"])
    assert g["delta_elpd"] > 2 * g["se"] > 0, (seed, g["delta_elpd"], g["se"])
    assert len(fits["learned"].failing) < len(fits["paper"].failing), (seed, fits["learned"].failing)


@pytest.mark.slow
def test_the_base_model_follows_a_clear_independent_null(data_root, tmp_path):
    """A clear outer-race null (the defect grows 80-fold out of the noise): the base model's
    linear response on the learned rig follows the RMS to the end and passes at least 90 % of
    the checks. The 5-DOF response at each particle's defect did not (27 of 31 failing, the
    simulated RMS flat at the healthy level, on the null of ``reports/criticism-independent.md``)."""
    seed = int(np.random.default_rng([MASTER_SEED, 2]).integers(1000))
    case = write_case(tmp_path, f"null_{seed}", effect="none", magnitude="clear", seed=seed, data_root=data_root)
    fit = fit_model(load_bearing(case.path), "base", CriticismConfig(replicates=1000), progress=False)
    assert len(fit.failing) <= 0.1 * len(fit.checks), (seed, fit.failing)
    cal = fit.calibration
    j = cal.summary_names.index("log_rms_v")
    simulated = np.exp(cal.result.log_weights[-1]) @ cal.result.predicted[-1, :, j]
    assert abs(simulated - cal.observed[-1, j]) < 0.25, (seed, simulated, cal.observed[-1, j])


@pytest.mark.slow
def test_a_clear_independent_slip_is_seen_by_the_lines_and_explained_by_the_slip_model(data_root, tmp_path):
    """A clear slipped outer-race train (the generator's, not probrul's simulator): the base
    model fails the comb-fundamental check, and the slip model, its prior located from the
    record's comb, removes every misfit of the base, breaks none and estimates the slip within
    20 %. The per-snapshot checks alone missed it (growth_change was named on the case of
    ``reports/criticism-independent.md`` before the line checks). Whether ``diagnose`` then names
    ``slip`` rests on the ELPD as well: on this draw the slip model scores 41 +- 10 nats below
    the base, more than the 2 SE a step that explains everything may lose (issue 14's note)."""
    from probrul.pipeline.diagnose import diagnose

    seed = int(np.random.default_rng([MASTER_SEED, 3]).integers(1000))
    case = write_case(tmp_path, f"slip_{seed}", effect="slip", magnitude="clear", seed=seed, data_root=data_root)
    config = CriticismConfig(calibration=criticism_calibration(particles=100), replicates=1000, max_steps=1,
                             extensions=("slip",))
    d = diagnose(load_bearing(case.path), config, progress=False)
    assert "line:bpfo_order" in d.base.failing, (seed, d.base.failing)
    g = d.gains["slip"]
    assert not g["checks_unresolved"] and not g["checks_broken"], (seed, g)
    assert d.candidates["slip"].estimate["slip_ratio"] == pytest.approx(case.truth["slip_ratio"], rel=0.2)
