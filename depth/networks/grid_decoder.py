"""BDEdepth's grid decoder (paper §III-C, after GridNet).

One row per pyramid level, ``columns`` (3 in the paper) lateral blocks per row, and an
up-sampling block per (row, column) joining each row to the next finer one::

    row 5 (1/32):  L -> L -> L            (first L takes the encoder feature of that level)
                   |    |    |   U (bilinear x2, PReLU, conv3x3)
    row 4 (1/16):  L -+ L -+ L -+         (+: add the up-sampled output of the same column)
     ...
    row 0 (1/1):   L -+ L -+ L -+ -> conv3x3 -> sigmoid = disparity

A lateral block is PReLU, conv3x3, PReLU, conv3x3, with no identity skip. Rows run coarse to
fine; within a row the columns run in turn.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from depth.networks.blocks import PReLU, disparity_head

# Row width at full resolution; other rows are half the encoder width of their level.
FULL_SCALE_ROW_CHANNELS = 16


def row_channels(enc_channels: Sequence[int], enc_strides: Sequence[int]) -> list[int]:
    """Grid row widths: half the encoder width, 16 at stride 1 (ResNet18 with the full-scale
    branch: 16, 32, 32, 64, 128, 256; HRNet18: 16, 32, 9, 18, 36, 72)."""
    return [
        FULL_SCALE_ROW_CHANNELS if s == 1 else c // 2
        for c, s in zip(enc_channels, enc_strides, strict=True)
    ]


class LateralBlock(nn.Module):
    """PReLU -> conv3x3 -> PReLU -> conv3x3 at constant resolution: ``(B, C_in, H, W) ->
    (B, C_out, H, W)``."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.act1 = PReLU()
        self.conv1 = nn.Conv2d(in_channels, out_channels, 3, padding=1)
        self.act2 = PReLU()
        self.conv2 = nn.Conv2d(out_channels, out_channels, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.conv2(self.act2(self.conv1(self.act1(x))))


class UpsampleBlock(nn.Module):
    """Bilinear up-sampling -> PReLU -> conv3x3: ``(B, C_in, h, w) -> (B, C_out, H, W)``.

    Resamples to the explicit ``size`` of the finer row, which is exactly x2 when the input
    size is a multiple of 32 (then identical to ``nn.Upsample(scale_factor=2)``) and keeps the
    rows aligned otherwise (odd sizes round up at every stride-2 layer of the encoder)."""

    def __init__(self, in_channels: int, out_channels: int) -> None:
        super().__init__()
        self.act = PReLU()
        self.conv = nn.Conv2d(in_channels, out_channels, 3, padding=1)

    def forward(self, x: torch.Tensor, size: Sequence[int]) -> torch.Tensor:
        x = F.interpolate(x, size=tuple(size), mode="bilinear", align_corners=False)
        return self.conv(self.act(x))


class GridDecoder(nn.Module):
    """Grid decoder: encoder features (finest first, ``(B, C_i, H_i, W_i)``) -> disparity.

    ``forward(features, image_size)`` returns ``{0: disp}`` with ``disp`` ``(B, 1, H, W)`` in
    (0, 1), at full resolution only (paper §IV-B: one output scale). Without the full-scale
    branch the finest row is at 1/2 and its disparity is up-sampled bilinearly to ``image_size``.

    Args:
        enc_channels: encoder widths, finest first.
        enc_strides: encoder strides (1 for the full-scale branch, then 2, 4, ..., 32).
        columns: lateral blocks per row (3 in the paper).
    """

    def __init__(
        self, enc_channels: Sequence[int], enc_strides: Sequence[int], columns: int = 3
    ) -> None:
        super().__init__()
        self.rows = len(enc_channels)
        self.columns = columns
        self.row_channels = row_channels(enc_channels, enc_strides)
        ch = self.row_channels
        self.lateral = nn.ModuleList(
            nn.ModuleList(
                LateralBlock(enc_channels[i] if j == 0 else ch[i], ch[i]) for j in range(columns)
            )
            for i in range(self.rows)
        )
        # upsample[i][j] takes row i + 1 to row i in column j.
        self.upsample = nn.ModuleList(
            nn.ModuleList(UpsampleBlock(ch[i + 1], ch[i]) for _ in range(columns))
            for i in range(self.rows - 1)
        )
        self.disp_conv = nn.Conv2d(ch[0], 1, 3)  # reflection-padded in forward, as Monodepth2
        self._init_weights()

    def _init_weights(self) -> None:
        # Truncated normal, std 0.02, zero bias: BDEdepth's decoder initialisation.
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.trunc_normal_(m.weight, std=0.02)
                nn.init.zeros_(m.bias)

    def forward(
        self, features: Sequence[torch.Tensor], image_size: Sequence[int]
    ) -> dict[int, torch.Tensor]:
        # from_below[j]: column j's output of the row below, up-sampled to the current row.
        from_below: list[torch.Tensor | None] = [None] * self.columns
        for i in range(self.rows - 1, -1, -1):
            x = features[i]
            for j in range(self.columns):
                x = self.lateral[i][j](x)
                below = from_below[j]
                if below is not None:
                    x = x + below
                if i > 0:
                    from_below[j] = self.upsample[i - 1][j](x, features[i - 1].shape[-2:])
        disp = disparity_head(self.disp_conv, x)
        if tuple(disp.shape[-2:]) != tuple(image_size):
            disp = F.interpolate(disp, size=tuple(image_size), mode="bilinear", align_corners=False)
        return {0: disp}

    def released_prefixes(self) -> dict[str, str]:
        """Our module prefixes -> BDEdepth's ``decoder.{idx}``, numbered in construction order:
        for row i = 0..rows-1 and column j, lateral(i, j) then upsample(i, j) (rows below the
        coarsest), and after row 0 the disparity conv. Six rows give 34 modules, index 6 being
        the disparity conv. Inside a lateral block the released sub-modules are 0 PReLU, 1
        conv, 2 PReLU, 3 conv; inside an up-sampling block 1 PReLU, 2 conv (0 is the
        parameter-free ``nn.Upsample``); the disparity conv is ``conv`` (after a pad module)."""
        out: dict[str, str] = {}
        idx = 0
        for i in range(self.rows):
            for j in range(self.columns):
                for ours, theirs in (("act1", 0), ("conv1", 1), ("act2", 2), ("conv2", 3)):
                    out[f"lateral.{i}.{j}.{ours}"] = f"decoder.{idx}.{theirs}"
                idx += 1
                if i < self.rows - 1:
                    out[f"upsample.{i}.{j}.act"] = f"decoder.{idx}.1"
                    out[f"upsample.{i}.{j}.conv"] = f"decoder.{idx}.2"
                    idx += 1
            if i == 0:
                out["disp_conv"] = f"decoder.{idx}.conv"
                idx += 1
        return out

    released_ignored_prefixes: tuple[str, ...] = ()
