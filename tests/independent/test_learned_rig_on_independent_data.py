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
def test_a_clear_independent_slip_is_seen_by_the_lines_and_located_by_the_slip_model(data_root, tmp_path):
    """A clear slipped outer-race train (the generator's, not probrul's simulator): the base
    model fails the comb-fundamental check, and the slip model, its prior located from the
    record's comb, estimates the slip within 20 %. The per-snapshot checks alone missed it
    (growth_change was named on the case of ``reports/criticism-independent.md`` before the line
    checks). Held where the record's lines put it, the slip model also passes the comb check.
    Whether it wins the ELPD is the filter's on this draw: at these 100 particles it removes every
    misfit and loses 34 +- 14 nats (192 +- 79 before the defect size was floored and the slip held,
    the comb check still failing; README, issue 14)."""
    seed = int(np.random.default_rng([MASTER_SEED, 3]).integers(1000))
    case = write_case(tmp_path, f"slip_{seed}", effect="slip", magnitude="clear", seed=seed, data_root=data_root)
    config = CriticismConfig(calibration=criticism_calibration(particles=100), replicates=1000)
    record = load_bearing(case.path)
    base = fit_model(record, "base", config, progress=False)
    assert "line:bpfo_order" in base.failing, (seed, base.failing)
    slip = fit_model(record, "slip", config, progress=False)
    assert slip.estimate["slip_ratio"] == pytest.approx(case.truth["slip_ratio"], rel=0.2)
    assert "line:bpfo_order" not in slip.failing, slip.failing


@pytest.mark.slow
def test_a_floored_defect_size_keeps_filters_of_any_seed_on_the_track(data_root, tmp_path):
    """Three filters of 100 particles (calibration seeds 0-2) on each of two clear independent
    nulls: with the defect size's spread floored in the kernel (``size_log_sd_floor``, the
    criticism's 0.2) the worst filter of each null scores at least 200 nats better than without
    the floor, and their ELPDs lie closer together. Without it a cloud that narrowed while the
    defect was invisible cannot catch the rise (on these nulls: one filter 5500 nats low,
    another 200). The floor narrows the seed's part; it does not remove it (on the first null
    one floored filter of three still lags the rise, 650 nats below the others)."""
    for draw in (4, 5):
        seed = int(np.random.default_rng([MASTER_SEED, draw]).integers(1000))
        case = write_case(tmp_path, f"null_{seed}", effect="none", magnitude="clear", seed=seed, data_root=data_root)
        record = load_bearing(case.path)
        elpd = {
            floor: [fit_model(record, "base", CriticismConfig(
                calibration=criticism_calibration(particles=100, seed=s, size_log_sd_floor=floor), replicates=200,
                line_replicates=0), progress=False).elpd for s in range(3)]
            for floor in (None, 0.2)
        }
        assert min(elpd[0.2]) > min(elpd[None]) + 200, (seed, elpd)
        assert np.ptp(elpd[0.2]) < np.ptp(elpd[None]), (seed, elpd)
