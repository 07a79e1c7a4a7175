"""Depth metrics, in one module: training-time validation, ``eval-depth`` and the environments'
per-step diagnostics all call these functions.

What is computed (``gt`` and ``pred`` are depths in metres, compared on valid pixels only):

=============  ======================================================  ==========
name           definition                                              better
=============  ======================================================  ==========
abs_rel        mean(|gt - pred| / gt)                                  lower
sq_rel         mean((gt - pred)^2 / gt)                                lower
rmse           sqrt(mean((gt - pred)^2))  [m]                          lower
rmse_log       sqrt(mean((ln gt - ln pred)^2))                         lower
log10          mean(|log10 gt - log10 pred|)                           lower
rmse_log10     sqrt(mean((log10 gt - log10 pred)^2))                   lower
delta1..3      fraction with max(gt/pred, pred/gt) < 1.25, 1.25^2, ^3  higher
=============  ======================================================  ==========

``rmse_log10`` is what BDEdepth's released ``evaluate_depth.py`` prints in the "log10" column of
its Make3D table (paper Table II); ``log10`` is the usual mean absolute log10 error.

Per-image protocol (Monodepth2 and BDEdepth): valid pixels are ``min_depth < gt < max_depth``;
the prediction is multiplied by ``scale_factor``; with ``median_scaling`` it is then multiplied by
``median(gt) / median(pred)`` of that image; it is clamped to ``[clamp_min, clamp_max]``; the
metrics are computed on the image, and the dataset value is the mean over images. Pixel-pooled
values (every pixel weighs the same) are reported alongside.

Beyond the paper, possible only with dense exact depth: errors in distance bins of the true depth
(pixel-pooled over the dataset, since far bins hold few pixels per image) and the iBims-1 depth
boundary errors (Koch et al., ECCV-W 2018), accuracy ``dbe_acc`` and completeness ``dbe_comp`` in
pixels, computed on Canny edges of the true depth.

Every number returned is a ``numpy.float64`` (a ``float`` subclass) or an ``int``, so the summary
dicts go through ``json.dumps`` as they are; missing values (an empty bin, an image without
edges) are ``None``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any, Literal

import cv2
import numpy as np

METRIC_NAMES: tuple[str, ...] = (
    "abs_rel",
    "sq_rel",
    "rmse",
    "rmse_log",
    "log10",
    "rmse_log10",
    "delta1",
    "delta2",
    "delta3",
)
"""Every metric :func:`depth_errors` returns, in this order."""

PAPER_COLUMNS: tuple[str, ...] = (
    "abs_rel",
    "sq_rel",
    "rmse",
    "rmse_log",
    "delta1",
    "delta2",
    "delta3",
)
"""Column order of the paper's Table I."""

HIGHER_IS_BETTER: frozenset[str] = frozenset({"delta1", "delta2", "delta3"})

DELTA_THRESHOLDS: tuple[float, float, float] = (1.25, 1.25**2, 1.25**3)

MIN_DEPTH: float = 1e-3
"""Lower depth cap of Monodepth2 and BDEdepth [m]."""
MAX_DEPTH_STREET: float = 80.0
"""Upper depth cap for street scenes and KITTI [m]."""
MAX_DEPTH_INDOOR: float = 10.0
"""Upper depth cap for indoor scenes and NYUv2 [m]."""
EVAL_MAX_DEPTH: dict[str, float] = {"street": MAX_DEPTH_STREET, "indoor": MAX_DEPTH_INDOOR}
"""The evaluation cap of each simulated world [m] (the ``sim`` protocol's)."""

STREET_BINS: tuple[float, ...] = (0.0, 10.0, 20.0, 40.0, 80.0)
"""Distance-bin edges for street scenes [m]."""
INDOOR_BINS: tuple[float, ...] = (0.0, 2.0, 4.0, 10.0)
"""Distance-bin edges for indoor scenes [m]."""

# iBims-1 depth boundary errors (the official evaluate_ibims_error_metrics.py).
DBE_MAX_DIST_PX: float = 10.0
"""Truncation of the chamfer distances, and the value given when no edge is found [px]."""
DBE_CANNY_SIGMA: float = math.sqrt(2.0)
DBE_CANNY_LOW: float = 0.15
DBE_CANNY_HIGH: float = 0.3

EdgeSpace = Literal["depth", "log", "inverse"]

