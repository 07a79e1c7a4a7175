"""Named evaluation protocols as typed data: what to crop, which caps, how to scale and resize.

==================  =======  =====================================  ==========  =========  =====
protocol            images   crop                                   gt range    clamp      resize
==================  =======  =====================================  ==========  =========  =====
``sim-street``      test     none                                   (1e-3, 80)  1e-3..80   bil.
``sim-indoor``      test     none                                   (1e-3, 10)  1e-3..10   bil.
``robot-street``    test     none (recorded robot episodes)         (1e-3, 20)  1e-3..20   bil.
``robot-indoor``    test     none (recorded robot episodes)         (1e-3, 10)  1e-3..10   bil.
``kitti-eigen``     697      Garg: rows .40810811-.99189189 H,      (1e-3, 80)  1e-3..80   bil.
                             cols .03594771-.96405229 W
``kitti-benchmark`` 652      none (improved gt, PNG / 256)          (0, inf)    1e-3..80   bil.
``make3d``          134      image box (0, 710, 1704, 1562);        (0, 70)     ..70       near.
                             gt = depth rows 17:38
``nyuv2``           654      image and gt [44:471, 40:601]          (0, 10)     ..10       near.
``cityscapes``      1525     image and gt top 75 %, then eval       (1e-3, 80)  1e-3..80   bil.
                             crop [256:, 192:1856]
==================  =======  =====================================  ==========  =========  =====

The KITTI, Make3D, NYUv2 and Cityscapes rows reproduce BDEdepth's released ``evaluate_depth.py``
(the code behind paper Tables I-IV): bilinear resizes use ``align_corners=True`` on disparity
(inverse depth), nearest resizes act on depth. ``kitti-benchmark`` masks only ``gt > 0``, as that
code does. ``sim`` resolves to ``sim-street`` or ``sim-indoor`` by the scene kind, ``robot`` to
``robot-street`` or ``robot-indoor``: the frames a navigating robot sees (``simdepth record
--evaluation``), capped where the navigation environment's depth observation ends (10 m indoors,
20 m on the street) and binned finely in the near range, where its obstacles are.

Scaling: median scaling for monocular ("M") models everywhere, and for every model on NYUv2
(BDEdepth median-scales NYUv2 whatever the training); models trained with stereo ("S", "MS") are
metric in this project and use a known ``scale_factor`` (default 1; Monodepth2's stereo models
needed 5.4 because of their baseline normalisation). Either can be overridden explicitly.

Order of operations (:meth:`Protocol.evaluate`): ``gt_crop`` on the true depth; the prediction
(at network resolution) resized to that size; ``eval_crop`` on both; then
:func:`depth.metrics.evaluate_image` (caps, scaling, clamp). ``image_crop`` is what the network
input is cut from before it is resized to the network size (:meth:`Protocol.prepare_image`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import cv2
import numpy as np

from depth.metrics import (
    INDOOR_BINS,
    MAX_DEPTH_INDOOR,
    MAX_DEPTH_STREET,
    MIN_DEPTH,
    PAPER_COLUMNS,
    STREET_BINS,
    ImageMetrics,
    MetricConfig,
    evaluate_image,
)

ModelType = Literal["M", "S", "MS"]
"""Training supervision: monocular video (scale unknown), stereo, or both (metric)."""
ResizeMode = Literal["bilinear", "nearest"]
ResizeSpace = Literal["disparity", "depth"]
ImageInterpolation = Literal["area", "bilinear", "nearest"]

# Crops, named once.
GARG_CROP_FRACTIONS: tuple[float, float, float, float] = (
    0.40810811,
    0.99189189,
    0.03594771,
    0.96405229,
)
"""Garg et al.'s KITTI crop: top, bottom (of H), left, right (of W)."""
MAKE3D_IMAGE_BOX: tuple[int, int, int, int] = (0, 710, 1704, 1562)
"""Make3D image crop ``(x0, y0, x1, y1)`` [px] of the 1704 x 2272 image: the 2:1 central band."""
MAKE3D_GT_ROWS: tuple[int, int] = (17, 38)
"""Rows of the 55 x 305 Make3D depth grid that match the image crop."""
MAKE3D_MAX_DEPTH: float = 70.0
NYU_CROP: tuple[int, int, int, int] = (44, 471, 40, 601)
"""Eigen's NYUv2 crop rows 44:471, columns 40:601 of the 480 x 640 image."""
CITYSCAPES_KEEP_TOP: float = 0.75
"""Fraction of rows kept: the bottom 25 % shows the ego car."""
CITYSCAPES_EVAL_CROP: tuple[int | None, int | None, int | None, int | None] = (256, None, 192, 1856)
"""Scored region after the top-75 % cut: rows 256:, columns 192:1856 (ManyDepth's centre crop)."""


