"""Dtype policy of the priors (issue 17): a prior means the same numbers however it is written."""

import numpy as np
import pyro.distributions as dist
import pytest
import torch

from probrul.models.damage import DamageStateModel
from probrul.models.priors import as_float64, prior_from_spec, resolve_priors

TIMES = np.arange(0.0, 200.0, 10.0)

# (Python object in torch's default float32, the same prior as a TOML table)
SAME_PRIORS = [
    (dist.LogNormal(3.0, 0.5), {"dist": "LogNormal", "loc": 3.0, "scale": 0.5}),
    # 0.1, 1.3 and 3.1 are not float32 numbers: read back as the decimals they print as
    (dist.LogNormal(3.1, 0.1), {"dist": "LogNormal", "loc": 3.1, "scale": 0.1}),
    (dist.Uniform(1.3, 13.0), {"dist": "Uniform", "low": 1.3, "high": 13.0}),
    (dist.Gamma(torch.tensor([2.0, 4.0]), torch.tensor([0.1, 0.02])),
     {"dist": "Gamma", "concentration": [2.0, 4.0], "rate": [0.1, 0.02]}),
    (dist.HalfNormal(30.0), {"dist": "HalfNormal", "scale": 30.0}),
]


@pytest.mark.parametrize("python, spec", SAME_PRIORS, ids=["lognormal", "lognormal-0.1", "uniform", "gamma", "halfnormal"])
def test_python_and_toml_priors_draw_the_same_numbers(python, spec):
    a = as_float64(python)
    b = prior_from_spec("site", spec)
    for d in (a, b):
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            d.draws = d.sample((1000,))
    assert a.draws.dtype == b.draws.dtype == torch.float64
    np.testing.assert_array_equal(a.draws.numpy(), b.draws.numpy())
    np.testing.assert_array_equal(a.log_prob(a.draws).numpy(), b.log_prob(a.draws).numpy())


@pytest.mark.parametrize("site, python, spec", [
    ("width_rate", *SAME_PRIORS[0]), ("width_rate", *SAME_PRIORS[1]), ("initial_depth_um", *SAME_PRIORS[2]),
    ("depth_rate", *SAME_PRIORS[3]),
], ids=["lognormal", "lognormal-0.1", "uniform", "gamma"])
def test_python_and_toml_priors_give_the_same_trajectory(site, python, spec):
    """Issue 17's report: LogNormal(3.0, 0.5) from Python and from TOML gave different rates."""
    a = DamageStateModel(priors={site: python}).sample_trajectory(TIMES, seed=4)
    b = DamageStateModel(priors={site: spec}).sample_trajectory(TIMES, seed=4)
    for name in ("width_um", "depth_um", "width_rate", "depth_rate"):
        assert a[name].dtype == np.float64
        np.testing.assert_allclose(a[name], b[name], rtol=1e-12, atol=0)
    state = DamageStateModel(priors={site: python}).init_particles(64)
    assert all(v.dtype == torch.float64 for k, v in state.items() if k != "stage")


def test_as_float64_reaches_nested_parts_and_keeps_integers():
    nested = dist.TransformedDistribution(
        dist.Normal(torch.zeros(2), 1.0).to_event(1), [dist.transforms.AffineTransform(1.0, 0.2)]
    )
    cast = as_float64(nested)
    assert cast.base_dist.base_dist.loc.dtype == torch.float64
    affine = cast.transforms[0]  # a Python number stays one: torch promotes it to the tensor it meets
    assert float(affine.scale) == 0.2 and affine.inv(cast.sample()).dtype == torch.float64
    assert cast.sample().dtype == torch.float64
    assert nested.base_dist.base_dist.loc.dtype == torch.float32  # the original is untouched
    shifted = dist.TransformedDistribution(dist.Normal(0.0, 1.0), [dist.transforms.AffineTransform(torch.tensor(1.0), torch.tensor(0.2))])
    shifted.log_prob(torch.tensor(1.5))  # caches the float32 inverse, which refers back to the transform
    cast = as_float64(shifted)
    assert cast.transforms[0].scale.dtype == torch.float64 and float(cast.transforms[0].scale) == 0.2
    assert cast.transforms[0].inv.inv is cast.transforms[0]  # a fresh inverse, of the cast transform
    np.testing.assert_allclose(cast.log_prob(torch.tensor(1.5, dtype=torch.float64)).numpy(),
                               dist.Normal(0.0, 1.0).log_prob(torch.tensor(2.5)).numpy() - np.log(0.2), rtol=1e-6)
    beta = as_float64(dist.Beta(2.0, 0.3))  # holds a Dirichlet
    assert beta.sample().dtype == torch.float64 and float(beta.concentration0) == 0.3
    masked = as_float64(dist.Normal(torch.zeros(3), 1.0).mask(torch.tensor([True, False, True])))
    assert masked._mask.dtype == torch.bool and masked.base_dist.loc.dtype == torch.float64
    already = prior_from_spec("site", {"dist": "Normal", "loc": 0.0, "scale": 1.0})
    assert as_float64(already) is already


def test_resolve_priors_returns_float64_defaults_and_overrides():
    priors = resolve_priors({"a": dist.Uniform(0.0, 1.0), "b": dist.Exponential(2.0)}, {"b": dist.Exponential(0.3)})
    assert priors["a"].low.dtype == priors["b"].rate.dtype == torch.float64
    assert float(priors["b"].rate) == 0.3
