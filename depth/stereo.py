"""Classical stereo depth: OpenCV's semi-global matching (``cv2.StereoSGBM``) on a rectified
pair, as a depth sensor a navigating robot could carry (:func:`sgbm_depth`, its settings
:class:`StereoConfig`).

The robot's pair is rectified by construction (``docs/conventions.md``, "stereo"): the right
camera ``cam3`` has the left camera's orientation and ``K`` and sits ``baseline`` metres to its
right, so a surface at planar depth ``z`` appears ``d = fx * baseline / z`` pixels further left
in the right image. The matcher searches ``d`` in ``[0, num_disparities)`` at 1/16
pixel (OpenCV's fixed point), so the nearest depth it can measure is
``fx * baseline / (num_disparities - 1)`` (:meth:`StereoConfig.min_depth`; at the default
128 disparities 0.16 m for the indoor robot rig at 96x320, 0.56 m on the street), and one
disparity step at depth ``z`` is a depth step of about ``z**2 / (16 * fx * baseline)``.

Pixels without a trustworthy match (occluded in the right image, textureless, ambiguous, failing
the left-right check or a speckle) read 0: no reading, as the simulator's "no surface" does in
float depth and as uint8 level 0 does in the wrapped observation
(:class:`envs.wrappers.StereoDepth`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np

SGBMMode = Literal["sgbm", "hh", "3way", "hh4"]
_MODES: dict[str, int] = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "hh": cv2.STEREO_SGBM_MODE_HH,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh4": cv2.STEREO_SGBM_MODE_HH4,
}
DISPARITY_SCALE = 16
"""OpenCV's fixed point: ``StereoSGBM.compute`` returns int16 disparities times 16."""


@dataclass(frozen=True)
class StereoConfig:
    """Settings of the semi-global matcher (``cv2.StereoSGBM_create``); the minimum disparity
    is 0 (the rig is rectified with parallel axes: nothing lies beyond infinity).

    The defaults were chosen on the robot rig's frames of the training scenes 0-7 (8 frames
    each, 96x320) against OpenCV's usual 5x5 blocks, 96 disparities, uniqueness 10, speckle
    window 100, P1/P2 = 8/32, 3-way mode, no padding: smaller blocks, a stricter uniqueness
    test, a larger speckle window, softer smoothness penalties and the full 8-path programme
    each lowered AbsRel, and the left padding raised the coverage (docs/environment.md,
    "Stereo depth")."""

    block_size: int = 3
    """side of the matched block, pixels (odd)"""
    num_disparities: int = 128
    """disparities searched, pixels (a positive multiple of 16): sets the nearest measurable
    depth, ``fx * baseline / (num_disparities - 1)``"""
    uniqueness_ratio: int = 15
    """the best match's cost must beat the second best by this many percent, else no reading"""
    speckle_window: int = 200
    """largest connected blob of similar disparity removed as a speckle, pixels (0: no filter)"""
    speckle_range: int = 2
    """disparity variation within one blob of the speckle filter, pixels"""
    disp12_max_diff: int = 1
    """left-right consistency: the largest difference, pixels, between the left-to-right
    disparity and the right-to-left one at the matched pixel (negative: no check)"""
    p1_factor: int = 4
    """smoothness penalty for a disparity change of 1 between neighbours: ``P1 = p1_factor *
    channels * block_size**2`` (OpenCV's sample uses 8)"""
    p2_factor: int = 16
    """penalty for a larger change: ``P2 = p2_factor * channels * block_size**2`` (OpenCV's
    sample: 32)"""
    mode: SGBMMode = "hh"
    """``"hh"``: the full 8-path dynamic programme; ``"sgbm"``: 5 paths; ``"3way"``: OpenCV's
    fast 3-way variant; ``"hh4"``: 4 paths"""
    pad_left: bool = True
    """pad both images on the left by ``num_disparities`` columns (edge pixels repeated), so
    that the left image's first ``num_disparities`` columns, which OpenCV leaves unmatched, are
    searched over the disparities that stay inside the right image; a match that would land in
    the padding is dropped. False: those columns read 0 (40 % of a 320-pixel-wide image at 128
    disparities)"""

    def __post_init__(self) -> None:
        problems = []
        if self.block_size < 1 or self.block_size % 2 == 0:
            problems.append(f"block_size must be odd and >= 1, got {self.block_size}")
        if self.num_disparities < 16 or self.num_disparities % 16:
            problems.append(
                f"num_disparities must be a positive multiple of 16, got {self.num_disparities}"
            )
        if not 0 <= self.uniqueness_ratio <= 100:
            problems.append(f"uniqueness_ratio must be in [0, 100], got {self.uniqueness_ratio}")
        if self.speckle_window < 0 or self.speckle_range < 0:
            problems.append("speckle_window and speckle_range must be >= 0")
        if self.speckle_window > 0 and self.speckle_range < 1:
            problems.append("a speckle filter (speckle_window > 0) needs speckle_range >= 1")
        if not 0 < self.p1_factor < self.p2_factor:
            problems.append(
                f"need 0 < p1_factor < p2_factor, got {self.p1_factor}, {self.p2_factor}"
            )
        if self.mode not in _MODES:
            problems.append(f"unknown mode {self.mode!r}; choose one of {', '.join(_MODES)}")
        if problems:
            raise ValueError("StereoConfig: " + "; ".join(problems))

    def p1(self, channels: int = 3) -> int:
        """OpenCV's ``P1`` for images of ``channels`` channels."""
        return self.p1_factor * channels * self.block_size**2

    def p2(self, channels: int = 3) -> int:
        """OpenCV's ``P2`` for images of ``channels`` channels."""
        return self.p2_factor * channels * self.block_size**2

    def min_depth(self, fx: float, baseline: float) -> float:
        """The nearest depth the matcher can measure, metres: ``fx * baseline`` over the
        largest disparity searched (nearer surfaces match wrongly or not at all)."""
        return fx * baseline / (self.num_disparities - 1)