@dataclass(frozen=True)
class PixelCrop:
    """A crop by pixel indices, Python slice semantics (None = to the edge)."""

    top: int | None = None
    bottom: int | None = None
    left: int | None = None
    right: int | None = None

    def slices(self, hw: tuple[int, int]) -> tuple[slice, slice]:
        """``(rows, cols)`` slices for an image of size ``hw = (H, W)``."""
        return slice(self.top, self.bottom), slice(self.left, self.right)


@dataclass(frozen=True)
class FractionCrop:
    """A crop by fractions of the image size; ``int(f * size)`` (``rounding="floor"``) as
    Monodepth2's Garg crop, or ``round(f * size)``."""

    top: float = 0.0
    bottom: float = 1.0
    left: float = 0.0
    right: float = 1.0
    rounding: Literal["floor", "round"] = "floor"

    def _px(self, f: float, size: int) -> int:
        return int(round(f * size)) if self.rounding == "round" else int(f * size)

    def slices(self, hw: tuple[int, int]) -> tuple[slice, slice]:
        """``(rows, cols)`` slices for an image of size ``hw = (H, W)``."""
        h, w = hw
        return (
            slice(self._px(self.top, h), self._px(self.bottom, h)),
            slice(self._px(self.left, w), self._px(self.right, w)),
        )


Crop = PixelCrop | FractionCrop


def apply_crop(x: np.ndarray, crop: Crop | None) -> np.ndarray:
    """``x[rows, cols]`` (``(H, W)`` or ``(H, W, C)``); ``x`` itself when ``crop`` is None."""
    if crop is None:
        return x
    rows, cols = crop.slices(x.shape[:2])
    return x[rows, cols]


# --------------------------------------------------------------------------------------------
# Resizing exactly as torch's F.interpolate, in NumPy


