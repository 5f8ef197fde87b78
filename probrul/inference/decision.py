"""The point prediction of a RUL distribution: the Bayes action under a loss the user chooses.

Given predictive draws r_1..r_S of the remaining life, the Bayes action is the prediction a that
minimises the posterior expected loss E[L(a, R)]:

- ``symmetric``: absolute error |a - R|; the action is the median.
- ``late-costs=K``: a late prediction (a > R: the bearing fails before the predicted time) costs
  K per unit of time, an early one 1 (linear, pinball loss); the action is the 1 / (1 + K)
  quantile, so K = 4 predicts the 20 % quantile.
- ``phm2012``: one minus the IEEE PHM 2012 challenge's accuracy A (``probrul.metrics.phm2012_score``:
  late predictions cost more per percent of the true RUL); the action maximises the mean of A over
  the draws taken as possible true RULs, searched among the draws' own values.

    >>> import numpy as np
    >>> draws = np.arange(1.0, 101.0)
    >>> Loss.parse("symmetric").action(draws), Loss.parse("late-costs=4").action(draws)
    (50.5, 20.8)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from probrul.errors import ConfigError
from probrul.metrics import phm2012_score

LOSSES = ("symmetric", "phm2012", "late-costs=K")


def phm2012_accuracy(actual, predicted) -> np.ndarray:
    """The challenge's A for every pair (broadcast): ``phm2012_score``'s per-bearing accuracy."""
    actual, predicted = np.broadcast_arrays(np.asarray(actual, float), np.asarray(predicted, float))
    return phm2012_score(actual.ravel(), predicted.ravel()).accuracy.reshape(actual.shape)


@dataclass(frozen=True)
class Loss:
    """A loss of the point prediction: ``name`` is "symmetric", "phm2012" or "late-costs",
    ``late_cost`` the K of "late-costs=K"."""

    name: str
    late_cost: float | None = None

    @classmethod
    def parse(cls, text: str) -> Loss:
        """``"symmetric"``, ``"phm2012"`` or ``"late-costs=K"`` (K > 0); ConfigError naming the fix."""
        if text in ("symmetric", "phm2012"):
            return cls(text)
        name, _, value = str(text).partition("=")
        if name == "late-costs":
            try:
                k = float(value)
            except ValueError:
                k = float("nan")
            if not (np.isfinite(k) and k > 0):
                raise ConfigError(f"--loss late-costs=K needs a positive number K, was {value!r}")
            return cls("late-costs", k)
        raise ConfigError(f"--loss must be one of {', '.join(LOSSES)}, was {text!r}")

    def __str__(self) -> str:
        return self.name if self.late_cost is None else f"late-costs={self.late_cost:g}"

    def action(self, draws: np.ndarray) -> float:
        """The Bayes action for RUL ``draws`` (S,) (any time unit; ``phm2012`` needs draws > 0)."""
        draws = np.asarray(draws, dtype=float)
        if draws.ndim != 1 or draws.size == 0 or not np.isfinite(draws).all():
            raise ConfigError(f"the RUL draws must be a non-empty finite 1-D array, had shape {draws.shape}")
        if self.name == "symmetric":
            return float(np.median(draws))
        if self.name == "late-costs":
            return float(np.quantile(draws, 1.0 / (1.0 + self.late_cost)))
        truths = draws[draws > 0]  # a true RUL of 0 has no percentage error
        if truths.size == 0:
            return float(np.max(draws))
        candidates = np.unique(draws)
        expected = phm2012_accuracy(truths[None, :], candidates[:, None]).mean(axis=1)
        return float(candidates[int(np.argmax(expected))])
