"""Training of the BDDN (Section III-C-2, eqs. 22-27, Algorithm 3) and its baselines.

::

    source regions k = 1..K (features, images, rul) ─stratified batch, b_k rows each─┐
    target (features, images), unlabelled ─────────────b_t rows──────────────────────┤
        one guide draw w ~ q(w) (AutoNormal, sigma = softplus(rho), Algorithm 2) ─────┤
        one forward pass of G over source + target rows ──> fused features            │
    loss = -ELBO / N_S                         (eqs. 22-24, Gaussian likelihood of RUL)
         + alpha * sum_k w_k BCE_k(D_k(grad_reverse(F_S^k)), D_k(grad_reverse(F_T)))  (eqs. 25-27)
    one torch Adam over the guide's (mu, rho) and the discriminators' weights

Choices the paper leaves open (probrul's):

- Regions. Each element of ``source`` is one degradation region k of eq. 25 and gets its own
  discriminator D_k; ``probrul fit`` passes one region per source bearing, the unit for which
  eq. 28's physics weights are computed from calibrated parameters ("balance the transferring
  influence of different source bearings"). Nothing here assumes bearings: a caller may split
  lives into stages and pass those instead, with weights of the same length.
- ELBO and adversarial term share one weight draw and one forward pass (the ELBO is computed
  from the guide and replayed model traces as ``Trace_ELBO`` does, :func:`elbo_loss`), which
  halves the CNN cost of a separate ``Trace_ELBO().differentiable_loss`` call.
- Scale. The regression term is the ELBO per source sample, -ELBO / N_S, with each batch row of
  region k counted N_k / b_k times, so the estimate is unbiased for eq. 22 over all N_S samples
  whatever the stratification. BCE_k is the class-balanced mean form of eq. 25: half the mean
  over region k's rows (label 1), half the mean over the target rows (label 0). With weights
  summing to 1 the adversarial term is one DANN loss in size. ``kl_weight`` < 1 down-weights
  the KL part of the ELBO (default 1: the ELBO of eq. 22).
- Batches: ``batch_size // 2`` target rows and the rest source rows, split evenly over the K
  regions, all drawn with replacement; so one iteration is one forward/backward pass of
  ``batch_size`` images (Table IV: 256).

Variants (``probrul.config.variants.VARIANTS``, Table VIII): simulation
augmentation, noise and parameter bias act on the inputs upstream; here a variant selects the
weights (eq. 28 weights required, or uniform) and the adaptation loss. V1-V2 keep K
discriminators with uniform weights; the "dann" baseline pools all regions into one
discriminator, the "mmd" baseline replaces the adversarial term by alpha times the Gaussian-kernel
MMD^2 (``probrul.inference.mmd.mmd2``) between the source and target fused features of the batch.

Randomness: inside ``torch.random.fork_rng``, seeded with ``seed``; the caller's torch stream is
untouched and the same seed gives the same fit. The Pyro parameter store is used inside
``param_store.scope()``: every fit starts from an empty store (as ``pyro.clear_param_store()``
would) without wiping the caller's, and the fitted object keeps its own store state.
"""

from __future__ import annotations

import dataclasses
import os
import pickle
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pyro
import torch
import torch.nn.functional as F
from pyro import poutine
from pyro.infer.autoguide import AutoNormal
from torch import nn
from tqdm.auto import tqdm

from probrul.atomic import atomic_path
from probrul.config.variants import VARIANTS, Variant
from probrul.errors import ConfigError, DataError, ProbrulError
from probrul.inference.mmd import mmd2
from probrul.models.bddn import BDDN, BDDNConfig, BDDNOutput, Discriminator, _as_float32, grad_reverse, init_loc

_FORMAT = "probrul-bddn-1"


class SourceRegion(NamedTuple):
    """One labelled degradation region: features (n, L, F), images (n, C, S, S), rul (n,) in [0, 1]."""

    features: Any
    images: Any
    rul: Any


