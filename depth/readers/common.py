"""What every real-dataset reader returns, and image file helpers shared by the readers."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np


@dataclass
class RealSample:
    """One test image of a real dataset with its ground truth, as read from disk (uncropped).

    Protocols (``depth.protocols``) crop and resize; readers only convert units.
    """

    name: str
    """Identifier of the image inside its dataset (e.g. the split-file line)."""
    rgb: np.ndarray | None
    """``(H, W, 3)`` uint8 RGB image, or None when only ground truth was asked for."""
    depth: np.ndarray
    """``(h, w)`` float64 true depth [m]; 0 marks pixels without depth. ``(h, w)`` may differ from
    ``(H, W)`` (Make3D's depth grid is 55 x 305)."""
    K: np.ndarray | None = None
    """``(3, 3)`` intrinsics of ``rgb`` in pixels, when the dataset gives them."""
    baseline: float | None = None
    """Stereo baseline [m], when the dataset gives it."""


def read_png16(path: str | Path) -> np.ndarray:
    """``(H, W)`` uint16 single-channel PNG exactly as stored."""
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read PNG {path}")
    if img.dtype != np.uint16 or img.ndim != 2:
        raise ValueError(
            f"{path}: expected a 16-bit single-channel PNG, got {img.dtype} {img.shape}"
        )
    return img


def first_existing(candidates: list[Path]) -> Path:
    """The first path of ``candidates`` that exists; FileNotFoundError naming them all if none."""
    for c in candidates:
        if c.exists():
            return c
    raise FileNotFoundError("none of these exist: " + ", ".join(str(c) for c in candidates))
