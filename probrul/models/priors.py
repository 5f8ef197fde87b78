"""Prior distributions by name: build them from plain dicts (a TOML ``[priors]`` table) and check them.

A model declares its sample sites and default priors; the user overrides any of them by site name,
either with a Pyro distribution object or with a spec dict naming a distribution of
:data:`PRIOR_DISTRIBUTIONS` and its parameters::

    >>> import pyro.distributions as dist
    >>> prior_from_spec("width_rate", {"dist": "LogNormal", "loc": 3.0, "scale": 0.5})
    LogNormal()
    >>> resolve_priors({"a": dist.Uniform(0.0, 1.0)}, {"b": dist.Normal(0.0, 1.0)})
    Traceback (most recent call last):
        ...
    probrul.errors.ConfigError: unknown prior site 'b'; valid sites are: a

List-valued parameters give one independent prior per element, e.g. ``"low": [5, 25]``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import pyro.distributions as dist
import torch
from pyro.distributions.torch_distribution import TorchDistributionMixin
from torch.distributions import constraints

from probrul.errors import ConfigError

Prior = dist.TorchDistribution


def log_uniform(low, high) -> Prior:
    """Uniform in log space on [low, high] (both > 0): the scale-free prior for a positive rate."""
    low_t = torch.as_tensor(low, dtype=torch.float64)
    high_t = torch.as_tensor(high, dtype=torch.float64)
    return dist.TransformedDistribution(
        dist.Uniform(low_t.log(), high_t.log()), [dist.transforms.ExpTransform()]
    )


def prior_bounds(prior: Prior) -> tuple[float, float] | None:
    """(low, high) of a scalar Uniform or :func:`log_uniform` prior; None for any other prior."""
    if isinstance(prior, dist.Uniform):
        return float(prior.low), float(prior.high)
    base = getattr(prior, "base_dist", None)
    if isinstance(base, dist.Uniform) and [type(t) for t in prior.transforms] == [dist.transforms.ExpTransform]:
        return math.exp(float(base.low)), math.exp(float(base.high))
    return None


# name -> (constructor, parameter names in order). Parameters named here must be > 0.
PRIOR_DISTRIBUTIONS: dict[str, tuple[Callable[..., Prior], tuple[str, ...]]] = {
    "Uniform": (dist.Uniform, ("low", "high")),
    "LogUniform": (log_uniform, ("low", "high")),
    "Normal": (dist.Normal, ("loc", "scale")),
    "LogNormal": (dist.LogNormal, ("loc", "scale")),
    "Gamma": (dist.Gamma, ("concentration", "rate")),
    "HalfNormal": (dist.HalfNormal, ("scale",)),
    "Exponential": (dist.Exponential, ("rate",)),
}
_POSITIVE_PARAMETERS = frozenset({"scale", "concentration", "rate"})


def prior_from_spec(site: str, spec: Mapping) -> Prior:
    """Build the prior of ``site`` from ``{"dist": NAME, PARAM: VALUE, ...}``.

    VALUE is a number or a list of numbers (float64). Raises :class:`ConfigError` naming the site
    for an unknown distribution, missing or unknown parameters, non-finite values, a
    non-positive scale/concentration/rate, or ``low >= high``.
    """
    if not isinstance(spec, Mapping):
        raise ConfigError(
            f"prior {site!r} must be a distribution or a table like "
            f'{{dist = "LogNormal", loc = 3.0, scale = 0.5}}, was {spec!r}'
        )
    name = spec.get("dist")
    if name not in PRIOR_DISTRIBUTIONS:
        raise ConfigError(
            f"prior {site!r}: unknown distribution {name!r}; choose one of "
            f"{', '.join(PRIOR_DISTRIBUTIONS)} and name it under the key 'dist'"
        )
    build, names = PRIOR_DISTRIBUTIONS[name]
    given = set(spec) - {"dist"}
    missing = [p for p in names if p not in given]
    unknown = sorted(given - set(names))
    if missing or unknown:
        raise ConfigError(
            f"prior {site!r}: {name} takes parameters {', '.join(names)}"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; unknown {', '.join(unknown)}" if unknown else "")
        )
    params = {p: _as_tensor(site, p, spec[p]) for p in names}
    for p, value in params.items():
        if p in _POSITIVE_PARAMETERS and not bool((value > 0).all()):
            raise ConfigError(f"prior {site!r}: {name} {p} must be > 0, was {spec[p]!r}")
    if "low" in params:
        low, high = params["low"], params["high"]
        if not bool((low < high).all()):
            raise ConfigError(
                f"prior {site!r}: {name} needs low < high, was low={spec['low']!r}, "
                f"high={spec['high']!r}"
            )
        if name == "LogUniform" and not bool((low > 0).all()):
            raise ConfigError(f"prior {site!r}: LogUniform needs low > 0, was {spec['low']!r}")
    try:
        return build(*params.values())
    except (ValueError, RuntimeError) as err:  # e.g. low and high of unequal lengths
        raise ConfigError(f"prior {site!r}: cannot build {name} from {dict(spec)!r}: {err}") from None


def resolve_priors(
    defaults: Mapping[str, Prior],
    overrides: Mapping[str, Prior | Mapping] | None = None,
    *,
    nonnegative: bool = False,
) -> dict[str, Prior]:
    """Defaults updated by ``overrides`` (distribution objects or spec dicts), checked.

    Args:
        defaults: site name -> default prior; its keys are the only valid sites.
        overrides: site name -> pyro distribution or spec dict (see :func:`prior_from_spec`).
        nonnegative: reject priors whose support reaches below 0 (sizes, rates).

    Raises:
        ConfigError: unknown site (the valid ones are listed), a torch-only distribution,
            a bad spec, or a support below 0 where ``nonnegative``.
    """
    priors = dict(defaults)
    for site, value in (overrides or {}).items():
        if site not in defaults:
            raise ConfigError(
                f"unknown prior site {site!r}; valid sites are: {', '.join(defaults)}"
            )
        if isinstance(value, Mapping):
            value = prior_from_spec(site, value)
        elif not isinstance(value, TorchDistributionMixin):
            raise ConfigError(
                f"prior {site!r} must be a pyro.distributions object or a spec dict, was "
                f"{type(value).__name__}; use pyro.distributions, not torch.distributions"
            )
        if nonnegative and _lower_bound(value.support) < 0:
            raise ConfigError(
                f"prior {site!r} is a physical size or rate and must be >= 0, but "
                f"{type(value).__name__} has support {value.support}; use e.g. LogNormal, "
                "LogUniform, Gamma or a Uniform with low >= 0"
            )
        priors[site] = value
    return priors


def _as_tensor(site: str, param: str, value) -> torch.Tensor:
    try:
        tensor = torch.as_tensor(value, dtype=torch.float64)
    except (TypeError, ValueError, RuntimeError):
        raise ConfigError(
            f"prior {site!r}: {param} must be a number or a list of numbers, was {value!r}"
        ) from None
    if not bool(torch.isfinite(tensor).all()):
        raise ConfigError(f"prior {site!r}: {param} must be finite, was {value!r}")
    return tensor


def _lower_bound(support: constraints.Constraint) -> float:
    """Smallest value a support admits (-inf for the real line)."""
    while isinstance(support, constraints.independent):
        support = support.base_constraint
    bound = getattr(support, "lower_bound", -math.inf)
    return float(torch.as_tensor(bound).min())
