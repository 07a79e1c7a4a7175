"""Monodepth2's U-Net depth decoder, the baseline of the paper's ablations (Table V).

Five up-sampling stages i = 4..0 with 256, 128, 64, 32, 16 channels: conv3x3 + ELU, nearest
up-sampling to the next finer scale, concatenation of the encoder feature of that scale (skip
connection), conv3x3 + ELU; a sigmoid disparity head at each output scale.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from depth.networks.blocks import disparity_head

DECODER_CHANNELS = (16, 32, 64, 128, 256)


class ConvELU(nn.Module):
    """Reflection-padded conv3x3 followed by ELU: ``(B, C_in, H, W) -> (B, C_out, H, W)``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.conv = nn.Conv2d(in_channels, out_channels, 3)
        self.act = nn.ELU(inplace=True)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.act(self.conv(F.pad(x, (1, 1, 1, 1), mode="reflect")))


def scale_sizes(image_size: Sequence[int], levels: int = 6) -> list[tuple[int, int]]:
    """Spatial size at scale s = 0..levels-1 (stride 2**s): every stride-2 layer of the
    encoders rounds up, so size_s = ceil(size_{s-1} / 2)."""
    h, w = int(image_size[0]), int(image_size[1])
    sizes = [(h, w)]
    for _ in range(levels - 1):
        h, w = (h + 1) // 2, (w + 1) // 2
        sizes.append((h, w))
    return sizes


class UNetDecoder(nn.Module):
    """Monodepth2's decoder over encoder features (finest first) with the given strides.

    ``forward(features, image_size)`` returns ``{s: disp_s}`` for each ``s`` in ``scales``,
    ``disp_s`` ``(B, 1, ceil(H / 2**s), ceil(W / 2**s))`` in (0, 1). Stage s concatenates the
    encoder feature of stride 2**s when there is one: strides 2..16 always, stride 1 when the
    encoder has the full-scale branch ("baseline + full-scale branch", Table V).

    Args:
        enc_channels, enc_strides: encoder widths and strides, finest first; the coarsest
            stride must be 32.
        scales: output scales (Monodepth2: 0, 1, 2, 3).
    """

    def __init__(
        self,
        enc_channels: Sequence[int],
        enc_strides: Sequence[int],
        scales: Sequence[int] = (0, 1, 2, 3),
    ) -> None:
        super().__init__()
        if enc_strides[-1] != 32:
            raise ValueError(
                f"the coarsest encoder feature must have stride 32, got {enc_strides[-1]}"
            )
        self.scales = tuple(sorted(scales))
        self.skip_index = {s.bit_length() - 1: k for k, s in enumerate(enc_strides[:-1])}
        ch = DECODER_CHANNELS
        stages = []
        for i in range(4, -1, -1):
            in_ch = enc_channels[-1] if i == 4 else ch[i + 1]
            skip = enc_channels[self.skip_index[i]] if i in self.skip_index else 0
            stages.append(nn.ModuleList([ConvELU(in_ch, ch[i]), ConvELU(ch[i] + skip, ch[i])]))
        # upconv[k] is stage i = 4 - k (Monodepth2's order).
        self.upconv = nn.ModuleList(stages)
        self.dispconv = nn.ModuleDict({str(s): nn.Conv2d(ch[s], 1, 3) for s in self.scales})

    def forward(
        self, features: Sequence[torch.Tensor], image_size: Sequence[int]
    ) -> dict[int, torch.Tensor]:
        sizes = scale_sizes(image_size)
        out: dict[int, torch.Tensor] = {}
        x = features[-1]
        for k, (first, second) in enumerate(self.upconv):
            i = 4 - k
            x = F.interpolate(first(x), size=sizes[i], mode="nearest")
            if i in self.skip_index:
                x = torch.cat([x, features[self.skip_index[i]]], 1)
            x = second(x)
            if i in self.scales:
                head = self.dispconv[str(i)]
                out[i] = disparity_head(head, x)
        return out

    def released_prefixes(self) -> dict[str, str]:
        """Our prefixes -> Monodepth2's ``decoder.{idx}``: upconv (i, 0), upconv (i, 1) for
        i = 4..0 (indices 0-9), then the disparity convs in scale order; each conv sits in a
        padded-conv module, hence ``decoder.{idx}.conv.conv`` / ``decoder.{idx}.conv``."""
        out = {}
        for k in range(5):
            out[f"upconv.{k}.0.conv"] = f"decoder.{2 * k}.conv.conv"
            out[f"upconv.{k}.1.conv"] = f"decoder.{2 * k + 1}.conv.conv"
        for n, s in enumerate(self.scales):
            out[f"dispconv.{s}"] = f"decoder.{10 + n}.conv"
        return out

    released_ignored_prefixes: tuple[str, ...] = ()
