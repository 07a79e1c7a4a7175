"""What the mapping planner does to a depth image before it maps it: a median over the
readings only (:func:`masked_median`), the depth's scale from the floor it sees
(:func:`floor_scale`), a median along image columns over obstacle readings
(:func:`column_median`) and the readings on depth edges (:func:`depth_edges`)."""

from __future__ import annotations

import cv2
import numpy as np


def masked_median(levels: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` x ``k`` median of uint8 depth ``levels`` (H, W) over the readings only (level
    0: none), edges replicated; a pixel without a reading keeps none. Where every pixel has
    one it is OpenCV's ``medianBlur`` (and runs as that); with dropped pixels in a window the
    median of the rest, not one pulled towards the zeros (towards near depth), and where
    fewer than half of the window have a reading, the pixel's own."""
    levels = np.ascontiguousarray(levels)
    if levels.all():
        return cv2.medianBlur(levels, k)
    h, w = levels.shape
    window = np.lib.stride_tricks.sliding_window_view(np.pad(levels, k // 2, mode="edge"), (k, k))
    window = window.reshape(h, w, k * k)
    n = np.count_nonzero(window, axis=-1)
    # Sorted, the zeros come first: the readings' median sits n // 2 places past them.
    rank = np.minimum(k * k - n + np.maximum(n - 1, 0) // 2, k * k - 1)
    out = np.take_along_axis(np.sort(window, axis=-1), rank[..., None], -1)[..., 0]
    # A median of a few scattered readings is one of them picked by rank: keep the pixel's
    # own reading where less than half of its window has one.
    sparse = n < (k * k + 1) // 2
    out[sparse] = levels[sparse]
    out[levels == 0] = 0
    return out


def floor_scale(
    depth_m: np.ndarray, floor_depth: np.ndarray, min_share: float = 0.1, min_pixels: int = 100
) -> float | None:
    """How many times too far ``depth_m`` (H, W, metres, 0 = no reading) puts the floor: the
    floor's pixels all read ``s`` times their ray's exact floor depth ``floor_depth`` (H, W;
    where the ray from the camera at its known height and pitch meets the floor, 0 for rays
    that never do), while a pixel that sees an obstacle reads less. So ``s`` is the highest
    strong mode of ``depth / floor_depth`` (log-histogram, bins of 1 %, a mode holding at
    least half of the largest one's mass); None where fewer than ``min_pixels`` rays meet the
    floor or the mode holds less than ``min_share`` of them (a wall fills the view).

    A horizontal surface above the floor (a table top) makes a mode too, at a lower ratio;
    nothing but noise reads beyond the floor, hence the highest mode."""
    ok = (floor_depth > 0) & (depth_m > 0)
    if ok.sum() < min_pixels:
        return None
    ratio = np.log(depth_m[ok] / floor_depth[ok])
    edges = np.arange(-0.7, 0.7001, 0.01)
    hist = np.convolve(np.histogram(ratio, edges)[0], np.ones(5) / 5, mode="same")
    strong = np.flatnonzero(
        (hist >= 0.5 * hist.max()) & (hist >= np.roll(hist, 1)) & (hist >= np.roll(hist, -1))
    )
    if hist.max() <= 0 or len(strong) == 0:
        return None
    peak = 0.5 * (edges[strong[-1]] + edges[strong[-1] + 1])
    near = np.abs(ratio - peak) < 0.03
    if near.sum() < max(min_pixels // 2, min_share * ok.sum()):
        return None
    return float(np.exp(np.median(ratio[near])))


def column_median(depth: np.ndarray, mask: np.ndarray, k: int) -> np.ndarray:
    """``depth`` (H, W) with each ``mask`` pixel replaced by the median of the ``mask`` pixels
    within ``k // 2`` rows of it in its column (edges: fewer of them); the others unchanged.

    An obstacle's pixels in one image column see one surface at nearly one range (a wall, a
    box's side), so their noise averages out along the column; the floor's pixels, whose
    range changes row by row, are left to the image's own median (``depth_filter``)."""
    h = depth.shape[0]
    vals = np.where(mask, depth, np.nan)
    pad = np.pad(vals, ((k // 2, k // 2), (0, 0)), constant_values=np.nan)
    window = np.lib.stride_tricks.sliding_window_view(pad, k, axis=0)[:h]
    with np.errstate(all="ignore"):
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows (no mask)
            med = np.nanmedian(window, axis=-1)
    return np.where(mask, med, depth).astype(depth.dtype)


def depth_edges(
    depth: np.ndarray,
    jump: float,
    reach: int,
    floor_depth: np.ndarray | None = None,
    floor_error: float = 0.1,
) -> np.ndarray:
    """The pixels of ``depth`` (H, W, metres; 0 = no reading) behind a depth edge: those with a
    reading within ``reach`` columns in their row that is nearer by more than ``jump`` in log
    depth, and with ``floor_depth`` (H, W: where each ray meets the floor, 0 where it never
    does) also those with such a reading within ``reach`` rows below them that is not floor
    (nearer than ``1 - floor_error`` times its ray's floor depth, or on a ray that never meets
    the floor). bool (H, W).

    A depth network blurs the silhouette of an object against what stands behind it over a
    few pixels, and those pixels' depths lie between the two, on points in the free space
    along the rays past the silhouette (flying pixels), which a map takes for obstacles: fans
    of them beside and behind furniture, cones and barrels. Along an image row the floor's
    planar depth is constant (the camera has no roll) and a wall's changes by a few per cent
    per pixel, even seen at a slant, so a jump of ``jump`` within ``reach`` columns is an
    edge; down a column the floor's depth falls fast near the horizon, so only a jump from
    something that is not floor counts there (an object's top against what is behind it).
    Only the far side goes: the nearest surface, a pole as thin as the reach included, keeps
    its readings."""
    log = np.log(np.where(depth > 0, depth, 1.0))
    has = depth > 0
    behind = np.zeros(depth.shape, bool)
    for k in range(1, reach + 1):
        both = has[:, k:] & has[:, :-k]
        rise = log[:, k:] - log[:, :-k]  # the right pixel's log depth over its left neighbour's
        behind[:, k:] |= both & (rise > jump)
        behind[:, :-k] |= both & (rise < -jump)
    if floor_depth is not None:
        solid = has & ((floor_depth <= 0) | (depth < (1.0 - floor_error) * floor_depth))
        for k in range(1, reach + 1):  # row r against row r + k below it
            below = has[:-k] & solid[k:] & (log[:-k] - log[k:] > jump)
            behind[:-k] |= below
    return behind
