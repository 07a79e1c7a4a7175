"""The DepthNet: an encoder (ResNet18 or HRNet18, optionally with the full-scale branch) and a
decoder (BDEdepth's grid decoder or Monodepth2's U-Net), configured by one dataclass."""

from __future__ import annotations

import os
from dataclasses import asdict, dataclass, field
from typing import Literal

import torch
from torch import nn

from depth.networks.grid_decoder import GridDecoder
from depth.networks.hrnet_encoder import HRNetEncoder
from depth.networks.resnet_encoder import ResNetEncoder
from depth.networks.unet_decoder import UNetDecoder

Backbone = Literal["resnet18", "hrnet18"]
Decoder = Literal["grid", "unet"]
BACKBONES: tuple[str, ...] = ("resnet18", "hrnet18")
DECODERS: tuple[str, ...] = ("grid", "unet")

# Inputs smaller than this leave the stride-32 level without a pixel to spare.
MIN_INPUT_SIZE = 32


@dataclass(frozen=True)
class DepthNetConfig:
    """Architecture of a DepthNet (what a checkpoint records to rebuild it)."""

    backbone: Backbone = "resnet18"
    """Encoder trunk: ``resnet18`` or ``hrnet18`` (W18-C)."""
    decoder: Decoder = "grid"
    """``grid`` (BDEdepth, §III-C) or ``unet`` (Monodepth2, the ablations' baseline)."""
    full_scale: bool = True
    """Add the full-scale branch to the encoder (§III-C)."""
    scales: tuple[int, ...] = field(default=(0,))
    """Output scales s (stride 2**s). The grid decoder gives only 0; the U-Net any of 0..3."""
    columns: int = 3
    """Lateral blocks per row of the grid decoder (3 in the paper)."""

    def __post_init__(self) -> None:
        if self.backbone not in BACKBONES:
            raise ValueError(f"backbone must be one of {BACKBONES}, got {self.backbone!r}")
        if self.decoder not in DECODERS:
            raise ValueError(f"decoder must be one of {DECODERS}, got {self.decoder!r}")
        if self.decoder == "grid" and tuple(self.scales) != (0,):
            raise ValueError(
                f"the grid decoder predicts at full scale only, got scales {self.scales}"
            )
        if not self.scales or not set(self.scales) <= {0, 1, 2, 3}:
            raise ValueError(f"scales must be a non-empty subset of 0..3, got {self.scales}")
        object.__setattr__(self, "scales", tuple(sorted(int(s) for s in self.scales)))

    def to_dict(self) -> dict:
        d = asdict(self)
        d["scales"] = list(self.scales)
        return d


class DepthNet(nn.Module):
    """Images ``(B, 3, H, W)`` in [0, 1] -> ``{s: disp_s}``, ``disp_s`` ``(B, 1, ceil(H / 2**s),
    ceil(W / 2**s))`` in (0, 1); map it to depth with ``depth.geometry.disp_to_depth``.

    Any ``H, W >= 32`` works. Sizes that are multiples of 32 give exactly the released
    networks' computation; other sizes round up at each stride-2 layer and every up-sampling
    step resamples to the exact size of the finer level, so all outputs stay aligned with the
    input (``depth.DepthEstimator`` resizes images to the checkpoint's training size anyway).
    """

    def __init__(self, config: DepthNetConfig, encoder: nn.Module, decoder: nn.Module) -> None:
        super().__init__()
        self.config = config
        self.encoder = encoder
        self.decoder = decoder
        self.float32_decoder = False
        """Run the decoder in float32 when called under autocast (a training choice, not part
        of the architecture: ``train-depth --precision bf16-encoder``)."""

    def forward(self, image: torch.Tensor) -> dict[int, torch.Tensor]:
        h, w = image.shape[-2:]
        if image.dim() != 4 or image.shape[1] != 3:
            raise ValueError(f"expected images (B, 3, H, W), got {tuple(image.shape)}")
        if h < MIN_INPUT_SIZE or w < MIN_INPUT_SIZE:
            raise ValueError(
                f"input must be at least {MIN_INPUT_SIZE}x{MIN_INPUT_SIZE}, got {h}x{w}"
            )
        features = self.encoder(image)
        if self.float32_decoder and torch.is_autocast_enabled(image.device.type):
            with torch.autocast(image.device.type, enabled=False):
                return self.decoder([f.float() for f in features], (h, w))
        return self.decoder(features, (h, w))


def build_encoder(
    backbone: str, full_scale: bool = True, pretrained: str | os.PathLike[str] | None = None
) -> ResNetEncoder | HRNetEncoder:
    """The DepthNet encoder of ``backbone``; ``pretrained`` is a local ImageNet file."""
    if backbone == "resnet18":
        return ResNetEncoder(3, full_scale, pretrained)
    if backbone == "hrnet18":
        return HRNetEncoder(full_scale, pretrained)
    raise ValueError(f"backbone must be one of {BACKBONES}, got {backbone!r}")


def build_depth_net(
    backbone: str = "resnet18",
    decoder: str = "grid",
    full_scale: bool = True,
    pretrained: str | os.PathLike[str] | None = None,
    scales: tuple[int, ...] | None = None,
    columns: int = 3,
) -> DepthNet:
    """Build a DepthNet. The paper's detail-enhanced DepthNet is the default
    (``decoder="grid"``, ``full_scale=True``); Monodepth2's is ``decoder="unet",
    full_scale=False`` (``scales`` then defaults to 0..3).

    ``pretrained``: path of a local ImageNet state dict for the backbone (torchvision
    ``resnet18`` or official HRNet-W18-C); the full-scale branch copies its stem."""
    return depth_net_from_config(
        depth_net_config(backbone, decoder, full_scale, scales, columns), pretrained
    )


def depth_net_config(
    backbone: str = "resnet18",
    decoder: str = "grid",
    full_scale: bool = True,
    scales: tuple[int, ...] | None = None,
    columns: int = 3,
) -> DepthNetConfig:
    """The configuration :func:`build_depth_net` builds from these arguments."""
    if scales is None:
        scales = (0,) if decoder == "grid" else (0, 1, 2, 3)
    return DepthNetConfig(backbone, decoder, full_scale, tuple(scales), columns)  # type: ignore[arg-type]


def depth_net_from_config(
    config: DepthNetConfig, pretrained: str | os.PathLike[str] | None = None
) -> DepthNet:
    """Build the DepthNet that ``config`` describes."""
    enc = build_encoder(config.backbone, config.full_scale, pretrained)
    if config.decoder == "grid":
        dec: nn.Module = GridDecoder(enc.channels, enc.strides, config.columns)
    else:
        dec = UNetDecoder(enc.channels, enc.strides, config.scales)
    return DepthNet(config, enc, dec)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters (batch-norm running statistics are buffers, not counted)."""
    return sum(p.numel() for p in module.parameters())
