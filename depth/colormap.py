"""Colourised depth maps for people: inverse depth through a perceptual colour map."""

from __future__ import annotations

import cv2
import numpy as np


def colorize_depth(
    depth: np.ndarray,
    vmin: float | None = None,
    vmax: float | None = None,
    colormap: int = cv2.COLORMAP_MAGMA,
) -> np.ndarray:
    """RGB uint8 ``(H, W, 3)`` picture of a depth map ``(H, W)`` (metres or any unit).

    Inverse depth is mapped linearly onto ``colormap`` (near bright, far dark), which spends
    the colours where a camera resolves depth best. ``vmin`` / ``vmax`` are the depths shown
    at the ends of the scale (default: the smallest and largest valid depth). Pixels without
    depth (0, negative, NaN, inf) are black.
    """
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"expected a depth map (H, W), got shape {d.shape}")
    valid = np.isfinite(d) & (d > 0)
    out = np.zeros((*d.shape, 3), dtype=np.uint8)
    if not valid.any():
        return out
    lo = float(d[valid].min()) if vmin is None else float(vmin)
    hi = float(d[valid].max()) if vmax is None else float(vmax)
    if not (lo > 0 and hi > 0):
        raise ValueError(f"vmin and vmax must be positive depths, got {lo} and {hi}")
    inv_far, inv_near = 1.0 / max(lo, hi), 1.0 / min(lo, hi)
    inv = np.zeros_like(d)
    inv[valid] = 1.0 / d[valid]
    span = inv_near - inv_far
    t = (inv - inv_far) / span if span > 0 else np.full_like(inv, 0.5)
    levels = np.round(np.clip(t, 0.0, 1.0) * 255.0).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(levels, colormap), cv2.COLOR_BGR2RGB)
    out[valid] = rgb[valid]
    return out
