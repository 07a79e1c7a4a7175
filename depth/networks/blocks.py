"""Building blocks shared by the networks: residual blocks of the ResNet18 and HRNet18
encoders, the decoders' disparity head and PReLU.

Attribute names (``conv1``, ``bn1``, ``conv2``, ``bn2``, ``conv3``, ``bn3``, ``downsample``) are
those of torchvision's ResNet and of the official HRNet code, so ImageNet state dicts load
without renaming.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


def disparity_head(conv: nn.Conv2d, x: torch.Tensor) -> torch.Tensor:
    """``sigmoid(conv(reflection_pad(x)))``: a decoder's disparity ``(B, 1, H, W)`` from its last
    features ``(B, C, H, W)``, always computed in float32.

    Under bf16 autocast the sigmoid's output would be rounded to bf16, whose spacing near 0.5
    is 2^-8: the grid decoder's released initialisation (std 0.02) leaves its logits within
    about 1e-5 of 0 at step 0, so the disparity would be exactly 0.5 everywhere and the
    photometric loss would see no depth structure at all. In float32 the head is the same
    computation as without autocast. float32 is a floor: a float64 network stays float64."""
    dtype = torch.float64 if x.dtype == torch.float64 else torch.float32
    with torch.autocast(x.device.type, enabled=False):
        return torch.sigmoid(conv(F.pad(x.to(dtype), (1, 1, 1, 1), mode="reflect")))


class _PReLUFunction(torch.autograd.Function):
    """``prelu(x, w)`` with one shared slope, and a backward made of two fused passes.

    The same gradients as ``torch.prelu`` (``x > 0 ? g : w * g`` for the input, the sum of
    ``g * min(x, 0)`` for the slope), but on this CPU the native backward kernel takes about 20
    ms for a (4, 16, 96, 320) tensor where ``leaky_relu_backward`` plus a product and a sum take
    about 2.5 ms: in the grid decoder's training step that was 15 % of the time."""

    @staticmethod
    def forward(ctx, x: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
        ctx.save_for_backward(x, w)
        return torch.prelu(x, w)

    @staticmethod
    def backward(ctx, grad: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x, w = ctx.saved_tensors
        grad_x = torch.ops.aten.leaky_relu_backward(grad, x, w.item(), False)
        grad_w = (grad * x.clamp_max(0)).sum()
        return grad_x, grad_w.to(w.dtype).reshape(w.shape)


class PReLU(nn.PReLU):
    """``nn.PReLU`` with one slope (the same ``weight`` parameter, initial 0.25, and state-dict
    key), whose backward on the CPU goes through :class:`_PReLUFunction`. Under autocast it
    computes in the autocast dtype, as ``torch.prelu`` does; elsewhere it is ``nn.PReLU``."""

    def __init__(self) -> None:
        super().__init__(num_parameters=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        device = x.device.type
        if device != "cpu" or not torch.is_grad_enabled():
            return super().forward(x)
        if torch.is_autocast_enabled(device):
            x = x.to(torch.get_autocast_dtype(device))
        with torch.autocast(device, enabled=False):
            return _PReLUFunction.apply(x, self.weight.to(x.dtype))


def conv3x3(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    """3x3 convolution, zero padding 1, no bias (a batch norm follows)."""
    return nn.Conv2d(in_channels, out_channels, 3, stride=stride, padding=1, bias=False)


def conv1x1(in_channels: int, out_channels: int, stride: int = 1) -> nn.Conv2d:
    """1x1 convolution, no bias (a batch norm follows)."""
    return nn.Conv2d(in_channels, out_channels, 1, stride=stride, bias=False)


def projection(in_channels: int, out_channels: int, stride: int) -> nn.Sequential:
    """The shortcut projection of a residual block whose shape changes: 1x1 conv + BN.

    A ``Sequential`` on purpose: its parameters are named ``downsample.0`` / ``downsample.1``
    in both torchvision and HRNet checkpoints."""
    return nn.Sequential(conv1x1(in_channels, out_channels, stride), nn.BatchNorm2d(out_channels))


class BasicBlock(nn.Module):
    """Two 3x3 conv-BN layers with an identity (or projected) shortcut: ``(B, C_in, H, W) ->
    (B, C_out, H / stride, W / stride)``."""

    expansion = 1

    def __init__(self, in_channels: int, channels: int, stride: int = 1) -> None:
        super().__init__()
        out_channels = channels * self.expansion
        self.conv1 = conv3x3(in_channels, channels, stride)
        self.bn1 = nn.BatchNorm2d(channels)
        self.relu = nn.ReLU(inplace=True)
        self.conv2 = conv3x3(channels, out_channels)
        self.bn2 = nn.BatchNorm2d(out_channels)
        needs_projection = stride != 1 or in_channels != out_channels
        self.downsample = (
            projection(in_channels, out_channels, stride) if needs_projection else None
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + shortcut)


class Bottleneck(nn.Module):
    """1x1 reduce, 3x3, 1x1 expand (x4), each followed by BN, with a shortcut:
    ``(B, C_in, H, W) -> (B, 4 * channels, H / stride, W / stride)``."""

    expansion = 4

    def __init__(self, in_channels: int, channels: int, stride: int = 1) -> None:
        super().__init__()
        out_channels = channels * self.expansion
        self.conv1 = conv1x1(in_channels, channels)
        self.bn1 = nn.BatchNorm2d(channels)
        self.conv2 = conv3x3(channels, channels, stride)
        self.bn2 = nn.BatchNorm2d(channels)
        self.conv3 = conv1x1(channels, out_channels)
        self.bn3 = nn.BatchNorm2d(out_channels)
        self.relu = nn.ReLU(inplace=True)
        needs_projection = stride != 1 or in_channels != out_channels
        self.downsample = (
            projection(in_channels, out_channels, stride) if needs_projection else None
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shortcut = x if self.downsample is None else self.downsample(x)
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.relu(self.bn2(self.conv2(out)))
        out = self.bn3(self.conv3(out))
        return self.relu(out + shortcut)


def stack_blocks(
    block: type[BasicBlock] | type[Bottleneck],
    in_channels: int,
    channels: int,
    count: int,
    stride: int = 1,
) -> nn.Sequential:
    """``count`` blocks in a ``Sequential`` (names ``0``, ``1``, ...); only the first one
    changes the stride or the width."""
    layers = [block(in_channels, channels, stride)]
    layers += [block(channels * block.expansion, channels) for _ in range(count - 1)]
    return nn.Sequential(*layers)


def init_backbone_(module: nn.Module) -> None:
    """He initialisation (fan-out) of convolutions, unit/zero batch norms: the initialisation
    used when no ImageNet weights are given."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
        elif isinstance(m, nn.BatchNorm2d):
            nn.init.ones_(m.weight)
            nn.init.zeros_(m.bias)


class FullScaleBranch(nn.Module):
    """The full-scale branch of the detail-enhanced DepthNet (paper §III-C): a copy of the
    backbone's stem convolution with stride 1, its own batch norm, and a ReLU.

    ``(B, C_in, H, W) -> (B, C_out, H, W)``. The stem of BDEdepth's backbones keeps its stride
    and keeps feeding the backbone; this branch only adds a sixth, full-resolution level to the
    feature pyramid at the cost of one convolution.
    """

    def __init__(self, stem_conv: nn.Conv2d, stem_bn: nn.BatchNorm2d) -> None:
        super().__init__()
        k = stem_conv.kernel_size[0]
        self.conv = nn.Conv2d(
            stem_conv.in_channels, stem_conv.out_channels, k, stride=1, padding=k // 2, bias=False
        )
        self.bn = nn.BatchNorm2d(stem_conv.out_channels)
        self.relu = nn.ReLU(inplace=True)
        self.copy_from_stem(stem_conv, stem_bn)

    @torch.no_grad()
    def copy_from_stem(self, stem_conv: nn.Conv2d, stem_bn: nn.BatchNorm2d) -> None:
        """Copy the stem's convolution weights and batch-norm affine parameters (not its
        running statistics: the full-resolution feature has its own), as BDEdepth does."""
        self.conv.weight.copy_(stem_conv.weight)
        self.bn.weight.copy_(stem_bn.weight)
        self.bn.bias.copy_(stem_bn.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.relu(self.bn(self.conv(x)))