@functools.lru_cache(maxsize=16)
def _matcher(config: StereoConfig, channels: int) -> cv2.StereoSGBM:
    return cv2.StereoSGBM_create(
        minDisparity=0,
        numDisparities=config.num_disparities,
        blockSize=config.block_size,
        P1=config.p1(channels),
        P2=config.p2(channels),
        disp12MaxDiff=config.disp12_max_diff,
        uniquenessRatio=config.uniqueness_ratio,
        speckleWindowSize=config.speckle_window,
        speckleRange=config.speckle_range,
        mode=_MODES[config.mode],
    )


def _image(name: str, img: np.ndarray) -> np.ndarray:
    a = np.asarray(img)
    if a.dtype != np.uint8 or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (1, 3))):
        raise ValueError(
            f"{name} must be a uint8 (H, W, 3), (H, W, 1) or (H, W) image, got {a.dtype} {a.shape}"
        )
    return np.ascontiguousarray(a[..., 0] if a.ndim == 3 and a.shape[2] == 1 else a)


def sgbm_disparity(
    left_rgb: np.ndarray, right_rgb: np.ndarray, *, config: StereoConfig = StereoConfig()
) -> np.ndarray:
    """Disparity ``(H, W)`` float32, pixels, of the left image against the right one
    (``x_right = x_left - d``), 0 where there is no match.

    Args:
        left_rgb, right_rgb: the rectified pair, uint8 ``(H, W, 3)`` (or one channel), the
            same shape.
        config: the matcher's settings.
    """
    left, right = _image("left_rgb", left_rgb), _image("right_rgb", right_rgb)
    if left.shape != right.shape:
        raise ValueError(f"the stereo pair differs in shape: {left.shape} and {right.shape}")
    channels = 1 if left.ndim == 2 else left.shape[2]
    n = config.num_disparities
    if config.pad_left:
        left = cv2.copyMakeBorder(left, 0, 0, n, 0, cv2.BORDER_REPLICATE)
        right = cv2.copyMakeBorder(right, 0, 0, n, 0, cv2.BORDER_REPLICATE)
    raw = _matcher(config, channels).compute(left, right)
    if config.pad_left:
        raw = raw[:, n:]
    # Invalid pixels read (minDisparity - 1) * 16 = -16; a disparity of 0 is no depth either.
    disp = np.where(raw > 0, raw.astype(np.float32) / DISPARITY_SCALE, np.float32(0.0))
    if config.pad_left:  # a match must land inside the right image: x - d >= 0
        disp[disp > np.arange(disp.shape[1], dtype=np.float32)[None, :]] = 0.0
    return disp


def disparity_to_depth(disparity: np.ndarray, fx: float, baseline: float) -> np.ndarray:
    """Planar depth ``fx * baseline / d`` ``(H, W)`` float32 metres of a disparity map
    (pixels); 0 where ``d <= 0`` (no match)."""
    if not fx > 0 or not baseline > 0:
        raise ValueError(f"fx and baseline must be positive, got fx={fx}, baseline={baseline}")
    d = np.asarray(disparity, dtype=np.float32)
    with np.errstate(divide="ignore"):
        depth = np.where(d > 0, np.float32(fx * baseline) / d, np.float32(0.0))
    return depth.astype(np.float32)


def sgbm_depth(
    left_rgb: np.ndarray,
    right_rgb: np.ndarray,
    fx: float,
    baseline: float,
    *,
    config: StereoConfig = StereoConfig(),
) -> np.ndarray:
    """Planar depth ``(H, W)`` float32 metres of the left camera from a rectified stereo pair by
    semi-global matching, 0 where there is no match.

    Args:
        left_rgb, right_rgb: the left (reference) and right images, uint8 ``(H, W, 3)`` (or one
            channel), the same shape; the right camera ``baseline`` metres to the left one's
            right (+x), with the same orientation and intrinsics.
        fx: the focal length, pixels (``K[0, 0]``).
        baseline: the distance between the camera centres, metres.
        config: the matcher's settings (:class:`StereoConfig`).

    A depth is ``fx * baseline / d`` for the matched disparity ``d`` (1/16 pixel steps);
    the smallest is ``config.min_depth(fx, baseline)``, the largest ``16 * fx * baseline`` (a
    disparity of 1/16 pixel; no cap here).
    """
    if not fx > 0 or not baseline > 0:
        raise ValueError(f"fx and baseline must be positive, got fx={fx}, baseline={baseline}")
    return disparity_to_depth(sgbm_disparity(left_rgb, right_rgb, config=config), fx, baseline)