#: ``callback(iteration, record) -> bool | None``; record holds this iteration's "loss",
#: "regression", "domain" and "noise_scale"; returning True stops training after it.
Callback = Callable[[int, Mapping[str, float]], bool | None]


@dataclass(eq=False)
class FittedBDDN:
    """A trained BDDN: network sizes, the guide's parameters, discriminators and history.

    Attributes:
        config: network sizes and priors.
        variant: name in :data:`VARIANTS`.
        region_weights: (K,) discriminator weights used (uniform unless physics-weighted).
        history: per-iteration arrays "loss", "regression", "domain", "noise_scale" and
            "bce" (iterations, K) (empty for "mmd").
        settings: alpha, iterations (asked), iterations_run (fewer if the callback stopped it),
            batch_size, lr, seed, kl_weight, init_scale.
    """

    config: BDDNConfig
    variant: str
    region_weights: np.ndarray
    history: dict[str, np.ndarray]
    settings: dict[str, Any]
    net: BDDN = field(repr=False)
    guide: AutoNormal = field(repr=False)
    discriminators: nn.ModuleList = field(repr=False)
    param_state: dict = field(repr=False)

    def predict(
        self, features, images, num_samples: int = 200, *, seed: int = 0, chunk_size: int = 1024, clip: bool = True,
        progress: bool = False,
    ) -> np.ndarray:
        """Posterior predictive draws of normalised RUL, shape (num_samples, n).

        Each draw takes one network from the guide and adds Gaussian observation noise of that
        draw's ``noise_scale``; dropout is off. ``clip`` limits draws to [0, 1], which moves no
        interval's coverage of a truth inside [0, 1]. Reproducible for a given ``seed``; the
        caller's torch stream is untouched. ``progress``: a bar over the draws (stderr).
        """
        if not (isinstance(num_samples, int) and num_samples >= 1):
            raise ConfigError(f"num_samples must be a positive integer, was {num_samples!r}")
        f, v = self.net.check_inputs(features, images)
        out = torch.empty(num_samples, f.shape[0])
        self.net.eval()
        scope = pyro.get_param_store().scope(self.param_state)
        with torch.no_grad(), torch.random.fork_rng(), scope, pyro.validation_enabled(False):
            torch.manual_seed(seed)
            for s in tqdm(range(num_samples), desc="predict: draws", unit="draw", disable=not progress, leave=False):
                draw = {name: value.detach() for name, value in self.guide().items()}
                mean, noise = _forward_chunks(poutine.condition(self.net, data=draw), f, v, chunk_size)
                out[s] = mean + noise * torch.randn_like(mean)
        if clip:
            out.clamp_(0.0, 1.0)
        return out.numpy()

    def predict_mean(self, features, images, *, chunk_size: int = 1024) -> np.ndarray:
        """Mean RUL (n,) of the network at the guide's posterior medians: deterministic, no noise."""
        f, v = self.net.check_inputs(features, images)
        self.net.eval()
        with torch.no_grad(), pyro.get_param_store().scope(self.param_state):
            median = {name: value.detach() for name, value in self.guide.median().items()}
            mean, _ = _forward_chunks(poutine.condition(self.net, data=median), f, v, chunk_size)
        return mean.numpy()

    def save(self, path: str | os.PathLike) -> Path:
        """Write config, guide parameters, discriminators and history to ``path`` atomically."""
        path = Path(path)
        blob = {
            "format": _FORMAT,
            "config": dataclasses.asdict(self.config),
            "variant": self.variant,
            "region_weights": torch.as_tensor(self.region_weights),
            "history": {k: torch.as_tensor(v) for k, v in self.history.items()},
            "settings": dict(self.settings),
            "params": {k: v.detach().clone() for k, v in self.param_state["params"].items()},
            "discriminators": self.discriminators.state_dict(),
        }
        with atomic_path(path) as tmp:
            torch.save(blob, tmp)
        return path

    @classmethod
    def load(cls, path: str | os.PathLike) -> FittedBDDN:
        """Read a file written by :meth:`save` (``torch.load(weights_only=True)``)."""
        path = Path(path)
        try:
            blob = torch.load(path, weights_only=True)
        except (OSError, RuntimeError, EOFError, pickle.UnpicklingError) as err:
            raise DataError(f"cannot read fitted BDDN {path}: {err}") from None
        if not isinstance(blob, dict) or blob.get("format") != _FORMAT:
            raise DataError(f"{path} is not a fitted BDDN (format {_FORMAT!r}); write it with FittedBDDN.save")
        config = BDDNConfig(**blob["config"])
        net = BDDN(config)
        guide = _make_guide(net, float(blob["settings"]["init_scale"]))
        with torch.random.fork_rng(), pyro.get_param_store().scope() as state:
            # the prototype gives names, shapes and constraints; its random values are replaced
            _setup_guide(net, guide)
        params = blob["params"]
        if set(params) != set(state["params"]) or any(params[k].shape != state["params"][k].shape for k in params):
            raise DataError(f"{path}: the saved parameters do not fit a BDDN of config {config}")
        for name, value in params.items():
            state["params"][name].data.copy_(value)
        n_disc = len(blob["region_weights"]) if blob["discriminators"] else 0
        discriminators = _make_discriminators(n_disc, config)
        discriminators.load_state_dict(blob["discriminators"])
        return cls(
            config=config,
            variant=blob["variant"],
            region_weights=blob["region_weights"].numpy(),
            history={k: v.numpy() for k, v in blob["history"].items()},
            settings=blob["settings"],
            net=net,
            guide=guide,
            discriminators=discriminators,
            param_state=state,
        )


