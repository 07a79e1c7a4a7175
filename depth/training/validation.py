"""Validation during training: the errors against the val split's exact depth and the
prediction's spread, the number that picks ``best.pth``, and the warning for a stereo-trained
run whose scale is off."""

from __future__ import annotations

import math

import numpy as np
import torch

from depth.training.config import TrainConfig

#: Predicted depth this many times too long or too short on the val split, at the end of a
#: stereo-trained run: its scale was not learnt, and a warning says how to calibrate it.
SCALE_WARNING = 2.0
FLAT_SPREAD = 0.05
"""A validation prediction whose depth spread (std / mean per image) is below this is flat."""


@torch.no_grad()
def batch_spread(disp: torch.Tensor, cfg: TrainConfig) -> float:
    """The depth spread of a training batch's original-view prediction (the measure
    :func:`validate` reports, per image std / mean of the depth, averaged): logged every
    ``log_every`` steps, so that a map going flat shows long before the epoch's validation."""
    from depth.geometry import disp_to_depth

    _, depth = disp_to_depth(disp.float(), cfg.min_depth, cfg.max_depth)
    flat = depth.flatten(1)
    return float((flat.std(dim=1) / flat.mean(dim=1)).mean())


@torch.inference_mode()
def validate(cfg: TrainConfig, depth_net, val_ds, device, scene: str) -> dict:
    """Median-scaled (M) or metric (MS) errors against the exact depth of the val split, and
    the prediction's ``spread``: std / mean of the predicted depth over each image, averaged
    (a real depth map of the simulated worlds has about 0.5-1; below FLAT_SPREAD it is flat)."""
    from depth.geometry import disp_to_depth
    from depth.metrics import MetricAccumulator
    from depth.protocols import get_protocol

    protocol = get_protocol("sim", scene)
    acc = MetricAccumulator(protocol.metric_config(cfg.mode))
    # M is median-scaled already: its median-scaled AbsRel is the same accumulator's.
    median = (
        acc
        if acc.config.median_scaling
        else MetricAccumulator(protocol.metric_config(cfg.mode, median_scaling=True))
    )
    was_training = depth_net.training
    depth_net.eval()
    n = len(val_ds) if not cfg.val_images else min(cfg.val_images, len(val_ds))
    idx = np.linspace(0, len(val_ds) - 1, n).round().astype(int)
    spreads = []
    for i in idx:
        item = val_ds[int(i)]
        x = item["color"][0][None].to(device)
        disp = depth_net(x)[0].float()
        _, depth = disp_to_depth(disp, cfg.min_depth, cfg.max_depth)
        gt = item["depth_gt"].numpy()
        pred = depth[0, 0].cpu().numpy()
        acc.add_result(protocol.evaluate(gt, pred, acc.config))
        if median is not acc:
            median.add_result(protocol.evaluate(gt, pred, median.config))
        spreads.append(float(depth.std() / depth.mean()))
    depth_net.train(was_training)
    s = acc.summary()
    return {
        "abs_rel": float(s["metrics"]["abs_rel"]),
        "rmse": float(s["metrics"]["rmse"]),
        "delta1": float(s["metrics"]["delta1"]),
        "abs_rel_median": float(median.summary()["metrics"]["abs_rel"]),
        "scale": float(s["scaling"]["ratio_median"]),
        "spread": float(np.mean(spreads)),
        "n_images": int(s["n_images"]),
    }


def selection_key(cfg: TrainConfig) -> str:
    """The key of a validation (``validate``'s dict, a log.jsonl line) whose lowest value
    makes best.pth: ``abs_rel`` (the mode's protocol: metric for S and MS, median-scaled for
    M) unless ``--select-by median`` asks for ``abs_rel_median``."""
    return "abs_rel_median" if cfg.select_by == "median" else "abs_rel"


def scale_warning(cfg: TrainConfig, val: dict | None) -> str | None:
    """What to tell the user when a stereo-trained run's validation depth is off by
    ``SCALE_WARNING`` or more (``val["scale"]`` = median of median(true) / median(predicted))."""
    if cfg.mode == "M" or not val or "scale" not in val:
        return None
    k = float(val["scale"])
    if not math.isfinite(k) or k <= 0 or 1 / SCALE_WARNING < k < SCALE_WARNING:
        return None
    how = f"{k:.1f} times too short" if k > 1 else f"{1 / k:.1f} times too long"
    return (
        f"the predicted depth is {how} on the val split (median of median(true) / "
        f"median(predicted) {k:.3g}): the stereo term has not set the scale yet. Its shape "
        f"may still be good (median-scaled AbsRel {val.get('abs_rel_median', math.nan):.3f}); "
        "calibrate the file when you export it (simdepth export-model --checkpoint ... "
        f"--calibrate {cfg.data}), train longer, or pick checkpoints with --select-by median"
    )
