"""The run's checkpoints (``last.pth`` to resume, ``best.pth`` for inference), and the starting
weights a new run takes from a checkpoint or shipped model (``--init-depth``,
``--init-encoder``)."""

from __future__ import annotations

import sys
from dataclasses import asdict
from pathlib import Path

from depth.training.config import MODES, TrainConfig


def save_run_checkpoint(
    path: Path,
    cfg: TrainConfig,
    depth_net,
    pose_net,
    optimizer,
    step: int,
    epoch: int,
    best: float,
    val: dict | None,
    *,
    resume_state: bool = True,
    train_seconds: float = 0.0,
) -> None:
    """Write a run checkpoint (``depth.checkpoint`` layout, loadable with ``weights_only``).

    ``resume_state=True`` (``last.pth``): what an exact ``--resume`` needs, the networks plus
    the AdamW state, step, epoch, best validation AbsRel (of ``selection_key``), last
    validation and the seconds trained so far (a ``--time-budget-min`` run resumes with what
    is left of its budget). ``resume_state=False``
    (``best.pth``, files for inference): the networks, their metadata (size, depth range,
    config), the step and the validation numbers only. The AdamW moments are twice the
    networks' size (244 of 366 MB at ResNet18), and nothing resumes from a best file. Both
    carry the training data's camera rig (``rig``, ``depth.rig.training_rig``) when its
    calib.json says it."""
    from depth.checkpoint import save_checkpoint
    from depth.rig import training_rig

    unwrap = lambda m: m.module if hasattr(m, "module") else m  # noqa: E731
    extra = {"step": step, "val": val or {}}
    # The camera rig of the training data (calib.json), for DepthEstimator.rig and
    # export-model; absent when the data does not record one (KITTI).
    rig, _ = training_rig(asdict(cfg), cfg.height, cfg.width)
    if rig is not None:
        extra["rig"] = rig.to_dict()
    if resume_state:
        extra |= {
            "optimizer": optimizer.state_dict(),
            "epoch": epoch,
            "best_abs_rel": best,
            "train_seconds": train_seconds,
        }
    save_checkpoint(
        path,
        unwrap(depth_net),
        height=cfg.height,
        width=cfg.width,
        use_stereo="s" in MODES[cfg.mode],
        pose_net=unwrap(pose_net) if pose_net else None,
        min_depth=cfg.min_depth,
        max_depth=cfg.max_depth,
        config=asdict(cfg),
        extra=extra,
    )


def start_weights(cfg: TrainConfig) -> tuple[str, bool] | None:
    """The checkpoint a run's DepthNet starts from and whether it gives the encoder alone
    (``--init-encoder``), or None (random or ImageNet weights)."""
    if cfg.init_depth or cfg.init_encoder:
        return cfg.init_depth or cfg.init_encoder, bool(cfg.init_encoder)
    return None


def check_start(ck, want, encoder_only: bool) -> None:
    """Refuse a starting checkpoint ``ck`` whose DepthNet does not fit config ``want``."""
    from depth.checkpoint import CheckpointError

    have = ck.meta.net
    if encoder_only:
        same = (have.backbone, have.full_scale) == (want.backbone, want.full_scale)
        option, fix = "--init-encoder", "--backbone / --full-scale"
    else:
        same, option, fix = have == want, "--init-depth", "--backbone / --decoder / --full-scale"
    if not same:
        raise CheckpointError(
            f"{option} {ck.path}: its DepthNet is {have.to_dict()}, this run builds "
            f"{want.to_dict()}; pick {fix} to match it"
        )


def init_from_checkpoint(
    depth_net, pose_net, path: str, verbose: bool = True, encoder_only: bool = False
) -> None:
    """Load the DepthNet (and, when the file has one, the PoseNet) of checkpoint or shipped
    model ``path`` into freshly built networks of the same architecture; ``encoder_only``:
    the DepthNet's encoder alone (backbone and full-scale branch must match)."""
    from depth.checkpoint import load_checkpoint, load_released

    ck = load_checkpoint(path)
    check_start(ck, depth_net.config, encoder_only)
    load_released(depth_net.encoder, ck.states["encoder"], "encoder")
    pose = (
        pose_net is not None
        and not encoder_only
        and "pose_encoder" in ck.states
        and "pose" in ck.states
    )
    if not encoder_only:
        load_released(depth_net.decoder, ck.states["depth"], "depth decoder")
    if pose:
        load_released(pose_net.encoder, ck.states["pose_encoder"], "pose encoder")
        load_released(pose_net.decoder, ck.states["pose"], "pose decoder")
    if verbose:
        nets = ("encoder" if encoder_only else "DepthNet and PoseNet" if pose else
                "DepthNet" if pose_net is None else "DepthNet (PoseNet from scratch)")  # fmt: skip
        print(f"starting weights: {nets} from {ck.path}", file=sys.stderr)