def _linear_taps(
    n_in: int, n_out: int, align_corners: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Source indices ``i0``, ``i1`` and weight of ``i1`` for linear resampling along one axis."""
    dst = np.arange(n_out, dtype=np.float64)
    if align_corners:
        src = dst * ((n_in - 1) / (n_out - 1)) if n_out > 1 else np.zeros(n_out)
    else:
        src = np.maximum((dst + 0.5) * (n_in / n_out) - 0.5, 0.0)
    i0 = np.minimum(np.floor(src).astype(np.int64), n_in - 1)
    i1 = np.minimum(i0 + 1, n_in - 1)
    return i0, i1, src - i0


def _nearest_taps(n_in: int, n_out: int) -> np.ndarray:
    # torch's "nearest": floor(dst * in / out), computed in the input's precision; network
    # outputs are float32, so float32 here (float64 would pick other pixels at exact integers).
    scale = np.float32(n_in) / np.float32(n_out)
    idx = np.floor(np.arange(n_out, dtype=np.float32) * scale).astype(np.int64)
    return np.minimum(idx, n_in - 1)


def resize_map(
    x: np.ndarray, hw: tuple[int, int], mode: ResizeMode = "bilinear", align_corners: bool = False
) -> np.ndarray:
    """Resize a ``(h, w)`` map to ``hw = (H, W)`` in float64, matching ``F.interpolate``."""
    x = np.asarray(x, dtype=np.float64)
    h_out, w_out = hw
    h_in, w_in = x.shape
    if mode == "nearest":
        return x[np.ix_(_nearest_taps(h_in, h_out), _nearest_taps(w_in, w_out))]
    r0, r1, wr = _linear_taps(h_in, h_out, align_corners)
    c0, c1, wc = _linear_taps(w_in, w_out, align_corners)
    rows = x[r0] * (1.0 - wr)[:, None] + x[r1] * wr[:, None]
    return rows[:, c0] * (1.0 - wc)[None, :] + rows[:, c1] * wc[None, :]


def resize_prediction(
    pred_depth: np.ndarray,
    hw: tuple[int, int],
    mode: ResizeMode,
    align_corners: bool,
    space: ResizeSpace,
) -> np.ndarray:
    """Predicted ``(h, w)`` depth [m] resized to ``hw``; in disparity space the inverse depth is
    interpolated (what evaluating a network's disparity output does)."""
    pred = np.asarray(pred_depth, dtype=np.float64)
    if pred.shape == tuple(hw):
        return pred
    if space == "disparity":
        return 1.0 / resize_map(1.0 / pred, hw, mode, align_corners)
    return resize_map(pred, hw, mode, align_corners)


# --------------------------------------------------------------------------------------------
# Protocols


@dataclass(frozen=True)
class Protocol:
    """One evaluation protocol. Fields are the protocol's definition; use :meth:`metric_config`
    and :meth:`evaluate` rather than reading them one by one."""

    name: str
    description: str
    min_depth: float
    """True depth counts when ``min_depth < gt < max_depth`` [m]."""
    max_depth: float
    clamp_min: float | None
    """Scaled predictions are clamped to ``[clamp_min, clamp_max]`` [m]; None = not clamped."""
    clamp_max: float | None
    image_crop: Crop | None = None
    """Crop of the RGB image before it is resized to the network input."""
    gt_crop: Crop | None = None
    """Crop of the true depth before the prediction is resized to it."""
    eval_crop: Crop | None = None
    """Region of the resized prediction and the true depth that is scored."""
    resize_mode: ResizeMode = "bilinear"
    resize_align_corners: bool = True
    resize_space: ResizeSpace = "disparity"
    median_scaling_for: frozenset[str] = frozenset({"M"})
    """Model types whose predictions are median-scaled by default."""
    columns: tuple[str, ...] = PAPER_COLUMNS
    """Metrics of the paper's table for this dataset, in its column order."""
    n_images: int | None = None
    """Size of the official test split, for a sanity check."""
    bin_edges: tuple[float, ...] = ()
    """Distance bins of the true depth [m]."""
    boundary: bool = False
    """Compute depth boundary errors (dense ground truth only)."""

    def metric_config(
        self,
        model_type: ModelType = "M",
        *,
        median_scaling: bool | None = None,
        scale_factor: float = 1.0,
    ) -> MetricConfig:
        """The :class:`~depth.metrics.MetricConfig` of this protocol for a model type.

        ``median_scaling`` overrides the protocol's default for ``model_type``; ``scale_factor``
        is the known scale applied otherwise (1 for metric models)."""
        if model_type not in ("M", "S", "MS"):
            raise ValueError(f"model_type must be 'M', 'S' or 'MS', got {model_type!r}")
        median = model_type in self.median_scaling_for if median_scaling is None else median_scaling
        return MetricConfig(
            median_scaling=median,
            scale_factor=scale_factor,
            min_depth=self.min_depth,
            max_depth=self.max_depth,
            clamp_min=self.clamp_min,
            clamp_max=self.clamp_max,
            bin_edges=self.bin_edges,
            boundary=self.boundary,
        )

    def prepare_image(
        self,
        rgb: np.ndarray,
        size_hw: tuple[int, int] | None = None,
        interpolation: ImageInterpolation = "area",
    ) -> np.ndarray:
        """The network input of a ``(H, W, 3)`` image: :attr:`image_crop`, then a resize to
        ``size_hw`` if given (``cv2.resize``; "area" anti-aliases downsampling. BDEdepth used
        PIL's Lanczos for Make3D and bilinear elsewhere, so third decimals may differ)."""
        out = apply_crop(np.asarray(rgb), self.image_crop)
        if size_hw is not None and out.shape[:2] != tuple(size_hw):
            flag = {
                "area": cv2.INTER_AREA,
                "bilinear": cv2.INTER_LINEAR,
                "nearest": cv2.INTER_NEAREST,
            }
            out = cv2.resize(out, (size_hw[1], size_hw[0]), interpolation=flag[interpolation])
        return np.ascontiguousarray(out)

    def prepare(self, gt: np.ndarray, pred_depth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(gt, pred)`` as scored: ``gt_crop``, the prediction resized to the true depth,
        ``eval_crop`` on both. ``gt`` is the reader's ``(H, W)`` depth [m]; ``pred_depth`` the
        network's ``(h, w)`` depth [m] for the image made by :meth:`prepare_image`."""
        g = apply_crop(np.asarray(gt, dtype=np.float64), self.gt_crop)
        p = resize_prediction(
            pred_depth, g.shape, self.resize_mode, self.resize_align_corners, self.resize_space
        )
        return apply_crop(g, self.eval_crop), apply_crop(p, self.eval_crop)

    def evaluate(
        self, gt: np.ndarray, pred_depth: np.ndarray, config: MetricConfig
    ) -> ImageMetrics:
        """Score one image: :meth:`prepare` then :func:`~depth.metrics.evaluate_image`."""
        g, p = self.prepare(gt, pred_depth)
        return evaluate_image(g, p, config)


def _sim(scene: str, cap: float, bins: tuple[float, ...]) -> Protocol:
    return Protocol(
        name=f"sim-{scene}",
        description=f"generated {scene} test split, exact depth capped at {cap:g} m, no crop",
        min_depth=MIN_DEPTH,
        max_depth=cap,
        clamp_min=MIN_DEPTH,
        clamp_max=cap,
        resize_align_corners=False,  # the project's pixel-centre convention (depth.geometry)
        columns=PAPER_COLUMNS + ("log10",),
        bin_edges=bins,
        boundary=True,
    )


ROBOT_BINS: dict[str, tuple[float, ...]] = {
    "street": (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 20.0),
    "indoor": (0.0, 0.5, 1.0, 2.0, 4.0, 10.0),
}
"""Distance bins of the robot-frame protocols [m]: the near range 0-2 m in three bands."""
ROBOT_CAPS: dict[str, float] = {"street": 20.0, "indoor": 10.0}
"""The navigation environments' depth range (``envs.depth_encoding.NAV_MAX_DEPTH``) [m]."""


def _robot(scene: str) -> Protocol:
    cap = ROBOT_CAPS[scene]
    return replace(
        _sim(scene, cap, ROBOT_BINS[scene]),
        name=f"robot-{scene}",
        description=f"frames of recorded {scene} navigation episodes (simdepth record "
        f"--evaluation), exact depth capped at {cap:g} m, no crop",
    )


PROTOCOLS: dict[str, Protocol] = {
    p.name: p
    for p in (
        _sim("street", MAX_DEPTH_STREET, STREET_BINS),
        _sim("indoor", MAX_DEPTH_INDOOR, INDOOR_BINS),
        _robot("street"),
        _robot("indoor"),
        Protocol(
            name="kitti-eigen",
            description="KITTI Eigen test split (697), velodyne ground truth, Garg crop, cap 80 m",
            min_depth=MIN_DEPTH,
            max_depth=MAX_DEPTH_STREET,
            clamp_min=MIN_DEPTH,
            clamp_max=MAX_DEPTH_STREET,
            eval_crop=FractionCrop(*GARG_CROP_FRACTIONS),
            n_images=697,
            bin_edges=STREET_BINS,
        ),
        Protocol(
            name="kitti-benchmark",
            description="KITTI Eigen benchmark split (652), improved ground truth, no crop",
            min_depth=0.0,
            max_depth=math.inf,
            clamp_min=MIN_DEPTH,
            clamp_max=MAX_DEPTH_STREET,
            n_images=652,
            bin_edges=STREET_BINS,
        ),
        Protocol(
            name="make3d",
            description="Make3D Test134, central 2:1 band, depth grid rows 17:38, cap 70 m",
            min_depth=0.0,
            max_depth=MAKE3D_MAX_DEPTH,
            clamp_min=None,
            clamp_max=MAKE3D_MAX_DEPTH,
            image_crop=PixelCrop(
                MAKE3D_IMAGE_BOX[1], MAKE3D_IMAGE_BOX[3], MAKE3D_IMAGE_BOX[0], MAKE3D_IMAGE_BOX[2]
            ),
            gt_crop=PixelCrop(*MAKE3D_GT_ROWS),
            resize_mode="nearest",
            resize_align_corners=False,
            resize_space="depth",
            # Paper Table II's "log10" column is BDEdepth's RMSE of log10 (rmse_log10).
            columns=("abs_rel", "sq_rel", "rmse", "rmse_log10", "log10"),
            n_images=134,
        ),
        Protocol(
            name="nyuv2",
            description="NYUv2 labelled test (654), Eigen crop of image and depth, cap 10 m",
            min_depth=0.0,
            max_depth=MAX_DEPTH_INDOOR,
            clamp_min=None,
            clamp_max=MAX_DEPTH_INDOOR,
            image_crop=PixelCrop(*NYU_CROP),
            gt_crop=PixelCrop(*NYU_CROP),
            resize_mode="nearest",
            resize_align_corners=False,
            resize_space="depth",
            median_scaling_for=frozenset({"M", "S", "MS"}),
            columns=("abs_rel", "sq_rel", "rmse", "delta1"),
            n_images=654,
            bin_edges=INDOOR_BINS,
            boundary=True,
        ),
        Protocol(
            name="cityscapes",
            description="Cityscapes test (1525), top 75 %, crop [256:, 192:1856], cap 80 m",
            min_depth=MIN_DEPTH,
            max_depth=MAX_DEPTH_STREET,
            clamp_min=MIN_DEPTH,
            clamp_max=MAX_DEPTH_STREET,
            image_crop=FractionCrop(bottom=CITYSCAPES_KEEP_TOP, rounding="floor"),
            gt_crop=FractionCrop(bottom=CITYSCAPES_KEEP_TOP, rounding="round"),
            eval_crop=PixelCrop(*CITYSCAPES_EVAL_CROP),
            columns=("abs_rel", "sq_rel", "rmse", "delta1"),
            n_images=1525,
            bin_edges=STREET_BINS,
        ),
    )
}

SCENE_PROTOCOLS: dict[str, str] = {"street": "sim-street", "indoor": "sim-indoor"}
GENERATED_PROTOCOLS: tuple[str, ...] = ("sim", "robot")
"""Protocols of the project's own datasets (``generate`` or ``record`` folders), resolved by
the dataset's scene kind."""


def reads_generated(name: str) -> bool:
    """Whether protocol ``name`` scores a simdepth dataset (``SimDataset``)."""
    return name.split("-")[0] in GENERATED_PROTOCOLS


def get_protocol(name: str, scene: str | None = None) -> Protocol:
    """The protocol called ``name``; ``"sim"`` needs the generated dataset's ``scene`` kind
    ("street" or "indoor")."""
    if name in GENERATED_PROTOCOLS:
        if scene not in SCENE_PROTOCOLS:
            raise ValueError(f"protocol {name!r} needs scene 'street' or 'indoor', got {scene!r}")
        name = f"{name}-{scene}"
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; known: {', '.join(protocol_names())}")
    return PROTOCOLS[name]


def protocol_names() -> list[str]:
    """Names a ``--protocol`` option accepts."""
    return [*GENERATED_PROTOCOLS, *PROTOCOLS]
