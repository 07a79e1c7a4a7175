"""HRNet18 (W18-C) encoder with BDEdepth's full-scale branch (paper §III-C).

Parameter names follow the official HRNet-Image-Classification code (``conv1``, ``bn1``,
``conv2``, ``bn2``, ``layer1``, ``transition1..3``, ``stage2..4`` with ``branches`` and
``fuse_layers``), so its ImageNet checkpoints load from a local file; the classification head
(``incre_modules``, ``downsamp_modules``, ``final_layer``, ``classifier``) is not built.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from depth.networks.blocks import (
    BasicBlock,
    Bottleneck,
    init_backbone_,
    stack_blocks,
)
from depth.networks.resnet_encoder import FullScaleEncoder
from depth.networks.weights import load_state_strict, read_weights_file, unwrap_state_dict

HRNET_CLASSIFIER_PREFIXES = ("incre_modules.", "downsamp_modules.", "final_layer.", "classifier.")


@dataclass(frozen=True)
class StageSpec:
    """One HRNet stage: ``modules`` multi-resolution modules, each with one branch per entry of
    ``channels`` (finest first) of ``blocks`` basic blocks."""

    modules: int
    channels: tuple[int, ...]
    blocks: int = 4


# W18: branch widths 18, 36, 72, 144; stages 2-4 have 1, 4, 3 modules.
HRNET18_STAGES = (
    StageSpec(1, (18, 36)),
    StageSpec(4, (18, 36, 72)),
    StageSpec(3, (18, 36, 72, 144)),
)


def _conv_bn(in_ch: int, out_ch: int, kernel: int, stride: int, relu: bool) -> nn.Sequential:
    layers: list[nn.Module] = [
        nn.Conv2d(in_ch, out_ch, kernel, stride=stride, padding=kernel // 2, bias=False),
        nn.BatchNorm2d(out_ch),
    ]
    if relu:
        layers.append(nn.ReLU(inplace=True))
    return nn.Sequential(*layers)


class HRModule(nn.Module):
    """Parallel branches of basic blocks, then a fusion where every output resolution sums
    all branches: finer ones brought down by stride-2 3x3 convs, coarser ones by a 1x1 conv
    and bilinear up-sampling (``align_corners=True``, as in BDEdepth's HRNet)."""

    def __init__(self, channels: tuple[int, ...], blocks: int) -> None:
        super().__init__()
        self.branches = nn.ModuleList(stack_blocks(BasicBlock, c, c, blocks) for c in channels)
        n = len(channels)
        fuse: list[nn.ModuleList] = []
        for i in range(n):
            row: list[nn.Module | None] = []
            for j in range(n):
                if j > i:
                    row.append(_conv_bn(channels[j], channels[i], 1, 1, relu=False))
                elif j == i:
                    row.append(None)
                else:
                    # i - j stride-2 steps; all but the last keep branch j's width and a ReLU.
                    steps = [
                        _conv_bn(channels[j], channels[j], 3, 2, relu=True)
                        for _ in range(i - j - 1)
                    ]
                    steps.append(_conv_bn(channels[j], channels[i], 3, 2, relu=False))
                    row.append(nn.Sequential(*steps))
            fuse.append(nn.ModuleList(row))
        self.fuse_layers = nn.ModuleList(fuse)
        self.relu = nn.ReLU(inplace=True)

    def forward(self, xs: list[torch.Tensor]) -> list[torch.Tensor]:
        xs = [branch(x) for branch, x in zip(self.branches, xs, strict=True)]
        out = []
        for i, row in enumerate(self.fuse_layers):
            y = xs[i]
            for j, layer in enumerate(row):
                if j < i:
                    y = y + layer(xs[j])
                elif j > i:
                    up = F.interpolate(
                        layer(xs[j]), size=xs[i].shape[-2:], mode="bilinear", align_corners=True
                    )
                    y = y + up
            out.append(self.relu(y))
        return out


def _transition(prev: tuple[int, ...], cur: tuple[int, ...]) -> nn.ModuleList:
    """Adapters between stages: existing branches change width with a 3x3 conv only where
    needed (``None`` otherwise); each new, coarser branch is made from the coarsest previous
    output by stride-2 3x3 convs."""
    layers: list[nn.Module | None] = []
    for i, c in enumerate(cur):
        if i < len(prev):
            layers.append(_conv_bn(prev[i], c, 3, 1, relu=True) if prev[i] != c else None)
        else:
            n_steps = i + 1 - len(prev)
            steps = [
                _conv_bn(prev[-1], c if k == n_steps - 1 else prev[-1], 3, 2, relu=True)
                for k in range(n_steps)
            ]
            layers.append(nn.Sequential(*steps))
    return nn.ModuleList(layers)


class HRNet18(nn.Module):
    """HRNet-W18 trunk without its classification head.

    ``features(x)`` maps ``(B, 3, H, W)`` to five maps: the first stem conv's output (64
    channels, stride 2) and the four final branches (18, 36, 72, 144 channels at strides 4, 8,
    16, 32)."""

    channels = (64, 18, 36, 72, 144)

    def __init__(self, stages: tuple[StageSpec, ...] = HRNET18_STAGES) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(3, 64, 3, stride=2, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.conv2 = nn.Conv2d(64, 64, 3, stride=2, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.layer1 = stack_blocks(Bottleneck, 64, 64, 4)
        prev: tuple[int, ...] = (64 * Bottleneck.expansion,)
        for k, spec in enumerate(stages, start=1):
            setattr(self, f"transition{k}", _transition(prev, spec.channels))
            setattr(
                self,
                f"stage{k + 1}",
                nn.Sequential(*(HRModule(spec.channels, spec.blocks) for _ in range(spec.modules))),
            )
            prev = spec.channels
        self.num_stages = len(stages)
        init_backbone_(self)

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        stem = self.relu(self.bn1(self.conv1(x)))
        ys = [self.layer1(self.relu(self.bn2(self.conv2(stem))))]
        for k in range(1, self.num_stages + 1):
            transition: nn.ModuleList = getattr(self, f"transition{k}")
            xs = []
            for i, t in enumerate(transition):
                src = ys[i] if i < len(ys) else ys[-1]
                xs.append(src if t is None else t(src))
            for module in getattr(self, f"stage{k + 1}"):
                xs = module(xs)
            ys = xs
        return [stem, *ys]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        return self.features(x)


def load_hrnet18_imagenet(trunk: HRNet18, path: str | os.PathLike[str]) -> list[str]:
    """Load an official HRNet-W18-C ImageNet checkpoint from a local file into ``trunk``.
    Returns the ignored (classification head) keys."""
    state = unwrap_state_dict(read_weights_file(path), f"ImageNet file {path}")
    return load_state_strict(trunk, state, "ImageNet HRNet18", HRNET_CLASSIFIER_PREFIXES)


class HRNetEncoder(FullScaleEncoder):
    """HRNet18 encoder of the DepthNet.

    Input: images ``(B, 3, H, W)`` in [0, 1]; normalised here. Output, finest first: with the
    full-scale branch six features at strides 1, 2, 4, 8, 16, 32 with 64, 64, 18, 36, 72, 144
    channels; without it the last five.

    Args:
        full_scale: add the full-scale branch (a stride-1 copy of the 3x3 stem conv).
        pretrained: path of a local HRNet-W18-C ImageNet checkpoint, or None.
    """

    def __init__(
        self, full_scale: bool = True, pretrained: str | os.PathLike[str] | None = None
    ) -> None:
        super().__init__()
        self.backbone = HRNet18()
        self.ignored_pretrained_keys: list[str] = []
        if pretrained is not None:
            self.ignored_pretrained_keys = load_hrnet18_imagenet(self.backbone, pretrained)
        self._add_full_scale(full_scale, HRNet18.channels)

    def released_prefixes(self) -> dict[str, str]:
        """Our module prefixes -> those of the released BDEdepth files: trunk ``encoder.``,
        full-scale branch ``context_conv`` / ``context_bn``."""
        return {
            "backbone": "encoder",
            "full_scale.conv": "context_conv",
            "full_scale.bn": "context_bn",
        }

    released_ignored_prefixes = tuple("encoder." + p for p in HRNET_CLASSIFIER_PREFIXES)
