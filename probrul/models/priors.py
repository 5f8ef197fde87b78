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

Dtype policy: every prior is float64, so that a prior means the same numbers however it was
written. A spec dict is built in float64; a distribution object is cast by :func:`as_float64`,
which :func:`resolve_priors` applies to every prior it returns. Its samples are then float64 and
take the same random numbers as the spec's: ``dist.LogNormal(3.0, 0.5)`` (float32 by torch's
default) and ``{"dist": "LogNormal", "loc": 3.0, "scale": 0.5}`` give identical draws under one
seed. A float32 (or float16) parameter is read as the shortest decimal that the float32 value
prints as, so ``dist.Normal(0.0, 0.1)`` gets scale 0.1, as TOML's ``scale = 0.1`` does, not
float32's 0.10000000149; values with more significant digits than float32 holds (about 7)
cannot be recovered: pass them as float64 tensors.

    >>> prior = resolve_priors({"a": dist.Uniform(0.0, 1.0)}, {"a": dist.Normal(0.0, 0.1)})["a"]
    >>> prior.scale.dtype, float(prior.scale)
    (torch.float64, 0.1)
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Mapping

import numpy as np
import pyro.distributions as dist
import torch
from pyro.distributions.torch_distribution import TorchDistributionMixin
from torch.distributions import constraints
from torch.distributions.distribution import Distribution
from torch.distributions.transforms import Transform

from probrul.errors import ConfigError

Prior = dist.TorchDistribution


def log_uniform(low, high) -> Prior:
    """Uniform in log space on [low, high] (both > 0): the scale-free prior for a positive rate."""
    low_t = torch.as_tensor(low, dtype=torch.float64)
    high_t = torch.as_tensor(high, dtype=torch.float64)
    return dist.TransformedDistribution(
        dist.Uniform(low_t.log(), high_t.log()), [dist.transforms.ExpTransform()]
    )


def as_float64(prior: Prior) -> Prior:
    """``prior`` with every floating-point tensor inside it in float64 (module docstring).

    Walks the distribution's attributes, its base distributions, transforms and constraints, and
    replaces each float16/bfloat16/float32 tensor by its float64 value: a float32 or float16 one
    through the shortest decimal it prints as (``float32(0.1)`` becomes 0.1). Integer and bool
    tensors (masks, counts) are kept. Returns ``prior`` itself when nothing was cast, else a
    shallow copy with the cast tensors; the original is left untouched.
    """
    return _cast_float64(prior, {})


# A transform's cached inverse (a strong reference once ``.inv`` was used, and the inverse refers
# back) and its cache of the last (x, y) pair are rebuilt by torch on demand: a cast copy drops
# them rather than keep the inverse of the uncast transform.
_TRANSFORM_CACHES = {"_inv": None, "_cached_x_y": (None, None)}


def _cast_float64(obj, memo: dict):
    key = id(obj)
    if key in memo:  # done, or in progress (a reference cycle): as found
        return memo[key]
    memo[key] = obj
    if isinstance(obj, torch.Tensor):
        out = _tensor_float64(obj)
    elif isinstance(obj, (Distribution, Transform, constraints.Constraint)):
        skip = _TRANSFORM_CACHES if isinstance(obj, Transform) else {}
        fields = {name: _cast_float64(value, memo) for name, value in vars(obj).items() if name not in skip}
        if all(fields[name] is value for name, value in vars(obj).items() if name not in skip):
            out = obj
        else:
            out = copy.copy(obj)
            out.__dict__.update(fields)
            out.__dict__.update({name: value for name, value in skip.items() if name in vars(obj)})
    elif isinstance(obj, (list, tuple)):
        items = [_cast_float64(x, memo) for x in obj]
        out = obj if all(a is b for a, b in zip(items, obj)) else type(obj)(items)
    else:
        out = obj
    memo[key] = out
    return out


def _tensor_float64(tensor: torch.Tensor) -> torch.Tensor:
    if not tensor.is_floating_point() or tensor.dtype == torch.float64:
        return tensor
    if tensor.dtype not in (torch.float32, torch.float16):  # bfloat16: exact widening only
        return tensor.detach().to(torch.float64)
    values = tensor.detach().cpu().numpy()
    decimal = [float(np.format_float_scientific(v, unique=True)) for v in values.ravel()]
    return torch.tensor(decimal, dtype=torch.float64).reshape(tensor.shape).to(tensor.device)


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
    """Defaults updated by ``overrides`` (distribution objects or spec dicts), checked, in float64.

    Every prior returned, default or override, has passed through :func:`as_float64`.

    Args:
        defaults: site name -> default prior; its keys are the only valid sites.
        overrides: site name -> pyro distribution or spec dict (see :func:`prior_from_spec`).
        nonnegative: reject priors whose support reaches below 0 (sizes, rates).

    Raises:
        ConfigError: unknown site (the valid ones are listed), a torch-only distribution,
            a bad spec, or a support below 0 where ``nonnegative``.
    """
    priors = {site: as_float64(prior) for site, prior in defaults.items()}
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
        priors[site] = as_float64(value)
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
