"""PoseNet of Monodepth2, used by BDEdepth for monocular training (paper §IV-B).

A ResNet18 on a pair of frames stacked along channels (6 inputs), and a small decoder:
squeeze 1x1 -> 256, two 3x3 convs, 1x1 -> 6 per prediction, mean over space, x 0.01.
"""

from __future__ import annotations

import os

import torch
from torch import nn

from depth.networks.resnet_encoder import ResNetEncoder

# Small outputs at initialisation keep the first warps close to identity (Monodepth2).
POSE_OUTPUT_SCALE = 0.01


class PoseDecoder(nn.Module):
    """``(B, C, h, w)`` coarsest encoder feature -> axis-angle ``(B, 3)`` and translation
    ``(B, 3)``.

    ``predictions`` is the number of 6-vectors the last conv produces; only the first is
    returned. It is 1 here; BDEdepth's released files were trained with 2 (12 channels), and
    loading builds whatever the file holds.
    """

    def __init__(self, in_channels: int = 512, predictions: int = 1) -> None:
        super().__init__()
        self.predictions = predictions
        self.squeeze = nn.Conv2d(in_channels, 256, 1)
        self.conv1 = nn.Conv2d(256, 256, 3, padding=1)
        self.conv2 = nn.Conv2d(256, 256, 3, padding=1)
        self.out = nn.Conv2d(256, 6 * predictions, 1)
        self.relu = nn.ReLU()

    def forward(self, feature: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = self.relu(self.squeeze(feature))
        x = self.relu(self.conv1(x))
        x = self.relu(self.conv2(x))
        x = self.out(x).mean(dim=(2, 3))
        x = POSE_OUTPUT_SCALE * x.reshape(-1, self.predictions, 6)[:, 0]
        return x[:, :3], x[:, 3:]

    def released_prefixes(self) -> dict[str, str]:
        """Our prefixes -> Monodepth2's ``net.{0..3}``."""
        return {"squeeze": "net.0", "conv1": "net.1", "conv2": "net.2", "out": "net.3"}

    released_ignored_prefixes: tuple[str, ...] = ()


class PoseNet(nn.Module):
    """Relative pose of two frames: ``forward(first, second)`` with images ``(B, 3, H, W)`` in
    [0, 1], in temporal order, returns ``(axis_angle, translation)``, each ``(B, 3)``; turn them
    into a 4x4 ``T_t_to_s`` with ``depth.geometry.pose_vec_to_matrix`` (``invert=True`` when
    the source frame comes first, as Monodepth2 does).

    Args:
        pretrained: a local torchvision ``resnet18`` ImageNet file; the stem filters are
            duplicated over the two frames and halved.
        predictions: see ``PoseDecoder``.
    """

    def __init__(
        self, pretrained: str | os.PathLike[str] | None = None, predictions: int = 1
    ) -> None:
        super().__init__()
        self.encoder = ResNetEncoder(in_channels=6, full_scale=False, pretrained=pretrained)
        self.decoder = PoseDecoder(self.encoder.channels[-1], predictions)

    def forward(
        self, first: torch.Tensor, second: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        return self.decoder(self.encoder(torch.cat([first, second], 1))[-1])