def fit_bddn(
    source: Sequence[SourceRegion | tuple],
    target: tuple,
    *,
    region_weights: Sequence[float] | np.ndarray | None = None,
    alpha: float = 0.25,
    iterations: int = 1000,
    batch_size: int = 256,
    lr: float = 5e-4,
    seed: int = 0,
    variant: str = "full",
    config: BDDNConfig | None = None,
    kl_weight: float = 1.0,
    init_scale: float = 0.01,
    progress: bool = True,
    callback: Callback | None = None,
) -> FittedBDDN:
    """Train the BDDN on labelled source regions and an unlabelled target (Algorithm 3).

    Args:
        source: K regions, each ``(features (n_k, L, F), images (n_k, C, S, S), rul (n_k,))``
            with rul the normalised RUL in [0, 1] (arrays or tensors).
        target: ``(features (n_t, L, F), images (n_t, C, S, S))`` of the target bearing(s).
        region_weights: (K,) eq. 28 weights (``probrul.inference.mmd.physics_weights``),
            non-negative, summing to 1; required by physics-weighted variants, None (uniform)
            for the others.
        alpha: weight of the adaptation term (Table IV: 0.25).
        iterations, batch_size, lr: Table IV (1000, 256, 5e-4); ``batch_size`` counts source
            and target rows together.
        seed: seeds initialisation, batches, dropout and weight draws.
        variant: a key of :data:`VARIANTS`.
        config: network sizes; None takes defaults with L, F, C, S read from the data. A given
            config must match the data.
        kl_weight: factor on the KL part of the ELBO (1: eq. 22).
        init_scale: initial posterior sd of every weight (AutoNormal ``init_scale``).
        progress: show a tqdm bar.
        callback: see :data:`Callback`; True stops early.

    Raises:
        ConfigError: unknown variant, bad hyperparameters, or weights that do not suit the variant.
        DataError: inputs of the wrong shape, non-finite, or RUL outside [0, 1].
        ProbrulError: the loss became non-finite.
    """
    if variant not in VARIANTS:
        raise ConfigError(f"variant must be one of {', '.join(VARIANTS)}, was {variant!r}")
    spec = VARIANTS[variant]
    _check_hyper(
        alpha=alpha, iterations=iterations, batch_size=batch_size, lr=lr, kl_weight=kl_weight, init_scale=init_scale
    )
    regions, target_f, target_v = _check_data(source, target)
    weights = _check_weights(region_weights, spec, variant, len(regions))
    f0, v0 = regions[0][0], regions[0][1]
    if config is None:
        if f0.ndim != 3 or v0.ndim != 4:
            raise DataError(
                f"source[0]: features must be (n, L, F) and images (n, C, S, S), got {tuple(f0.shape)} and {tuple(v0.shape)}"
            )
        config = BDDNConfig(n_features=f0.shape[2], in_channels=v0.shape[1], seq_len=f0.shape[1], image_size=v0.shape[2])
    net = BDDN(config)
    for k, (f, v, _) in enumerate(regions):
        _named(lambda: net.check_inputs(f, v), f"source[{k}]")
    _named(lambda: net.check_inputs(target_f, target_v), "target")
    if spec.pooled:
        regions = [tuple(torch.cat(parts) for parts in zip(*regions))]
    n_regions = len(regions)
    n_target_batch = batch_size // 2
    if batch_size - n_target_batch < n_regions:
        raise ConfigError(
            f"batch_size must be at least {2 * n_regions - 1} for {n_regions} source regions (one source row each, "
            f"half the batch target), was {batch_size}"
        )

    # stratified source batch: b_k rows of region k, each standing for N_k / b_k samples
    n_source_batch = batch_size - n_target_batch
    per_region = [n_source_batch // n_regions + (k < n_source_batch % n_regions) for k in range(n_regions)]
    sizes = [len(r[2]) for r in regions]
    n_source = sum(sizes)
    obs_scale = torch.cat([torch.full((b,), n / b) for n, b in zip(sizes, per_region)])
    region_of_row = torch.cat([torch.full((b,), k) for k, b in enumerate(per_region)])
    all_rul = [r[2] for r in regions]

    adversarial = spec.adaptation == "adversarial"
    names = ("loss", "regression", "domain", "noise_scale")
    history: dict[str, list] = {k: [] for k in names} | {"bce": []}
    # inputs are checked above; Pyro's own validation would cost about a third of each step
    with torch.random.fork_rng(), pyro.get_param_store().scope() as state, pyro.validation_enabled(False):
        torch.manual_seed(seed)
        batches = torch.Generator().manual_seed(seed)
        guide = _make_guide(net, init_scale)
        _setup_guide(net, guide)
        discriminators = _make_discriminators(n_regions if adversarial else 0, config)
        optimiser = torch.optim.Adam([*guide.parameters(), *discriminators.parameters()], lr=lr)
        net.train()
        bar = tqdm(range(iterations), desc=f"fit_bddn {variant}", disable=not progress, leave=False)
        for it in bar:
            src = [torch.randint(n, (b,), generator=batches) for n, b in zip(sizes, per_region)]
            tgt = torch.randint(len(target_f), (n_target_batch,), generator=batches)
            feats = torch.cat([r[0][i] for r, i in zip(regions, src)] + [target_f[tgt]])
            imgs = torch.cat([r[1][i] for r, i in zip(regions, src)] + [target_v[tgt]])
            rul = torch.cat([y[i] for y, i in zip(all_rul, src)])

            neg_elbo, out = elbo_loss(net, guide, feats, imgs, rul, obs_scale=obs_scale, kl_weight=kl_weight)
            regression = neg_elbo / n_source
            fused_s, fused_t = out.fused[:n_source_batch], out.fused[n_source_batch:]
            if adversarial:
                domain, bce = domain_loss(fused_s, region_of_row, fused_t, discriminators, weights)
            else:
                domain, bce = mmd2(fused_s, fused_t), torch.zeros(0)
            loss = regression + alpha * domain
            if not bool(torch.isfinite(loss)):
                raise ProbrulError(f"fit_bddn: the loss became {float(loss)} at iteration {it}; lower lr (was {lr})")
            optimiser.zero_grad()
            loss.backward()
            optimiser.step()

            record = {k: float(x.detach()) for k, x in zip(names, (loss, regression, domain, out.noise_scale))}
            for k in names:
                history[k].append(record[k])
            history["bce"].append(bce.detach().numpy())
            if it % 10 == 0:
                bar.set_postfix(loss=f"{record['loss']:.4g}", noise=f"{record['noise_scale']:.3g}")
            if callback is not None and callback(it, record):
                break
        bar.close()
    settings = dict(
        alpha=float(alpha), iterations=int(iterations), iterations_run=len(history["loss"]), batch_size=int(batch_size),
        lr=float(lr), seed=int(seed), kl_weight=float(kl_weight), init_scale=float(init_scale),
    )
    return FittedBDDN(
        config=config,
        variant=variant,
        region_weights=weights.numpy().astype(np.float64),
        history={k: np.asarray(v, dtype=np.float64) for k, v in history.items()},
        settings=settings,
        net=net,
        guide=guide,
        discriminators=discriminators,
        param_state=state,
    )


def elbo_loss(
    net: BDDN,
    guide,
    features: torch.Tensor,
    images: torch.Tensor,
    rul: torch.Tensor,
    *,
    obs_scale: torch.Tensor | float | None = None,
    kl_weight: float = 1.0,
) -> tuple[torch.Tensor, BDDNOutput]:
    """-ELBO from one guide draw (eq. 23 with one sample), and the model's output for that draw.

    Same estimator as ``Trace_ELBO().differentiable_loss(net, guide, ...)`` (every site is
    reparameterised): ``-(log p(rul | w) + kl_weight * (log p(w) - log q(w)))``, the
    log-likelihood scaled by ``obs_scale``. The returned fused features belong to the same
    weight draw, so the adversarial term needs no second forward pass.
    """
    guide_trace = poutine.trace(guide).get_trace(features, images, rul, obs_scale)
    model_trace = poutine.trace(poutine.replay(net, trace=guide_trace)).get_trace(features, images, rul, obs_scale)
    log_lik = model_trace.log_prob_sum(lambda name, site: site["is_observed"])  # scaled by obs_scale
    log_prior = model_trace.log_prob_sum(lambda name, site: not site["is_observed"])
    log_q = guide_trace.log_prob_sum()
    return -(log_lik + kl_weight * (log_prior - log_q)), model_trace.nodes["_RETURN"]["value"]


def domain_loss(
    fused_source: torch.Tensor,
    region_of_row: torch.Tensor,
    fused_target: torch.Tensor,
    discriminators: Sequence[nn.Module],
    weights: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``sum_k w_k BCE_k`` through a gradient reversal (eqs. 25-27), and the (K,) BCE_k values.

    BCE_k: D_k tells region k's source rows (label 1) from the target rows (label 0), class
    balanced (half the mean over each). A region with weight 0 is skipped, so its discriminator
    gets no gradient. Minimising the sum trains each D_k to separate and, through the reversal,
    the feature extractor to confuse it.
    """
    source_r, target_r = grad_reverse(fused_source), grad_reverse(fused_target)
    total = fused_source.new_zeros(())
    bce = fused_source.new_zeros(len(discriminators))
    for k, disc in enumerate(discriminators):
        rows = region_of_row == k
        if float(weights[k]) == 0.0 or not bool(rows.any()):
            continue
        logit_s, logit_t = disc(source_r[rows]), disc(target_r)
        loss_k = 0.5 * (
            F.binary_cross_entropy_with_logits(logit_s, torch.ones_like(logit_s))
            + F.binary_cross_entropy_with_logits(logit_t, torch.zeros_like(logit_t))
        )
        total = total + weights[k] * loss_k
        bce[k] = loss_k.detach()
    return total, bce


def _make_guide(net: BDDN, init_scale: float) -> AutoNormal:
    return AutoNormal(net, init_loc_fn=init_loc, init_scale=init_scale)


def _setup_guide(net: BDDN, guide: AutoNormal) -> None:
    """Create the guide's parameters in the current param store (one call on a 2-row dummy)."""
    cfg = net.config
    f = torch.zeros(2, cfg.seq_len, cfg.n_features + cfg.elapsed_input)
    v = torch.zeros(2, cfg.in_channels, cfg.image_size, cfg.image_size)
    guide(f, v, torch.zeros(2), None)


def _make_discriminators(n: int, config: BDDNConfig) -> nn.ModuleList:
    return nn.ModuleList(Discriminator(config.fused_dim, config.disc_hidden) for _ in range(n))


def _forward_chunks(model, f: torch.Tensor, v: torch.Tensor, chunk_size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean RUL (n,) and noise sd of one (conditioned) network, in chunks of rows."""
    means, noise = [], None
    for start in range(0, len(f), chunk_size):
        out = model(f[start : start + chunk_size], v[start : start + chunk_size])
        means.append(out.mean)
        noise = out.noise_scale
    return torch.cat(means), noise


def _check_hyper(**values) -> None:
    for name in ("iterations", "batch_size"):
        if not (isinstance(values[name], int) and values[name] >= 1):
            raise ConfigError(f"{name} must be a positive integer, was {values[name]!r}")
    if values["batch_size"] < 2:
        raise ConfigError(f"batch_size must be >= 2 (source and target rows), was {values['batch_size']!r}")
    for name in ("lr", "kl_weight", "init_scale"):
        if not values[name] > 0:
            raise ConfigError(f"{name} must be positive, was {values[name]!r}")
    if not values["alpha"] >= 0:
        raise ConfigError(f"alpha must be >= 0, was {values['alpha']!r}")


def _check_data(source, target) -> tuple[list[tuple[torch.Tensor, ...]], torch.Tensor, torch.Tensor]:
    if isinstance(source, (str, bytes)) or not isinstance(source, Sequence) or len(source) == 0:
        raise DataError("source must be a non-empty list of (features, images, rul) regions")
    regions = []
    for k, region in enumerate(source):
        if not (isinstance(region, (tuple, list)) and len(region) == 3):
            raise DataError(f"source[{k}] must be a (features, images, rul) tuple or SourceRegion")
        f, v, y = (_as_float32(x, f"source[{k}].{n}") for x, n in zip(region, ("features", "images", "rul")))
        if y.ndim != 1 or len(y) != len(f) or len(y) == 0:
            raise DataError(f"source[{k}].rul must have shape ({len(f)},), one label per row, got {tuple(y.shape)}")
        if not bool(((y >= 0) & (y <= 1)).all()):
            raise DataError(
                f"source[{k}].rul must be the normalised RUL in [0, 1], got range [{float(y.min())}, {float(y.max())}]"
            )
        regions.append((f, v, y))
    if not (isinstance(target, (tuple, list)) and len(target) == 2):
        raise DataError("target must be a (features, images) tuple")
    target_f, target_v = _as_float32(target[0], "target.features"), _as_float32(target[1], "target.images")
    if len(target_f) == 0:
        raise DataError("target holds no rows")
    return regions, target_f, target_v


def _check_weights(region_weights, spec: Variant, variant: str, n_regions: int) -> torch.Tensor:
    if not spec.physics_weights:
        if region_weights is not None:
            raise ConfigError(f"variant {variant!r} weighs its discriminators uniformly; pass region_weights=None")
        n = 1 if spec.pooled else n_regions
        return torch.full((n,), 1.0 / n)
    if region_weights is None:
        raise ConfigError(
            f"variant {variant!r} needs region_weights, the eq. 28 weights of its {n_regions} source regions "
            "(probrul.inference.mmd.physics_weights)"
        )
    w = torch.as_tensor(np.asarray(region_weights, dtype=np.float64)).to(torch.float32)
    if w.shape != (n_regions,):
        raise ConfigError(f"region_weights must have one weight per source region ({n_regions}), got shape {tuple(w.shape)}")
    if not bool(torch.isfinite(w).all() & (w >= 0).all()) or abs(float(w.sum()) - 1.0) > 1e-4:
        raise ConfigError(f"region_weights must be finite, >= 0 and sum to 1 (pass w / w.sum()), was {w.tolist()}")
    return w


def _named(check: Callable[[], Any], name: str) -> None:
    try:
        check()
    except DataError as err:
        raise DataError(f"{name}: {err}") from None
