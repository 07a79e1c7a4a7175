"""Random DepthNet weights whose depth varies like a trained network's, for tests and
benchmarks: the default initialisation gives a disparity of about 0.5 everywhere, which hides
numerical differences (rounding, an engine's, a layout's) that a trained network shows."""

from __future__ import annotations

import torch
from torch import nn


@torch.no_grad()
def spread_weights_(
    net: nn.Module, seed: int = 0, probe_size: tuple[int, int] = (64, 96)
) -> nn.Module:
    """He-normal convolutions, random batch-norm statistics, and each disparity head scaled
    so that its pre-sigmoid output has a standard deviation of about 1.5 and mean 0 on a
    random ``probe_size`` image; in place, and returned. The training mode is kept."""
    g = torch.Generator().manual_seed(seed)
    for m in net.modules():
        if isinstance(m, nn.Conv2d):
            fan_in = m.in_channels * m.kernel_size[0] * m.kernel_size[1]
            m.weight.copy_(torch.randn(m.weight.shape, generator=g) * (2.0 / fan_in) ** 0.5)
            if m.bias is not None:
                m.bias.zero_()
        elif isinstance(m, nn.BatchNorm2d):
            m.running_mean.copy_(0.1 * torch.randn(m.running_mean.shape, generator=g))
            m.running_var.copy_(0.5 + torch.rand(m.running_var.shape, generator=g))
    heads = [m for m in net.modules() if isinstance(m, nn.Conv2d) and m.out_channels == 1]
    seen: dict[nn.Module, torch.Tensor] = {}
    hooks = [
        h.register_forward_hook(lambda mod, _i, out: seen.__setitem__(mod, out)) for h in heads
    ]
    was_training = net.training
    net.eval()
    net(torch.rand(1, 3, *probe_size, generator=g))
    for h in hooks:
        h.remove()
    for head in heads:
        std, mean = float(seen[head].std()), float(seen[head].mean())
        head.weight.mul_(1.5 / std)
        head.bias.copy_(torch.full_like(head.bias, -mean * 1.5 / std))
    net.train(was_training)
    return net
