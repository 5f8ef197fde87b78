"""Life given survival: a Weibull life model of the training bearings, scaled across operating
conditions by ISO 281, and the remaining life it implies for a bearing that has survived so far.

::

    training lives t_i at (n_i rpm, P_i N) ──ISO 281──> equivalent lives at (n_ref, P_ref):
        t_i' = t_i (n_i / n_ref) (P_i / P_ref)^p
    t' ──Weibull MLE, bootstrapped over bearings──> (shape k_b, scale lambda_b), b = 1..B
    a bearing at (n, P), alive at t ──lambda(n, P) = lambda_ref (n_ref / n) (P_ref / P)^p──>
        T | T > t  ~ Weibull(k, lambda) truncated to (t, inf) ──> RUL = T - t

ISO 281's basic rating life is L10 = (C / P)^p million revolutions (p = 3 for ball bearings), so
a life in time scales with (C / P)^p / n: halving the load multiplies it by 2^p, doubling the
speed halves it. The dynamic rating C cancels between conditions of one bearing type, so only
the ratios enter. ISO 281 fixes the exponent, not the spread: the Weibull shape is fitted to the
lives. With a handful of lives (PRONOSTIA has 6 learning bearings) the shape and scale are
uncertain; the bootstrap over bearings carries that into the RUL draws instead of trusting one
point estimate. Fitting is maximum likelihood with the location fixed at 0 (``weibull_mle``, the
estimate of ``scipy.stats.weibull_min.fit``): every training life is complete (run to failure), so
no censoring library is needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from probrul.errors import ConfigError, DataError

class LifeModelError(DataError):
    """The training lives cannot make a life model (fewer than two, or all the same)."""


ISO281_BALL_EXPONENT = 3.0  # p of L10 = (C/P)^p for ball bearings (10/3 for roller bearings)


def equivalent_life(life_s, rpm, load_n, *, rpm_ref: float, load_ref_n: float,
                    exponent: float = ISO281_BALL_EXPONENT) -> np.ndarray:
    """Lives (s) at (rpm, load_n) mapped to the reference condition by ISO 281 (broadcast)."""
    life_s, rpm, load_n = (np.asarray(v, dtype=float) for v in (life_s, rpm, load_n))
    for name, value in (("life_s", life_s), ("rpm", rpm), ("load_n", load_n)):
        if not (np.all(np.isfinite(value)) and np.all(value > 0)):
            raise DataError(f"equivalent_life: {name} must be finite and positive, was {value!r}")
    return life_s * (rpm / rpm_ref) * (load_n / load_ref_n) ** exponent


@dataclass(frozen=True)
class LifeModel:
    """Bootstrapped Weibull lives at a reference condition (``fit_life_model``).

    Attributes:
        shape: (B,) Weibull shapes k, one per bootstrap resample of the training bearings.
        scale_s: (B,) Weibull scales lambda (s) at the reference condition.
        rpm_ref, load_ref_n: the reference condition (rev/min, N).
        exponent: ISO 281's load-life exponent p.
        lives_s: the training lives (s) as given, and ``equivalent_s`` at the reference.
    """

    shape: np.ndarray
    scale_s: np.ndarray
    rpm_ref: float
    load_ref_n: float
    exponent: float
    lives_s: np.ndarray
    equivalent_s: np.ndarray

    def scale_at(self, rpm: float, load_n: float) -> np.ndarray:
        """(B,) Weibull scales (s) at (rpm, load_n): the reference scales moved by ISO 281."""
        factor = equivalent_life(1.0, rpm, load_n, rpm_ref=self.rpm_ref, load_ref_n=self.load_ref_n,
                                 exponent=self.exponent)
        return self.scale_s / factor

    def survival(self, t_s, rpm: float, load_n: float) -> np.ndarray:
        """P(T > t) at (rpm, load_n), averaged over the bootstrap (the predictive survival), for t (s)."""
        t = np.asarray(t_s, dtype=float)[..., None]
        return np.exp(-(t / self.scale_at(rpm, load_n)) ** self.shape).mean(axis=-1)

    def rul_draws(self, elapsed_s: float, rpm: float, load_n: float, num_samples: int,
                  rng: np.random.Generator) -> np.ndarray:
        """(num_samples,) remaining lives (s) of a bearing at (rpm, load_n) alive at ``elapsed_s``.

        Each draw picks a bootstrap member and samples T from its Weibull truncated to
        (elapsed_s, inf) by the inverse CDF: T = lambda ((t / lambda)^k - log U)^(1 / k). The
        remaining life T - t is computed as t expm1(log1p(-log U (lambda / t)^k) / k), in log
        space, which neither rounds to 0 when t lies far in the tail (T and t agree to many digits)
        nor overflows when t is small beside lambda.
        """
        if not (np.isfinite(elapsed_s) and elapsed_s >= 0):
            raise ConfigError(f"elapsed_s must be finite and >= 0, was {elapsed_s!r}")
        if num_samples < 1:
            raise ConfigError(f"num_samples must be positive, was {num_samples!r}")
        member = rng.integers(len(self.shape), size=num_samples)
        k, lam = self.shape[member], self.scale_at(rpm, load_n)[member]
        u = rng.random(num_samples)
        e = -np.log1p(-u)  # a standard exponential: the cumulative hazard still to come
        if elapsed_s == 0:
            return lam * e ** (1.0 / k)
        # log1p(e (lambda / t)^k) in log space: finite however far t lies from lambda
        return elapsed_s * np.expm1(np.logaddexp(0.0, np.log(e) + k * np.log(lam / elapsed_s)) / k)


def weibull_mle(lives) -> tuple[float, float]:
    """Maximum-likelihood Weibull (shape k, scale lambda) of complete lives, location 0.

    The same estimate as ``scipy.stats.weibull_min.fit(lives, floc=0)`` (tested), about a hundred
    times faster: the scale is profiled out, lambda^k = mean(t^k), and k solves the profile score
    equation sum(t^k ln t) / sum(t^k) - 1/k - mean(ln t) = 0, which is increasing in k.
    """
    t = np.asarray(lives, dtype=float)
    u = np.log(t / t.max())  # scale-free and overflow-free powers
    def score(k):
        w = np.exp(k * u)
        return float(np.sum(w * u) / np.sum(w) - 1.0 / k - u.mean())
    k = optimize.brentq(score, 1e-3, 1e3, xtol=1e-10)
    return float(k), float(t.max() * np.mean(np.exp(k * u)) ** (1.0 / k))


def fit_life_model(
    lives_s, rpm, load_n, *, rpm_ref: float | None = None, load_ref_n: float | None = None,
    exponent: float = ISO281_BALL_EXPONENT, n_boot: int = 200, seed: int = 0,
) -> LifeModel:
    """Fit :class:`LifeModel` to complete training lives (s) at their conditions (arrays (m,)).

    The reference condition defaults to the first bearing's. ``n_boot`` resamples of the m
    bearings with replacement are each fitted by maximum likelihood (a resample of one distinct
    life has no spread and is drawn again).

    Raises:
        LifeModelError: fewer than 2 lives, or all of them equal at the reference condition.
        DataError: a life, speed or load that is not positive.
    """
    lives_s, rpm, load_n = np.broadcast_arrays(*(np.asarray(v, dtype=float).ravel() for v in (lives_s, rpm, load_n)))
    if lives_s.size < 2:
        raise LifeModelError(f"a life model needs at least 2 run-to-failure lives, got {lives_s.size}")
    rpm_ref = float(rpm[0]) if rpm_ref is None else float(rpm_ref)
    load_ref_n = float(load_n[0]) if load_ref_n is None else float(load_ref_n)
    eq = equivalent_life(lives_s, rpm, load_n, rpm_ref=rpm_ref, load_ref_n=load_ref_n, exponent=exponent)
    if np.unique(eq).size < 2:
        raise LifeModelError("a life model needs at least 2 different lives (all equivalent lives are equal)")
    rng = np.random.default_rng(seed)
    shapes, scales = [], []
    while len(shapes) < n_boot:
        sample = eq[rng.integers(eq.size, size=eq.size)]
        if np.unique(sample).size < 2:
            continue
        k, lam = weibull_mle(sample)
        shapes.append(k)
        scales.append(lam)
    return LifeModel(np.asarray(shapes), np.asarray(scales), rpm_ref, load_ref_n, float(exponent), lives_s, eq)