# Index of each accumulated sum in a sums vector (see _error_sums).
_S_ABS_REL, _S_SQ_REL, _S_SQ, _S_SQ_LOG, _S_ABS_LOG10, _S_SQ_LOG10, _S_D1, _S_D2, _S_D3 = range(9)
_N_SUMS = 9


# --------------------------------------------------------------------------------------------
# Errors on valid pixels


def _as_array(x: Any) -> np.ndarray:
    """float64 NumPy copy of an array or a torch tensor (without importing torch)."""
    if hasattr(x, "detach"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def _error_sums(gt: np.ndarray, pred: np.ndarray) -> np.ndarray:
    """Sums over pixels from which every metric follows: a vector of length 9.

    ``gt``, ``pred``: matching 1-D arrays of positive depths [m]."""
    diff = gt - pred
    log_diff = np.log(gt) - np.log(pred)
    ratio = np.maximum(gt / pred, pred / gt)
    sums = np.empty(_N_SUMS, dtype=np.float64)
    sums[_S_ABS_REL] = np.sum(np.abs(diff) / gt)
    sums[_S_SQ_REL] = np.sum(diff**2 / gt)
    sums[_S_SQ] = np.sum(diff**2)
    sums[_S_SQ_LOG] = np.sum(log_diff**2)
    log10_diff = log_diff / math.log(10.0)
    sums[_S_ABS_LOG10] = np.sum(np.abs(log10_diff))
    sums[_S_SQ_LOG10] = np.sum(log10_diff**2)
    for k, t in zip((_S_D1, _S_D2, _S_D3), DELTA_THRESHOLDS, strict=True):
        sums[k] = np.count_nonzero(ratio < t)
    return sums


def _metrics_from_sums(sums: np.ndarray, n: int) -> dict[str, np.float64]:
    """Metrics from the sums of :func:`_error_sums` over ``n`` pixels."""
    m = sums / n
    return {
        "abs_rel": np.float64(m[_S_ABS_REL]),
        "sq_rel": np.float64(m[_S_SQ_REL]),
        "rmse": np.float64(np.sqrt(m[_S_SQ])),
        "rmse_log": np.float64(np.sqrt(m[_S_SQ_LOG])),
        "log10": np.float64(m[_S_ABS_LOG10]),
        "rmse_log10": np.float64(np.sqrt(m[_S_SQ_LOG10])),
        "delta1": np.float64(m[_S_D1]),
        "delta2": np.float64(m[_S_D2]),
        "delta3": np.float64(m[_S_D3]),
    }


def depth_errors(gt: Any, pred: Any) -> dict[str, np.float64]:
    """All metrics of :data:`METRIC_NAMES` between two sets of depths.

    Args:
        gt: true depths [m], any shape, all > 0 (select valid pixels first).
        pred: predicted depths [m], same shape, all > 0.
    """
    g, p = _as_array(gt).ravel(), _as_array(pred).ravel()
    if g.shape != p.shape:
        raise ValueError(f"gt and pred differ in size: {g.shape} vs {p.shape}")
    if g.size == 0:
        raise ValueError("no pixels to evaluate")
    if not (np.all(g > 0) and np.all(p > 0) and np.all(np.isfinite(g)) and np.all(np.isfinite(p))):
        raise ValueError("depths must be finite and > 0")
    return _metrics_from_sums(_error_sums(g, p), g.size)


def valid_mask(gt: Any, min_depth: float, max_depth: float) -> np.ndarray:
    """Boolean ``(H, W)`` mask of usable ground truth: finite and ``min_depth < gt < max_depth``."""
    g = _as_array(gt)
    with np.errstate(invalid="ignore"):
        return np.isfinite(g) & (g > min_depth) & (g < max_depth)


def median_ratio(gt: np.ndarray, pred: np.ndarray) -> np.float64:
    """Median-scaling factor ``median(gt) / median(pred)`` of one image's valid pixels."""
    return np.float64(np.median(gt) / np.median(pred))


# --------------------------------------------------------------------------------------------
# Depth boundary errors (iBims-1)


def _normalise_for_edges(depth: np.ndarray, valid: np.ndarray, space: EdgeSpace) -> np.ndarray:
    """Depth mapped to ``space`` and min-max normalised to [0, 1] over valid pixels; invalid
    pixels take the value of the farthest valid depth (holes and sky count as far)."""
    d = np.where(valid, depth, np.nan)
    if space == "log":
        d = np.log(d)
    elif space == "inverse":
        d = -1.0 / d  # negated so that far is large, as for depth
    elif space != "depth":
        raise ValueError(f"unknown edge space {space!r}")
    lo, hi = np.nanmin(d), np.nanmax(d)
    d = np.where(valid, d, hi)
    if hi <= lo:
        return np.zeros_like(d)
    return (d - lo) / (hi - lo)


def depth_edges(
    depth: Any,
    valid: Any | None = None,
    *,
    space: EdgeSpace = "log",
    sigma: float = DBE_CANNY_SIGMA,
    low: float = DBE_CANNY_LOW,
    high: float = DBE_CANNY_HIGH,
) -> np.ndarray:
    """Canny edges of a depth map: the edge detector of iBims-1's depth boundary errors.

    The map is put in ``space`` ("depth" is iBims-1's choice; "log" finds the same boundaries at
    every distance, which street scenes need) and min-max normalised to [0, 1]; it is smoothed
    with a Gaussian of ``sigma`` px; hysteresis thresholds ``low``/``high`` apply to the 3x3 Sobel
    gradient magnitude, as in ``skimage.feature.canny`` that iBims-1 uses.

    Args:
        depth: ``(H, W)`` depth [m].
        valid: ``(H, W)`` bool mask of usable depth; default ``depth > 0`` and finite.
    Returns:
        ``(H, W)`` bool edge map.
    """
    d = _as_array(depth)
    if d.ndim != 2:
        raise ValueError(f"depth must be (H, W), got {d.shape}")
    v = (np.isfinite(d) & (d > 0)) if valid is None else np.asarray(valid, dtype=bool)
    if not v.any():
        return np.zeros(d.shape, dtype=bool)
    norm = _normalise_for_edges(d, v, space)
    radius = int(4.0 * sigma + 0.5)  # skimage/scipy truncate the Gaussian at 4 sigma
    smooth = cv2.GaussianBlur(norm, (2 * radius + 1, 2 * radius + 1), sigma)
    # cv2.Canny takes int16 gradients: scale so that the largest possible Sobel response of a
    # [0, 1] image (4) stays inside int16, and scale the thresholds alike.
    gain = 4000.0
    gx = np.round(cv2.Sobel(smooth, cv2.CV_64F, 1, 0, ksize=3) * gain).astype(np.int16)
    gy = np.round(cv2.Sobel(smooth, cv2.CV_64F, 0, 1, ksize=3) * gain).astype(np.int16)
    edges = cv2.Canny(gx, gy, low * gain, high * gain, L2gradient=True)
    return edges > 0


def _distance_to(edges: np.ndarray) -> np.ndarray:
    """Euclidean distance [px] of every pixel to the nearest ``True`` pixel of ``edges``."""
    src = np.where(edges, 0, 255).astype(np.uint8)
    return cv2.distanceTransform(src, cv2.DIST_L2, cv2.DIST_MASK_PRECISE).astype(np.float64)


def boundary_errors(
    gt_edges: np.ndarray, pred_edges: np.ndarray, max_dist: float = DBE_MAX_DIST_PX
) -> tuple[np.float64, np.float64] | None:
    """iBims-1 depth boundary errors between two ``(H, W)`` bool edge maps, in pixels.

    * accuracy ``dbe_acc``: mean distance of the predicted edges that lie within ``max_dist`` of
      a true edge to the nearest true edge;
    * completeness ``dbe_comp``: truncated chamfer distance both ways, summed over predicted and
      true edge pixels and divided by their total number.

    Returns ``None`` when there is no true edge; ``(max_dist, max_dist)`` when no predicted edge
    lies within ``max_dist`` of one.
    """
    gt_e, pred_e = np.asarray(gt_edges, dtype=bool), np.asarray(pred_edges, dtype=bool)
    if not gt_e.any():
        return None
    d_gt = _distance_to(gt_e)
    near = pred_e & (d_gt < max_dist)
    if not near.any():
        return np.float64(max_dist), np.float64(max_dist)
    acc = np.float64(d_gt[near].mean())
    d_pred = _distance_to(pred_e) if pred_e.any() else np.full(gt_e.shape, max_dist)
    total = np.minimum(d_gt[pred_e], max_dist).sum() + np.minimum(d_pred[gt_e], max_dist).sum()
    comp = np.float64(total / (pred_e.sum() + gt_e.sum()))
    return acc, comp


def depth_boundary_errors(
    gt: Any, pred: Any, valid: Any | None = None, *, space: EdgeSpace = "log"
) -> tuple[np.float64, np.float64] | None:
    """:func:`boundary_errors` on the :func:`depth_edges` of dense ``(H, W)`` true and predicted
    depth [m].

    ``valid`` marks usable true depth (default: finite and > 0). Pixels without true depth (sky,
    holes) take the farthest valid value in *both* maps before edge detection, so the prediction
    is judged only where the truth is known, as every other metric is."""
    g, p = _as_array(gt), _as_array(pred)
    v = (np.isfinite(g) & (g > 0)) if valid is None else np.asarray(valid, dtype=bool)
    return boundary_errors(
        depth_edges(g, v, space=space), depth_edges(p, v & np.isfinite(p) & (p > 0), space=space)
    )


# --------------------------------------------------------------------------------------------
# One image


@dataclass(frozen=True)
class MetricConfig:
    """How one image is scored. Median scaling is always an explicit choice."""

    median_scaling: bool
    """Scale each prediction by ``median(gt) / median(pred)`` (monocular models)."""
    scale_factor: float = 1.0
    """Known scale applied first (1 for metric models; Monodepth2 used 5.4 for stereo models)."""
    min_depth: float = MIN_DEPTH
    """Pixels count when ``min_depth < gt < max_depth`` [m]."""
    max_depth: float = MAX_DEPTH_STREET
    clamp_min: float | None = MIN_DEPTH
    """Predictions are clamped to ``[clamp_min, clamp_max]`` after scaling (None: no clamp)."""
    clamp_max: float | None = MAX_DEPTH_STREET
    bin_edges: tuple[float, ...] = ()
    """Distance-bin edges of the true depth [m]; empty: no bins."""
    boundary: bool = False
    """Compute the depth boundary errors (needs dense true depth)."""
    edge_space: EdgeSpace = "log"
    """Space in which depth edges are detected, see :func:`depth_edges`."""


@dataclass
class ImageMetrics:
    """The scores of one image, and the sums an accumulator needs."""

    metrics: dict[str, np.float64]
    """Every metric of :data:`METRIC_NAMES` on this image."""
    n_pixels: int
    ratio: np.float64
    """``median(gt) / median(scale_factor * pred)``: applied when median scaling, else a
    diagnostic of how far the prediction is from metric scale."""
    sums: np.ndarray
    bin_sums: np.ndarray
    """``(n_bins, 9)`` sums per distance bin."""
    bin_counts: np.ndarray
    """``(n_bins,)`` valid pixels per distance bin."""
    dbe: tuple[np.float64, np.float64] | None = None
    """``(dbe_acc, dbe_comp)`` [px], None if not computed or the image has no true edge."""
    log_sums: np.ndarray = field(default_factory=lambda: np.zeros(5))
    """``[n, sum x, sum y, sum x^2, sum xy]`` of ``x = log gt``, ``y = log pred`` (scored
    pixels, prediction as scored): the sums of :func:`depth_range_fit`."""


def _log_sums(gt: np.ndarray, pred: np.ndarray) -> np.ndarray:
    x, y = np.log(gt), np.log(pred)
    return np.array([x.size, x.sum(), y.sum(), (x * x).sum(), (x * y).sum()], dtype=np.float64)


def depth_range_fit(log_sums: np.ndarray) -> dict[str, np.float64 | None]:
    """Least-squares fit ``log pred = slope * log gt + intercept`` from :attr:`ImageMetrics.log_sums`
    (summed over images: a pixel-pooled fit). ``slope`` 1 is a prediction whose depth range
    is the true one, whatever its scale; below 1 the range is compressed (near things too
    far, far things too near), above 1 stretched. None where the true depths do not vary."""
    n, sx, sy, sxx, sxy = (float(v) for v in log_sums)
    var = n * sxx - sx * sx
    if n < 2 or var <= 1e-12 * max(n * sxx, 1e-300):
        return {"slope": None, "intercept": None}
    slope = (n * sxy - sx * sy) / var
    return {"slope": np.float64(slope), "intercept": np.float64((sy - slope * sx) / n)}


def evaluate_image(
    gt: Any, pred: Any, config: MetricConfig, mask: Any | None = None
) -> ImageMetrics:
    """Score one prediction against its true depth.

    Args:
        gt: ``(H, W)`` true depth [m]; 0, NaN or out-of-cap values are invalid.
        pred: ``(H, W)`` predicted depth [m], already at the size of ``gt``.
        config: caps, scaling and extras.
        mask: optional ``(H, W)`` bool mask of pixels to use (e.g. a crop).
    """
    g, p = _as_array(gt), _as_array(pred)
    if g.shape != p.shape:
        raise ValueError(f"gt {g.shape} and pred {p.shape} differ; resize the prediction first")
    valid = valid_mask(g, config.min_depth, config.max_depth)
    if mask is not None:
        valid &= np.asarray(mask, dtype=bool)
    if not valid.any():
        raise ValueError("image has no valid ground-truth pixel")
    gv = g[valid]
    pv = p[valid] * config.scale_factor
    if not (np.all(np.isfinite(pv)) and np.all(pv > 0)):
        raise ValueError("predicted depth must be finite and > 0 on valid pixels")
    ratio = median_ratio(gv, pv)
    if config.median_scaling:
        pv = pv * ratio
    if config.clamp_min is not None or config.clamp_max is not None:
        pv = np.clip(pv, config.clamp_min, config.clamp_max)
    sums = _error_sums(gv, pv)

    n_bins = max(len(config.bin_edges) - 1, 0)
    bin_sums = np.zeros((n_bins, _N_SUMS), dtype=np.float64)
    bin_counts = np.zeros(n_bins, dtype=np.int64)
    if n_bins:
        # bin i holds edges[i] <= gt < edges[i + 1]
        idx = np.searchsorted(np.asarray(config.bin_edges), gv, side="right") - 1
        for i in range(n_bins):
            sel = idx == i
            bin_counts[i] = np.count_nonzero(sel)
            if bin_counts[i]:
                bin_sums[i] = _error_sums(gv[sel], pv[sel])

    dbe = None
    if config.boundary:
        # Edges are scale-invariant after normalisation, so the raw prediction serves.
        dbe = depth_boundary_errors(g, p, valid, space=config.edge_space)

    return ImageMetrics(
        metrics=_metrics_from_sums(sums, gv.size),
        n_pixels=int(gv.size),
        ratio=ratio,
        sums=sums,
        bin_sums=bin_sums,
        bin_counts=bin_counts,
        dbe=dbe,
        log_sums=_log_sums(gv, pv),
    )


# --------------------------------------------------------------------------------------------
# A dataset


def _f64_or_none(x: float | None) -> np.float64 | None:
    return None if x is None or not np.isfinite(x) else np.float64(x)


@dataclass
class MetricAccumulator:
    """Aggregates :class:`ImageMetrics` over a dataset; :meth:`summary` gives the report dict.

    Example::

        acc = MetricAccumulator(MetricConfig(median_scaling=True))
        for gt, pred in pairs:
            acc.add(gt, pred)
        json.dump(acc.summary(), f)
    """

    config: MetricConfig
    images: list[ImageMetrics] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.images)

    def add(self, gt: Any, pred: Any, mask: Any | None = None) -> ImageMetrics:
        """Score one image with :func:`evaluate_image` and keep its result."""
        result = evaluate_image(gt, pred, self.config, mask)
        self.images.append(result)
        return result

    def add_result(self, result: ImageMetrics) -> None:
        """Keep a result computed elsewhere (it must use this accumulator's config)."""
        self.images.append(result)

    def summary(self, per_image: bool = False) -> dict[str, Any]:
        """The dataset's numbers as a JSON-serialisable dict.

        Keys: ``n_images``, ``n_pixels``; ``metrics`` (mean over images, the paper's numbers);
        ``pooled`` (over all pixels); ``scaling`` (mode, scale factor, and the median, mean,
        std, relative std ``std(r / median)`` as Monodepth2 prints it, 5th and 95th percentiles
        of the per-image ratios); ``bins`` (a list, one dict per distance bin, pixel-pooled);
        ``depth_range`` (``slope`` and ``intercept`` of :func:`depth_range_fit`, pixel-pooled);
        ``boundary`` (mean ``dbe_acc`` and ``dbe_comp`` over images with true edges);
        ``per_image`` (optional list of each image's metrics and ratio).
        """
        if not self.images:
            raise ValueError("no image was added")
        cfg = self.config
        per = np.array([[r.metrics[k] for k in METRIC_NAMES] for r in self.images])
        mean = per.mean(axis=0)
        total = np.sum([r.sums for r in self.images], axis=0)
        n_pix = int(sum(r.n_pixels for r in self.images))
        ratios = np.array([r.ratio for r in self.images], dtype=np.float64)
        med = np.median(ratios)
        out: dict[str, Any] = {
            "n_images": len(self.images),
            "n_pixels": n_pix,
            "metrics": {k: np.float64(v) for k, v in zip(METRIC_NAMES, mean, strict=True)},
            "pooled": _metrics_from_sums(total, n_pix),
            "scaling": {
                "mode": "median" if cfg.median_scaling else "fixed",
                "scale_factor": np.float64(cfg.scale_factor),
                "ratio_median": np.float64(med),
                "ratio_mean": np.float64(ratios.mean()),
                "ratio_std": np.float64(ratios.std()),
                "ratio_rel_std": np.float64((ratios / med).std()),
                "ratio_p05": np.float64(np.percentile(ratios, 5)),
                "ratio_p95": np.float64(np.percentile(ratios, 95)),
            },
            "caps": {
                "min_depth": np.float64(cfg.min_depth),
                "max_depth": np.float64(cfg.max_depth),
                "clamp_min": _f64_or_none(cfg.clamp_min),
                "clamp_max": _f64_or_none(cfg.clamp_max),
            },
        }
        out["depth_range"] = depth_range_fit(np.sum([r.log_sums for r in self.images], axis=0))
        if len(cfg.bin_edges) > 1:
            bin_sums = np.sum([r.bin_sums for r in self.images], axis=0)
            bin_counts = np.sum([r.bin_counts for r in self.images], axis=0)
            bins = []
            for i, (lo, hi) in enumerate(zip(cfg.bin_edges[:-1], cfg.bin_edges[1:], strict=True)):
                n = int(bin_counts[i])
                entry: dict[str, Any] = {
                    "lo": np.float64(lo),
                    "hi": np.float64(hi),
                    "n_pixels": n,
                    "n_images": int(sum(1 for r in self.images if r.bin_counts[i] > 0)),
                }
                metrics = _metrics_from_sums(bin_sums[i], n) if n else None
                for k in METRIC_NAMES:
                    entry[k] = None if metrics is None else metrics[k]
                bins.append(entry)
            out["bins"] = bins
        if cfg.boundary:
            dbes = np.array([r.dbe for r in self.images if r.dbe is not None], dtype=np.float64)
            out["boundary"] = {
                "n_images": len(dbes),
                "max_dist_px": np.float64(DBE_MAX_DIST_PX),
                "edge_space": cfg.edge_space,
                "dbe_acc": np.float64(dbes[:, 0].mean()) if len(dbes) else None,
                "dbe_comp": np.float64(dbes[:, 1].mean()) if len(dbes) else None,
            }
        if per_image:
            out["per_image"] = [
                {
                    **r.metrics,
                    "ratio": r.ratio,
                    "n_pixels": r.n_pixels,
                    "dbe_acc": None if r.dbe is None else r.dbe[0],
                    "dbe_comp": None if r.dbe is None else r.dbe[1],
                }
                for r in self.images
            ]
        return out


