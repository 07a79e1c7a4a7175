"""ResNet18 encoder with BDEdepth's full-scale branch (paper §III-C).

Parameter names follow torchvision's ``resnet18`` (``conv1``, ``bn1``, ``layer1.0.conv1``, ...),
so ImageNet weights load from a local file; the classifier (``fc``) is not built.
"""

from __future__ import annotations

import os

import torch
from torch import nn

from depth.networks.blocks import BasicBlock, FullScaleBranch, init_backbone_, stack_blocks
from depth.networks.weights import load_state_strict, read_weights_file, unwrap_state_dict

# Monodepth2's input normalisation, kept by BDEdepth: x in [0, 1] -> (x - 0.45) / 0.225.
IMAGE_MEAN = 0.45
IMAGE_STD = 0.225

# Keys of an ImageNet classification checkpoint that no encoder uses.
RESNET_CLASSIFIER_PREFIXES = ("fc.",)


class ResNet18(nn.Module):
    """The ResNet18 trunk without its classifier.

    ``features(x)`` maps ``(B, C_in, H, W)`` to five maps at strides 2, 4, 8, 16, 32 with
    64, 64, 128, 256, 512 channels (spatial sizes ``ceil(H / s)``)."""

    channels = (64, 64, 128, 256, 512)

    def __init__(self, in_channels: int = 3) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_channels, 64, 7, stride=2, padding=3, bias=False)
        self.bn1 = nn.BatchNorm2d(64)
        self.relu = nn.ReLU(inplace=True)
        self.maxpool = nn.MaxPool2d(3, stride=2, padding=1)
        self.layer1 = stack_blocks(BasicBlock, 64, 64, 2)
        self.layer2 = stack_blocks(BasicBlock, 64, 128, 2, stride=2)
        self.layer3 = stack_blocks(BasicBlock, 128, 256, 2, stride=2)
        self.layer4 = stack_blocks(BasicBlock, 256, 512, 2, stride=2)
        init_backbone_(self)

    def features(self, x: torch.Tensor) -> list[torch.Tensor]:
        stem = self.relu(self.bn1(self.conv1(x)))
        f1 = self.layer1(self.maxpool(stem))
        f2 = self.layer2(f1)
        f3 = self.layer3(f2)
        return [stem, f1, f2, f3, self.layer4(f3)]

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        return self.features(x)


def load_resnet18_imagenet(
    trunk: ResNet18, path: str | os.PathLike[str], in_channels: int = 3
) -> list[str]:
    """Load torchvision's ImageNet ``resnet18`` weights from a local file into ``trunk``.

    For a trunk with ``in_channels = 3 * k`` (PoseNet: k = 2) the stem filters are repeated k
    times along the input axis and divided by k, so that k identical frames give the ImageNet
    response (Monodepth2). Returns the ignored (classifier) keys."""
    state = unwrap_state_dict(read_weights_file(path), f"ImageNet file {path}")
    if in_channels != 3 and "conv1.weight" in state:
        if in_channels % 3:
            raise ValueError(f"in_channels must be a multiple of 3, got {in_channels}")
        k = in_channels // 3
        state = dict(state)
        state["conv1.weight"] = torch.cat([state["conv1.weight"]] * k, 1) / k
    return load_state_strict(trunk, state, "ImageNet ResNet18", RESNET_CLASSIFIER_PREFIXES)


class FullScaleEncoder(nn.Module):
    """What the ResNet18 and HRNet18 encoders share: an ImageNet trunk ``self.backbone`` (its
    ``features(x)`` the features at strides 2-32, its stem ``conv1`` / ``bn1``) with the
    optional full-scale branch in front (paper §III-C), and the input normalisation."""

    def _add_full_scale(self, full_scale: bool, trunk_channels) -> None:
        # Built after the ImageNet weights are in, so that it copies the pretrained stem.
        self.full_scale = (
            FullScaleBranch(self.backbone.conv1, self.backbone.bn1) if full_scale else None
        )
        self.channels: list[int] = ([64] if full_scale else []) + list(trunk_channels)
        self.strides: list[int] = ([1] if full_scale else []) + [2, 4, 8, 16, 32]

    def forward(self, image: torch.Tensor) -> list[torch.Tensor]:
        x = (image - IMAGE_MEAN) / IMAGE_STD
        feats = self.backbone.features(x)
        if self.full_scale is not None:
            feats = [self.full_scale(x), *feats]
        return feats


class ResNetEncoder(FullScaleEncoder):
    """ResNet18 encoder of the DepthNet (and, with 6 input channels, of the PoseNet).

    Input: images ``(B, C_in, H, W)`` with values in [0, 1]; normalised here. Output: a list of
    features, finest first: with the full-scale branch six of them, at strides 1, 2, 4, 8, 16,
    32 with 64, 64, 64, 128, 256, 512 channels; without it the last five.

    Args:
        in_channels: 3 for one RGB image, 6 for an image pair (PoseNet).
        full_scale: add the full-scale branch (paper §III-C); off for the Monodepth2 baseline.
        pretrained: path of a local torchvision ``resnet18`` ImageNet state dict, or None.
    """

    def __init__(
        self,
        in_channels: int = 3,
        full_scale: bool = True,
        pretrained: str | os.PathLike[str] | None = None,
    ) -> None:
        super().__init__()
        self.backbone = ResNet18(in_channels)
        self.ignored_pretrained_keys: list[str] = []
        if pretrained is not None:
            self.ignored_pretrained_keys = load_resnet18_imagenet(
                self.backbone, pretrained, in_channels
            )
        self._add_full_scale(full_scale, ResNet18.channels)

    def released_prefixes(self) -> dict[str, str]:
        """Our module prefixes -> those of the released BDEdepth / Monodepth2 files, where the
        trunk is ``encoder.`` and the full-scale branch ``conv1`` / ``bn1``."""
        return {"backbone": "encoder", "full_scale.conv": "conv1", "full_scale.bn": "bn1"}

    # Keys of the released files that no network here uses (torchvision's classifier).
    released_ignored_prefixes = ("encoder.fc.",)
