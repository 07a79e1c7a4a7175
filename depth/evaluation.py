"""The evaluation core: :func:`evaluate` scores any ``predict(rgb) -> depth`` callable on a
stream of :class:`EvalSample` under a protocol, so the same code path scores a checkpoint,
another method's predictions, or the exact depth itself. ``depth.eval_report`` writes what it
returns; ``depth.eval_depth`` is the command.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from depth.figures import Example
from depth.metrics import MetricAccumulator, MetricConfig, evaluate_image, valid_mask
from depth.protocols import Protocol, apply_crop

CURVE_BINS = 40
"""Equal-width distance bins of the abs_rel curve, from 0 to the protocol's cap."""

Predictor = Callable[[np.ndarray], np.ndarray]
"""``predict(rgb)``: a ``(H, W, 3)`` uint8 network input -> its ``(h, w)`` depth [m] (any size;
the protocol resizes it to the ground truth)."""


@dataclass
class EvalSample:
    """One test image as a reader gives it: uncropped RGB and true depth [m], 0 = none."""

    name: str
    rgb: np.ndarray
    depth: np.ndarray


def sim_samples(ds: Any, entries: Iterable[tuple[str, int, str]]) -> Iterator[EvalSample]:
    """The ``(sequence, index, side)`` entries of a generated dataset (``SimDataset``) as
    samples, read one at a time."""
    for seq, i, side in entries:
        yield EvalSample(f"{seq} {i} {side}", ds.rgb(seq, i, side), ds.depth(seq, i, side))


@dataclass
class Evaluation:
    """What :func:`evaluate` measured."""

    protocol: Protocol
    config: MetricConfig
    accumulator: MetricAccumulator
    """One result per scored image, under ``config``."""
    curve: MetricAccumulator
    """The same images over :data:`CURVE_BINS` fine distance bins (no boundary errors)."""
    names: list[str] = field(default_factory=list)
    """Names of the scored images, in the accumulator's order."""
    skipped: list[str] = field(default_factory=list)
    """Images without a single valid true-depth pixel (nothing to score)."""
    examples: list[Example] = field(default_factory=list)
    seconds: float = 0.0

    def summary(self) -> dict[str, Any]:
        """The accumulator's summary with image names in ``per_image``, and the abs_rel curve."""
        out = self.accumulator.summary(per_image=True)
        for entry, name in zip(out["per_image"], self.names, strict=True):
            entry["name"] = name
        out["abs_rel_by_distance"] = [
            {k: b[k] for k in ("lo", "hi", "n_pixels", "n_images", "abs_rel")}
            for b in self.curve.summary()["bins"]
        ]
        return out


def curve_edges(protocol: Protocol) -> tuple[float, ...]:
    """Edges of the abs_rel curve's bins: 0 to the true-depth cap (the clamp when the protocol
    has no cap, as ``kitti-benchmark``)."""
    cap = protocol.max_depth if math.isfinite(protocol.max_depth) else protocol.clamp_max
    if cap is None or not math.isfinite(cap):
        raise ValueError(f"protocol {protocol.name} has neither a depth cap nor a clamp")
    return tuple(float(e) for e in np.linspace(0.0, cap, CURVE_BINS + 1))


def _rgb_region(image: np.ndarray, gt_hw: tuple[int, int], protocol: Protocol) -> np.ndarray:
    """The part of the network input that the scored region (``eval_crop`` of the ``gt_hw``
    true depth) covers, at the input's own resolution."""
    if protocol.eval_crop is None:
        return image
    rows, cols = protocol.eval_crop.slices(gt_hw)
    r0, r1, _ = rows.indices(gt_hw[0])
    c0, c1, _ = cols.indices(gt_hw[1])
    h, w = image.shape[:2]
    return image[
        round(r0 * h / gt_hw[0]) : round(r1 * h / gt_hw[0]),
        round(c0 * w / gt_hw[1]) : round(c1 * w / gt_hw[1]),
    ]


def scaled_prediction(pred: np.ndarray, ratio: float, config: MetricConfig) -> np.ndarray:
    """The prediction as :func:`depth.metrics.evaluate_image` scores it: known scale, median
    ratio when median scaling, clamp."""
    p = pred * config.scale_factor
    if config.median_scaling:
        p = p * ratio
    if config.clamp_min is not None or config.clamp_max is not None:
        p = np.clip(p, config.clamp_min, config.clamp_max)
    return p


