"""Table VIII of the paper, plus two baselines: what each model variant changes.

One table, read by the [variant] schema (``probrul.config.task.VariantConfig``), by the inputs a
fit prepares (``probrul.pipeline.fit``) and by training (``probrul.inference.train``).

    >>> VARIANTS["V4"].noisy, VARIANTS["V4"].default_snr_db
    (True, 10.0)
    >>> [name for name, v in VARIANTS.items() if v.pooled]
    ['dann', 'mmd']
"""

from __future__ import annotations

from typing import NamedTuple

DEFAULT_SNR_DB = 10.0  # Section IV-D: white noise on the simulated signals of V4 and V6
DEFAULT_BIAS = 0.1  # Section IV-D: theta_alpha with alpha = +0.1 (the paper also runs -0.1)


class Variant(NamedTuple):
    """What a model variant changes.

    Attributes:
        augment: inputs include the calibrated simulations.
        physics_weights: discriminators weighted by eq. 28 (else uniformly).
        noisy: white noise of ``[variant] snr_db`` on the simulated signals (V4, V6).
        biased: calibrated parameters biased by ``[variant] bias``,
            theta_alpha = theta + alpha (theta_0 - theta) (V5, V6).
        adaptation: "adversarial" (eqs. 25-27) or "mmd".
        pooled: all source regions as one (a single discriminator for "adversarial").
    """

    augment: bool
    physics_weights: bool
    noisy: bool
    biased: bool
    adaptation: str
    pooled: bool

    @property
    def default_snr_db(self) -> float | None:
        return DEFAULT_SNR_DB if self.noisy else None

    @property
    def default_bias(self) -> float | None:
        return DEFAULT_BIAS if self.biased else None


VARIANTS: dict[str, Variant] = {
    "full": Variant(True, True, False, False, "adversarial", False),
    "V1": Variant(False, False, False, False, "adversarial", False),
    "V2": Variant(True, False, False, False, "adversarial", False),
    "V3": Variant(False, True, False, False, "adversarial", False),
    "V4": Variant(True, True, True, False, "adversarial", False),
    "V5": Variant(True, True, False, True, "adversarial", False),
    "V6": Variant(True, True, True, True, "adversarial", False),
    "dann": Variant(False, False, False, False, "adversarial", True),
    "mmd": Variant(False, False, False, False, "mmd", True),
}