def evaluate_dataset(
    pairs: Iterable[tuple[Any, Any]], config: MetricConfig, per_image: bool = False
) -> dict[str, Any]:
    """:meth:`MetricAccumulator.summary` of ``(gt, pred)`` pairs of ``(H, W)`` depths [m]."""
    acc = MetricAccumulator(config)
    for gt, pred in pairs:
        acc.add(gt, pred)
    return acc.summary(per_image=per_image)


def compute_metrics(
    gt: Any,
    pred: Any,
    *,
    median_scaling: bool,
    min_depth: float = MIN_DEPTH,
    max_depth: float = MAX_DEPTH_STREET,
    scale_factor: float = 1.0,
) -> dict[str, np.float64]:
    """Metrics of one ``(H, W)`` or ``(B, H, W)`` prediction against true depth [m], the form
    training-time validation and the environments' diagnostics use. A batch is scored per image
    and averaged over images; predictions are clamped to the caps."""
    g, p = _as_array(gt), _as_array(pred)
    if g.ndim == 2:
        g, p = g[None], p[None]
    if g.ndim == 4 and g.shape[1] == 1:  # (B, 1, H, W)
        g, p = g[:, 0], p[:, 0]
    config = MetricConfig(
        median_scaling=median_scaling,
        scale_factor=scale_factor,
        min_depth=min_depth,
        max_depth=max_depth,
        clamp_min=min_depth if min_depth > 0 else MIN_DEPTH,
        clamp_max=max_depth,
    )
    return evaluate_dataset(zip(g, p, strict=True), config)["metrics"]
