"""Bayesian deep dual network (BDDN) of Section III-C, Fig. 3: eqs. 17-21 as a Pyro model.

::

    features (B, L, F) ──Bayesian GRU, eqs. 17-20, h_L──────────────> (B, gru_hidden) ─┐
    images (B, C, 80, 80) ──Bayesian CNN, eq. 21, strided──> (B, cnn_out) ─────────────┴─> fused
    fused ──dropout──Bayesian MLP──sigmoid──> mean RUL in (0, 1)
          ──rul ~ Normal(mean, noise_scale) (eq. 24 as a likelihood), noise_scale ~ HalfNormal
    fused ──grad_reverse (eqs. 26-27)──D_k, k = 1..K (deterministic MLPs, logits)─> domain

Every weight and bias of G (GRU and CNN) and of the RUL regressor R is a ``PyroSample`` site, so
a forward pass of :class:`BDDN` outside any handler draws a whole network from the prior, and a
guide (``probrul.inference.train`` uses ``AutoNormal``, a diagonal Normal whose scale is
``softplus(rho)``, Algorithm 2) supplies the variational posterior. Weights are drawn once per
forward pass and shared by the mini-batch (Bayes by backprop, Algorithm 2 step 1-2).

Choices the paper leaves open (probrul's):

- The GRU is written out: ``torch.nn.GRU`` keeps its weights as parameters that cannot be
  sample sites. Its three gates of eqs. 17-19 are Bayesian linear maps of ``[h_{t-1}, t_t]``;
  the fused feature takes the last hidden state h_L of a window of L consecutive snapshots.
- The CNN is the cost: the first block is a 4x4 convolution of stride 4 (non-overlapping
  patches, 80 -> 20), each later one a 3x3 convolution of stride 2, each with ReLU, then a 5x5
  average pool and a Bayesian linear map. This costs a small fraction of a stride-1 + max-pool
  net (``benchmarks/bench_bddn.py``); CWT moduli are smooth at the 4-pixel scale.
  Convolutions run ``channels_last`` (about 2x faster on CPU, measured): the drawn kernel is
  restrided with ``.to(memory_format=...)``; ``.contiguous(memory_format=...)`` would leave a
  one-input-channel kernel's strides as they are (both layouts fit it) and oneDNN would fall
  back to the slow NCHW path.
- Priors: ``prior="iid"`` (default) is Normal(0, prior_scale) for every weight and bias;
  ``"fan_in"`` is Normal(0, prior_scale / sqrt(fan_in)) for weights (a prior draw of the network
  is then a sensible function), or pass ``prior(kind, shape) -> distribution`` with batch shape
  ``shape``. The fan-in prior is a strong shrinkage prior: its KL term acts like weight decay of
  strength fan_in / N_S, which with a few hundred labelled snapshots per task pins every weight
  near 0 (measured: no better than a constant predictor on the synthetic test problem, where
  "iid" reaches RMSE 0.07). The posterior means start from LeCun draws whatever the prior
  (:func:`init_loc`), so the wide iid prior does not make the initial network wild.
- Likelihood: Gaussian on the normalised RUL with a latent homoscedastic ``noise_scale``
  (HalfNormal(0.5) prior) or a fixed one (``noise_scale=0.05``). A Beta likelihood was rejected:
  normalised labels hit 0 and 1 exactly (end of life, FPT), where its log-density is infinite.
  The predictive samples weights and noise, so intervals include both.
- Elapsed time (``elapsed_input``, not in the paper): the features' last column is the time
  since FPT; G never sees it and R gets it beside the fused feature. Inside G the discriminators
  would push the fused feature to forget it, since source and target lives differ in length by
  construction; in R it lets the regression use the clock that the mean-life rule uses.
- Discriminators are deterministic: they are trained adversarially to a point estimate and never
  enter the predictive.

    >>> net = BDDN(BDDNConfig(n_features=16, in_channels=1))
    >>> out = net(torch.zeros(4, 8, 16), torch.zeros(4, 1, 80, 80))
    >>> tuple(out.fused.shape), tuple(out.mean.shape)
    ((4, 64), (4,))
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import NamedTuple

import pyro
import pyro.distributions as dist
import torch
import torch.nn.functional as F
from pyro.nn import PyroModule, PyroSample
from torch import nn

from probrul.errors import ConfigError, DataError

#: ``prior(kind, shape)`` -> a pyro distribution with batch shape ``shape``; kind is "weight" or
#: "bias". Weight shapes are (out, in, ...), so fan_in = prod(shape[1:]).
PriorFn = Callable[[str, torch.Size], dist.TorchDistribution]

NOISE_PRIOR_SCALE = 0.5  # HalfNormal scale of the latent noise_scale, in normalised-RUL units
NOISE_INIT = 0.1  # initial value of the learned noise_scale


def fan_in_normal_prior(prior_scale: float = 1.0) -> PriorFn:
    """Weights ~ Normal(0, prior_scale / sqrt(fan_in)), biases ~ Normal(0, prior_scale)."""

    def prior(kind: str, shape: torch.Size) -> dist.TorchDistribution:
        fan_in = math.prod(shape[1:]) if kind == "weight" else 1
        return dist.Normal(0.0, prior_scale / math.sqrt(fan_in)).expand(shape)

    return prior


def iid_normal_prior(prior_scale: float = 1.0) -> PriorFn:
    """Every weight and bias ~ Normal(0, prior_scale)."""

    def prior(kind: str, shape: torch.Size) -> dist.TorchDistribution:
        return dist.Normal(0.0, prior_scale).expand(shape)

    return prior


PRIORS: dict[str, Callable[[float], PriorFn]] = {"iid": iid_normal_prior, "fan_in": fan_in_normal_prior}


@dataclass(frozen=True)
class BDDNConfig:
    """Sizes and priors of the network; plain values, saved with a fitted model.

    Attributes:
        n_features: time-series features per snapshot (16 after ranking; 32 with simulated
            features concatenated).
        in_channels: CWT image channels (1; 2 for horizontal + vertical or real + simulated).
        seq_len: snapshots per GRU window L; inputs must have it (checked by :meth:`BDDN.check_inputs`).
        image_size: image side in pixels (80).
        gru_hidden: GRU hidden units (its part of the fused feature).
        cnn_channels: output channels of each conv block (stride 4, then 2 each).
        cnn_out: CNN part of the fused feature.
        head_hidden: hidden units of the RUL regressor.
        disc_hidden: hidden units of each discriminator.
        dropout: on the fused feature before the regressor, training only (Table IV: 0.2).
        prior: "iid" or "fan_in" (see the module docstring).
        prior_scale: multiplies the prior standard deviations.
        noise_scale: fixed observation noise sd; None learns it (latent, HalfNormal prior).
        elapsed_input: the features carry one more column, the elapsed time since FPT (see
            :func:`probrul.pipeline.fit.elapsed_since_fpt`), which bypasses G and the
            discriminators and enters the regressor R only.
    """

    n_features: int = 16
    in_channels: int = 1
    seq_len: int = 8
    image_size: int = 80
    gru_hidden: int = 32
    cnn_channels: tuple[int, ...] = (8, 16)
    cnn_out: int = 32
    head_hidden: int = 32
    disc_hidden: int = 32
    dropout: float = 0.2
    prior: str = "iid"
    prior_scale: float = 1.0
    noise_scale: float | None = None
    elapsed_input: bool = False

    def __post_init__(self) -> None:
        object.__setattr__(self, "cnn_channels", tuple(int(c) for c in self.cnn_channels))
        for name in ("n_features", "in_channels", "seq_len", "gru_hidden", "cnn_out", "head_hidden", "disc_hidden"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"{name} must be a positive integer, was {value!r}")
        if not self.cnn_channels or min(self.cnn_channels) < 1:
            raise ConfigError(f"cnn_channels must be a non-empty list of positive integers, was {list(self.cnn_channels)!r}")
        min_size = 20 * 2 ** (len(self.cnn_channels) - 1)  # >= 5 x 5 after stride 4, then 2 per block
        if self.image_size < min_size:
            raise ConfigError(
                f"image_size must be >= {min_size} for {len(self.cnn_channels)} conv blocks, was {self.image_size!r}"
            )
        if not 0 <= self.dropout < 1:
            raise ConfigError(f"dropout must be in [0, 1), was {self.dropout!r}")
        if self.prior not in PRIORS:
            raise ConfigError(f"prior must be one of {', '.join(PRIORS)} (or pass a PriorFn to BDDN), was {self.prior!r}")
        if not self.prior_scale > 0:
            raise ConfigError(f"prior_scale must be positive, was {self.prior_scale!r}")
        if self.noise_scale is not None and not self.noise_scale > 0:
            raise ConfigError(f"noise_scale must be positive or None (learned), was {self.noise_scale!r}")

    @property
    def fused_dim(self) -> int:
        """Width of the fused feature, gru_hidden + cnn_out."""
        return self.gru_hidden + self.cnn_out


class BDDNOutput(NamedTuple):
    """What a forward pass returns: fused feature (B, fused_dim), mean RUL (B,), noise sd ()."""

    fused: torch.Tensor
    mean: torch.Tensor
    noise_scale: torch.Tensor


class BayesLinear(PyroModule):
    """``y = x W^T + b`` with W (out, in) and b (out,) sample sites."""

    def __init__(self, in_features: int, out_features: int, prior: PriorFn) -> None:
        super().__init__()
        self.weight = PyroSample(prior("weight", torch.Size([out_features, in_features])).to_event(2))
        self.bias = PyroSample(prior("bias", torch.Size([out_features])).to_event(1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.linear(x, self.weight, self.bias)


class BayesConv2d(PyroModule):
    """Square-kernel ``conv2d`` with weight (out, in, k, k) and bias (out,) sample sites."""

    def __init__(self, in_channels: int, out_channels: int, kernel: int, stride: int, padding: int, prior: PriorFn) -> None:
        super().__init__()
        self.stride, self.padding = stride, padding
        shape = torch.Size([out_channels, in_channels, kernel, kernel])
        self.weight = PyroSample(prior("weight", shape).to_event(4))
        self.bias = PyroSample(prior("bias", torch.Size([out_channels])).to_event(1))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        weight = self.weight.to(memory_format=torch.channels_last)  # see the module docstring
        return F.conv2d(x, weight, self.bias, stride=self.stride, padding=self.padding)


class BayesGRU(PyroModule):
    """GRU of eqs. 17-20 over a window (B, L, F); returns the last hidden state h_L (B, H).

    ``update`` is (W_z, b_z), ``reset`` (W_r, b_r), ``candidate`` (W_h, b_h); each acts on
    ``[h_{t-1}, t_t]`` as written in the paper, h_0 = 0.
    """

    def __init__(self, input_size: int, hidden_size: int, prior: PriorFn) -> None:
        super().__init__()
        self.hidden_size = hidden_size
        self.update = BayesLinear(hidden_size + input_size, hidden_size, prior)  # eq. 17
        self.reset = BayesLinear(hidden_size + input_size, hidden_size, prior)  # eq. 18
        self.candidate = BayesLinear(hidden_size + input_size, hidden_size, prior)  # eq. 19

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w_z, b_z = self.update.weight, self.update.bias  # one draw for all L steps
        w_r, b_r = self.reset.weight, self.reset.bias
        w_h, b_h = self.candidate.weight, self.candidate.bias
        h = x.new_zeros(x.shape[0], self.hidden_size)
        for t in range(x.shape[1]):
            x_t = x[:, t]
            hx = torch.cat([h, x_t], dim=-1)
            z = torch.sigmoid(F.linear(hx, w_z, b_z))  # eq. 17
            r = torch.sigmoid(F.linear(hx, w_r, b_r))  # eq. 18
            h_tilde = torch.tanh(F.linear(torch.cat([r * h, x_t], dim=-1), w_h, b_h))  # eq. 19
            h = (1 - z) * h + z * h_tilde  # eq. 20
        return h


class BayesCNN(PyroModule):
    """Conv blocks (eq. 21: ReLU of a convolution plus bias), 5x5 average pool, linear.

    Block 0: 4x4 kernel, stride 4; later blocks: 3x3 kernel, stride 2, padding 1.
    """

    def __init__(self, in_channels: int, channels: Sequence[int], out_features: int, prior: PriorFn) -> None:
        super().__init__()
        blocks, c_in = [], in_channels
        for i, c_out in enumerate(channels):
            if i == 0:
                blocks.append(BayesConv2d(c_in, c_out, 4, 4, 0, prior))
            else:
                blocks.append(BayesConv2d(c_in, c_out, 3, 2, 1, prior))
            c_in = c_out
        self.blocks = PyroModule[nn.ModuleList](blocks)
        self.pool = nn.AdaptiveAvgPool2d(5)
        self.linear = BayesLinear(c_in * 25, out_features, prior)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        x = images
        for block in self.blocks:
            x = F.relu(block(x))  # channels_last from the first block on
        return F.relu(self.linear(self.pool(x).flatten(1)))


class BDDN(PyroModule):
    """The Bayesian part of Fig. 3: feature extractor G (GRU + CNN) and RUL regressor R.

    As a Pyro model, ``net(features, images, rul, obs_scale=...)`` observes ``rul`` (n,) for the
    first n rows (source rows come first; the remaining rows, e.g. target, only give features)
    under a plate ``"source"``; ``obs_scale`` (scalar or (n,)) scales each row's log-likelihood,
    e.g. N_k / b_k for a stratified mini-batch.
    """

    def __init__(self, config: BDDNConfig, prior: PriorFn | None = None) -> None:
        super().__init__()
        self.config = config
        prior = prior if prior is not None else PRIORS[config.prior](config.prior_scale)
        self.gru = BayesGRU(config.n_features, config.gru_hidden, prior)
        self.cnn = BayesCNN(config.in_channels, config.cnn_channels, config.cnn_out, prior)
        self.hidden = BayesLinear(config.fused_dim + config.elapsed_input, config.head_hidden, prior)
        self.output = BayesLinear(config.head_hidden, 1, prior)

    def extract(self, features: torch.Tensor, images: torch.Tensor) -> torch.Tensor:
        """Feature extractor G: fused feature (B, gru_hidden + cnn_out)."""
        if self.config.elapsed_input:
            features = features[..., :-1]
        return torch.cat([self.gru(features), self.cnn(images)], dim=-1)

    def regress(self, fused: torch.Tensor, elapsed: torch.Tensor | None = None) -> torch.Tensor:
        """RUL regressor R: mean normalised RUL (B,) in (0, 1); ``elapsed`` (B,) when ``elapsed_input``."""
        h = F.dropout(fused, self.config.dropout, self.training)
        if self.config.elapsed_input:
            h = torch.cat([h, elapsed[:, None]], dim=-1)
        return torch.sigmoid(self.output(F.relu(self.hidden(h)))).squeeze(-1)

    def forward(
        self,
        features: torch.Tensor,
        images: torch.Tensor,
        rul: torch.Tensor | None = None,
        obs_scale: torch.Tensor | float | None = None,
    ) -> BDDNOutput:
        fused = self.extract(features, images)
        # the elapsed time of a window is that of its last snapshot, the one it predicts for
        mean = self.regress(fused, features[:, -1, -1] if self.config.elapsed_input else None)
        if self.config.noise_scale is None:
            noise = pyro.sample("noise_scale", dist.HalfNormal(torch.tensor(NOISE_PRIOR_SCALE, dtype=mean.dtype)))
        else:
            noise = torch.tensor(self.config.noise_scale, dtype=mean.dtype)
        if rul is not None:
            n = rul.shape[0]
            with pyro.plate("source", n), pyro.poutine.scale(scale=1.0 if obs_scale is None else obs_scale):
                pyro.sample("rul", dist.Normal(mean[:n], noise), obs=rul)
        return BDDNOutput(fused, mean, noise)

    def check_inputs(self, features, images) -> tuple[torch.Tensor, torch.Tensor]:
        """float32 tensors of (n, seq_len, n_features) and (n, in_channels, size, size), finite."""
        cfg = self.config
        f = _as_float32(features, "features")
        v = _as_float32(images, "images")
        width = cfg.n_features + cfg.elapsed_input
        if f.ndim != 3 or f.shape[1:] != (cfg.seq_len, width):
            extra = ", the last the elapsed time" if cfg.elapsed_input else ""
            raise DataError(
                f"features must have shape (n, {cfg.seq_len}, {width}) (n, window L, features{extra}), "
                f"got {tuple(f.shape)}"
            )
        if v.ndim != 4 or v.shape[1:] != (cfg.in_channels, cfg.image_size, cfg.image_size):
            raise DataError(
                f"images must have shape (n, {cfg.in_channels}, {cfg.image_size}, {cfg.image_size}), got {tuple(v.shape)}"
            )
        if f.shape[0] != v.shape[0]:
            raise DataError(f"features and images must have the same rows, got {f.shape[0]} and {v.shape[0]}")
        return f, v


def init_loc(site: dict) -> torch.Tensor:
    """Initial posterior means for ``AutoNormal(init_loc_fn=init_loc)``, independent of the prior.

    Weights (out, in, ...): Normal(0, 1 / sqrt(fan_in)) (LeCun), biases 0, ``noise_scale``
    :data:`NOISE_INIT`. Draws from torch's global generator.
    """
    shape = site["fn"].shape()
    if site["name"] == "noise_scale":
        return torch.full(shape, NOISE_INIT)
    if site["name"].endswith(".weight"):
        return torch.randn(shape) / math.sqrt(math.prod(shape[1:]))
    return torch.zeros(shape)


class Discriminator(nn.Module):
    """Sub-discriminator D_k: a deterministic MLP from the fused feature to one logit (B,)."""

    def __init__(self, in_features: int, hidden: int = 32) -> None:
        super().__init__()
        self.net = nn.Sequential(nn.Linear(in_features, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def forward(self, fused: torch.Tensor) -> torch.Tensor:
        return self.net(fused).squeeze(-1)


class _GradReverse(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: torch.Tensor, scale: float) -> torch.Tensor:
        ctx.scale = scale
        return x.view_as(x)

    @staticmethod
    def backward(ctx, grad: torch.Tensor):
        return -ctx.scale * grad, None


def grad_reverse(x: torch.Tensor, scale: float = 1.0) -> torch.Tensor:
    """Identity forward, gradient times ``-scale`` backward (the reversal layer of DANN).

    A loss ``L_D(D(grad_reverse(G(x))))`` minimised by one optimiser trains D to minimise L_D
    (eq. 27) and G to maximise it (the ``- min`` of eq. 26).
    """
    return _GradReverse.apply(x, scale)


def _as_float32(x, name: str) -> torch.Tensor:
    try:
        t = torch.as_tensor(x, dtype=torch.float32)
    except (TypeError, ValueError, RuntimeError):
        raise DataError(f"{name} must be a numeric array, was {type(x).__name__}") from None
    if not bool(torch.isfinite(t).all()):
        raise DataError(f"{name} holds NaN or inf")
    return t
