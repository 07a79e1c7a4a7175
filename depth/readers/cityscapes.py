"""Cityscapes test set (Cordts et al. 2016): 1525 images, 1024 x 2048.

On-disk layout, as distributed::

    <root>/leftImg8bit/test/<city>/<frame>_leftImg8bit.png      (or leftImg8bit_sequence/)
    <root>/disparity/test/<city>/<frame>_disparity.png          uint16
    <root>/camera/test/<city>/<frame>_camera.json               {"extrinsic": {"baseline": ..},
                                                                 "intrinsic": {"fx", "fy", "u0", "v0"}}

Disparity PNG value ``p``: ``p = 0`` is invalid, else disparity ``d = (p - 1) / 256`` [px], and
depth ``= baseline * fx / d`` [m] (``d = 0`` is invalid too). The paper evaluates on ManyDepth's
exported ground truth, a folder of ``000_depth.npy`` ... ``1524_depth.npy`` in split order; both
are read. A split-file line reads ``<city> <frame>`` (e.g. ``berlin berlin_000000_000019``).
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from depth.readers.common import RealSample, first_existing, read_png16
from simdepth.io import read_rgb

CITYSCAPES_N_TEST: int = 1525
CITYSCAPES_DISPARITY_SCALE: float = 256.0


def read_cityscapes_camera(path: str | Path) -> tuple[np.ndarray, float]:
    """``(K, baseline)``: ``(3, 3)`` intrinsics [px] and stereo baseline [m] of a camera JSON."""
    cam = json.loads(Path(path).read_text())
    intr = cam["intrinsic"]
    K = np.array(
        [[intr["fx"], 0.0, intr["u0"]], [0.0, intr["fy"], intr["v0"]], [0.0, 0.0, 1.0]],
        dtype=np.float64,
    )
    return K, float(cam["extrinsic"]["baseline"])


def disparity_png_to_depth(raw: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """``(H, W)`` float64 depth [m] from a raw uint16 Cityscapes disparity image; 0 = invalid."""
    p = raw.astype(np.float64)
    disp = np.where(p > 0, (p - 1.0) / CITYSCAPES_DISPARITY_SCALE, 0.0)
    depth = np.zeros_like(disp)
    ok = disp > 0
    depth[ok] = baseline * fx / disp[ok]
    return depth


def read_cityscapes_split(path: str | Path) -> list[tuple[str, str]]:
    """``(city, frame)`` pairs of a split file."""
    out = []
    for i, line in enumerate(Path(path).read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 2:
            raise ValueError(f"{path}:{i}: expected '<city> <frame>', got {line!r}")
        out.append((parts[0], parts[1]))
    return out


def iter_cityscapes(
    root: str | Path,
    split_file: str | Path,
    *,
    gt_dir: str | Path | None = None,
    split: str = "test",
    with_rgb: bool = True,
) -> Iterator[RealSample]:
    """Samples of a Cityscapes split: depth from ``gt_dir``'s ``NNN_depth.npy`` files (ManyDepth's
    export, indexed by line number) when given, else from the disparity PNGs and camera JSONs."""
    root = Path(root)
    for i, (city, frame) in enumerate(read_cityscapes_split(split_file)):
        K, baseline = read_cityscapes_camera(
            root / "camera" / split / city / f"{frame}_camera.json"
        )
        if gt_dir is not None:
            depth = np.load(Path(gt_dir) / f"{i:03d}_depth.npy").astype(np.float64)
        else:
            raw = read_png16(root / "disparity" / split / city / f"{frame}_disparity.png")
            depth = disparity_png_to_depth(raw, K[0, 0], baseline)
        rgb = None
        if with_rgb:
            name = f"{frame}_leftImg8bit.png"
            rgb = read_rgb(
                first_existing(
                    [
                        root / folder / split / city / name
                        for folder in ("leftImg8bit", "leftImg8bit_sequence")
                    ]
                )
            )
        yield RealSample(f"{city} {frame}", rgb, depth, K, baseline)
