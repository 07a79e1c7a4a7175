"""benchmarks.bench_train_ceiling: the convolution operation count it divides by."""

import torch
from torch import nn


def test_conv_flops_counts_forward_weight_and_needed_input_gradients():
    """A first convolution on an image (no input gradient) and a second on its output: the
    count is 2 x forward for the first, 3 x forward for the second, and nothing else."""
    from benchmarks.bench_train_ceiling import conv_flops

    first = nn.Conv2d(3, 8, 3, padding=1)
    second = nn.Conv2d(8, 4, 5, stride=2, padding=2, groups=2)
    image = torch.randn(2, 3, 12, 20)

    def step() -> None:
        x = torch.relu(first(image))
        second(x).sum().backward()

    from torch.nn.modules.module import _global_forward_hooks

    hooks = len(_global_forward_hooks)
    fwd_first = 2 * (2 * 8 * 12 * 20) * 3 * 9
    fwd_second = 2 * (2 * 4 * 6 * 10) * (8 // 2) * 25
    assert conv_flops(step) == 2 * fwd_first + 3 * fwd_second
    assert first.weight.grad is not None  # the step ran, backward included
    assert len(_global_forward_hooks) == hooks  # the counting hook is gone afterwards
