"""Cost of the BDDN's CNN and of one training step, against a naive CNN, on CPU.

    python benchmarks/bench_bddn.py [--batch 256] [--threads N] [--repeat 5] [--write reports/benchmarks.md]

Every number is milliseconds per forward + backward pass of one batch of 80 x 80 one-channel
images, best of ``--repeat``, measured in this process; ratios are naive / probrul.

- naive: 3x3 conv 16 channels, stride 1, ReLU, 2x2 max-pool; 3x3 conv 32, ReLU, max-pool; then
  the same 5x5 average pool and linear map to 32 features as probrul's (torch ``nn`` layers).
- probrul CNN (deterministic): the layer shapes of ``BayesCNN`` as ``nn`` layers: 4x4 conv of
  stride 4, 3x3 conv of stride 2, 5x5 average pool, linear. Isolates the architecture.
- either, ``channels_last``: the same with channels-last input and weights.
- Bayesian CNN: ``BayesCNN`` (channels 8/16, the default, or 16/32, ``probrul.config``'s) with
  weights drawn from an ``AutoNormal`` guide, gradient to the guide's (mu, rho); it runs
  channels_last.
- training step: one iteration of ``fit_bddn`` (guide draw, GRU over L = 8 snapshots of 16
  features, CNN, ELBO, two discriminators through gradient reversal, backward), half the batch
  source and half target, as ``fit_bddn`` splits it.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import pyro
import torch
from torch import nn

from probrul.inference.train import _make_discriminators, _make_guide, _setup_guide, domain_loss, elbo_loss
from probrul.models.bddn import BDDN, BDDNConfig


def best_of(fn, repeat: int) -> float:
    fn()  # warm-up (oneDNN primitive creation)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * min(times)


def naive_cnn() -> nn.Module:
    return nn.Sequential(
        nn.Conv2d(1, 16, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.Conv2d(16, 32, 3, padding=1), nn.ReLU(), nn.MaxPool2d(2),
        nn.AdaptiveAvgPool2d(5), nn.Flatten(), nn.Linear(32 * 25, 32), nn.ReLU(),
    )


def probrul_cnn(channels=(8, 16)) -> nn.Module:
    c1, c2 = channels
    return nn.Sequential(
        nn.Conv2d(1, c1, 4, stride=4), nn.ReLU(),
        nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(),
        nn.AdaptiveAvgPool2d(5), nn.Flatten(), nn.Linear(c2 * 25, 32), nn.ReLU(),
    )


def module_step(module: nn.Module, images: torch.Tensor, channels_last: bool):
    if channels_last:
        module = module.to(memory_format=torch.channels_last)
        images = images.contiguous(memory_format=torch.channels_last)

    def step():
        module.zero_grad(set_to_none=True)
        module(images).sum().backward()

    return step


def bayes_cnn_step(config: BDDNConfig, images: torch.Tensor):
    net = BDDN(config)
    guide = _make_guide(net, 0.01)
    _setup_guide(net, guide)

    def step():
        draw = guide()
        out = pyro.poutine.condition(net.cnn, data={k: v for k, v in draw.items() if k.startswith("cnn.")})(images)
        out.sum().backward()

    return step


def training_step(config: BDDNConfig, batch: int):
    net = BDDN(config)
    guide = _make_guide(net, 0.01)
    _setup_guide(net, guide)
    discs = _make_discriminators(2, config)
    n_src = batch - batch // 2
    feats = torch.rand(batch, config.seq_len, config.n_features)
    imgs = torch.rand(batch, config.in_channels, config.image_size, config.image_size)
    rul = torch.rand(n_src)
    region = torch.arange(n_src) % 2
    weights = torch.tensor([0.5, 0.5])
    net.train()

    def step():
        neg_elbo, out = elbo_loss(net, guide, feats, imgs, rul, obs_scale=torch.full((n_src,), 4.0))
        domain, _ = domain_loss(out.fused[:n_src], region, out.fused[n_src:], discs, weights)
        (neg_elbo / 1000 + 0.25 * domain).backward()

    return step


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--write", default=None, help="replace this benchmark's section of a markdown file")
    args = parser.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    images = torch.rand(args.batch, 1, 80, 80)
    config = BDDNConfig()
    header = (
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, {platform.processor() or platform.machine()}, "
        f"batch {args.batch}, best of {args.repeat}, load average {os.getloadavg()[0]:.1f}"
    )
    print(header)
    rows = {}
    with pyro.get_param_store().scope(), pyro.validation_enabled(False):
        for cl in (False, True):
            tag = ", channels_last" if cl else ""
            rows[f"naive{tag}"] = best_of(module_step(naive_cnn(), images, cl), args.repeat)
            rows[f"probrul CNN (deterministic){tag}"] = best_of(module_step(probrul_cnn(), images, cl), args.repeat)
        rows["probrul CNN (deterministic), 16/32, channels_last"] = best_of(module_step(probrul_cnn((16, 32)), images, True), args.repeat)
        rows["Bayesian CNN (guide draw + backward)"] = best_of(bayes_cnn_step(config, images), args.repeat)
        config_wide = BDDNConfig(cnn_channels=(16, 32))
        rows["Bayesian CNN, 16/32"] = best_of(bayes_cnn_step(config_wide, images), args.repeat)
        rows["training step (ELBO + 2 discriminators)"] = best_of(training_step(config, args.batch), args.repeat)
    naive = rows["naive"]
    for name, ms in rows.items():
        print(f"{name:52s} {ms:8.1f} ms/batch   naive / this = {naive / ms:5.1f}")
    if args.write:
        from benchmarks_common import replace_section

        table = ["| path | ms per batch (forward + backward) | naive / this |", "|---|---|---|"]
        table += [f"| {name} | {ms:.1f} | {naive / ms:.1f}x |" for name, ms in rows.items()]
        threads = f" --threads {args.threads}" if args.threads else ""
        command = f"python benchmarks/bench_bddn.py --batch {args.batch}{threads} --repeat {args.repeat} --write {args.write}"
        replace_section(args.write, "Bayesian CNN and training step", command, "\n".join([*table, "", header + "."]))


if __name__ == "__main__":
    main()
