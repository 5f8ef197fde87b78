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
