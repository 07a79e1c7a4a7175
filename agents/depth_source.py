"""The depth model a ``pred-depth`` agent sees through: loaded from a checkpoint or a shipped
model's name, its scale resolved and, for a relative-scale (monocular) model, calibrated once
on data with exact depth (:func:`load_depth_source`, :func:`calibrate_scale`)."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, replace

import envs  # noqa: F401  (registers the SimDepth ids)
from agents.observations import ObsConfig
from depth.estimator import DepthEstimator
from depth.evaluation import calibrate_scale
from simdepth.errors import UserError

_CALIBRATIONS: dict[tuple, float] = {}
"""``--calibrate`` factors already computed in this process."""


@dataclass(frozen=True)
class DepthSource:
    """The depth model behind a ``pred-depth`` agent: the estimator (``depth_scale_factor`` or
    the ``--calibrate`` factor applied) and the scale its wrapper delivers (``auto``
    resolved: ``metric``, ``none`` or the privileged ``median-true``)."""

    estimator: DepthEstimator
    scale: str


def load_depth_source(cfg: ObsConfig) -> DepthSource:
    """The :class:`DepthSource` of ``cfg.depth_checkpoint`` (a file or a shipped model's name);
    a bad checkpoint or a scale that cannot be honoured is a :class:`UserError`."""
    from depth.networks.weights import CheckpointError
    from depth.registry import resolve

    try:
        path = str(resolve(cfg.depth_checkpoint))  # a file, or a shipped model's name
    except CheckpointError as err:
        raise UserError(f"--depth-checkpoint: {err}") from None
    if not os.path.isfile(path):
        raise UserError(f"--depth-checkpoint {path}: not found")
    try:
        est = DepthEstimator.from_checkpoint(
            path, cfg.device, fast=cfg.depth_fast, engine=cfg.depth_engine
        )
    except CheckpointError as err:
        raise UserError(str(err)) from None
    factor = cfg.depth_scale_factor
    if cfg.calibrate:
        if est.scale == "metric":
            raise UserError(f"{path} is metric (stereo-trained): it needs no --calibrate")
        # train-agent loads the estimator for its training and its evaluation environments:
        # calibrate once per checkpoint file, data set and numeric path.
        key = (os.path.abspath(path), os.stat(path).st_mtime_ns, os.path.abspath(cfg.calibrate),
               cfg.device, cfg.depth_fast, est.engine)  # fmt: skip
        if key not in _CALIBRATIONS:
            _CALIBRATIONS[key] = calibrate_scale(est, cfg.calibrate)
            print(
                f"calibrated on {cfg.calibrate} (val split): "
                f"--depth-scale-factor {_CALIBRATIONS[key]:.4f}",
                file=sys.stderr,
            )
        factor = _CALIBRATIONS[key]
    if factor != 1.0:
        meta = replace(est.meta, depth_scale=est.meta.depth_scale * factor)
        est = est.rescaled(meta)
    scale = cfg.pred_scale
    if scale == "auto":
        scale = "metric" if est.scale == "metric" else "none"
    if scale == "none" and est.scale != "metric" and est.meta.depth_scale == 1.0:
        raise UserError(
            f"{path} is a relative-scale (monocular) checkpoint and nothing sets its scale: its "
            "depth would be in the network's units, not metres. Add --calibrate DATA (a "
            "generated dataset with exact depth, e.g. data/indoor), or a --depth-scale-factor "
            "from an earlier calibration, or use the privileged --pred-scale median-true"
        )
    if scale == "metric" and est.scale != "metric":
        raise UserError(
            f"{path} is a relative-scale (monocular) checkpoint: use --pred-scale none with a "
            "--depth-scale-factor calibration, or the privileged median-true"
        )
    return DepthSource(est, scale)