def _example_indices(total: int, n: int) -> set[int]:
    """Indices of the ``n`` images drawn, spread evenly over a run of ``total``."""
    if n <= 0:
        return set()
    if total <= n:
        return set(range(n))
    return {int(i) for i in np.round(np.linspace(0, total - 1, n))}


def evaluate(
    samples: Iterable[EvalSample],
    predict: Predictor,
    protocol: Protocol,
    config: MetricConfig,
    *,
    input_size: tuple[int, int] | None = None,
    n_examples: int = 4,
    total: int | None = None,
    progress: bool = True,
) -> Evaluation:
    """Score ``predict`` on ``samples`` under ``protocol``.

    Per image: :meth:`Protocol.prepare_image` (crop, resize to ``input_size``; None keeps the
    image's size) -> ``predict`` -> :meth:`Protocol.prepare` (resize to the true depth, crops)
    -> :func:`depth.metrics.evaluate_image` with ``config``. Images without valid true depth are
    skipped and listed. ``total`` sizes the progress bar and spreads the ``n_examples`` figure
    rows over the run.
    """
    from tqdm import tqdm

    acc = MetricAccumulator(config)
    curve = MetricAccumulator(replace(config, bin_edges=curve_edges(protocol), boundary=False))
    result = Evaluation(protocol, config, acc, curve)
    drawn = _example_indices(total, n_examples) if total is not None else None
    start = time.perf_counter()
    bar = tqdm(
        samples, total=total, desc=f"eval-depth {protocol.name}", unit="img", disable=not progress
    )
    for index, sample in enumerate(bar):
        image = protocol.prepare_image(sample.rgb, input_size)
        pred = np.asarray(predict(image), dtype=np.float64)
        if pred.ndim != 2:
            raise ValueError(f"{sample.name}: predict must return (h, w) depth, got {pred.shape}")
        gt, p = protocol.prepare(sample.depth, pred)
        valid = valid_mask(gt, config.min_depth, config.max_depth)
        if not valid.any():
            result.skipped.append(sample.name)
            continue
        try:
            scored = evaluate_image(gt, p, config)
        except ValueError as err:
            raise ValueError(f"{sample.name}: {err}") from None
        acc.add_result(scored)
        curve.add_result(evaluate_image(gt, p, curve.config))
        result.names.append(sample.name)
        if (index in drawn) if drawn is not None else len(result.examples) < n_examples:
            gt_hw = apply_crop(np.asarray(sample.depth), protocol.gt_crop).shape[:2]
            result.examples.append(
                Example(
                    name=sample.name,
                    rgb=_rgb_region(image, gt_hw, protocol),
                    gt=gt,
                    pred=scaled_prediction(p, scored.ratio, config),
                    valid=valid,
                )
            )
        bar.set_postfix(abs_rel=f"{float(scored.metrics['abs_rel']):.3f}", refresh=False)
    bar.close()
    result.seconds = time.perf_counter() - start
    if not len(acc):
        raise ValueError("no image had valid ground truth; nothing was scored")
    return result


def calibrate_scale(estimator, data: str | os.PathLike[str], split: str = "val", n: int = 40):
    """One global metres-per-unit factor for a relative-scale estimator: the median over ``n``
    images of a generated dataset's ``split`` of ``median(true) / median(predicted)``.

    A calibration done once on data with known depth; the agent then runs without the exact
    depth (unlike the per-frame ``median-true`` scale)."""
    from depth.metrics import EVAL_MAX_DEPTH, MIN_DEPTH, median_ratio, valid_mask
    from depth.readers.sim import SimDataset
    from simdepth.errors import UserError

    ds = SimDataset(data)
    cap = EVAL_MAX_DEPTH[ds.scene]
    entries = ds.split(split)
    if not entries:
        raise UserError(f"split {split!r} of {data} is empty")
    ratios = []
    for k in np.linspace(0, len(entries) - 1, min(n, len(entries))).round().astype(int):
        seq, i, side = entries[int(k)]
        gt = ds.depth(seq, i, side)
        pred = estimator.predict(ds.rgb(seq, i, side))[0]
        valid = valid_mask(gt, MIN_DEPTH, cap)
        if valid.any():
            ratios.append(float(median_ratio(gt[valid], pred[valid])))
    if not ratios:
        raise UserError(f"no image of {data} split {split!r} has valid depth")
    return float(np.median(ratios))
