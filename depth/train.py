"""``simdepth train-depth``: BDEdepth self-supervised training, M (monocular) or MS (+ stereo).

Read top to bottom: the config, seeding, data, networks, then the loop. Everything random is a
pure function of (seed, epoch, step), so ``--resume`` after a kill continues exactly.

    simdepth train-depth --data data/street --out runs/street_bdedepth --epochs 20
    torchrun --nproc_per_node 2 -m simdepth train-depth --data data/street --out runs/ddp

The run folder holds ``config.json``, TensorBoard logs (``tb/``), ``last.pth`` (every
``--checkpoint-every`` steps and at the end; what resume needs), ``best.pth`` (lowest
validation AbsRel, metric or median-scaled as ``--select-by`` says; the networks only, for
inference) and
``log.jsonl`` (one line per validation).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist

from simdepth.errors import SimdepthError

PRESETS = ("bdedepth", "monodepth2")
#: Training modes and the frames each target is warped from (Monodepth2's M, S and MS).
MODES = {"M": (0, -1, 1), "MS": (0, -1, 1, "s"), "S": (0, "s")}
PRECISIONS = ("auto", "bf16", "bf16-encoder", "fp32")
SELECT_BY = ("auto", "metric", "median")
#: Predicted depth this many times too long or too short on the val split, at the end of a
#: stereo-trained run: its scale was not learnt, and a warning says how to calibrate it.
SCALE_WARNING = 2.0
SATURATED_DISP = 1e-4
"""A sigmoid disparity whose maximum over a batch is below this has collapsed to max depth;
one whose minimum is above ``1 - SATURATED_DISP`` has collapsed to min depth."""
COLLAPSE_STEPS = 20
"""Consecutive saturated steps after which training stops (it cannot recover)."""


FLAT_SPREAD = 0.05
"""A validation prediction whose depth spread (std / mean per image) is below this is flat."""


class TrainingCollapsed(SimdepthError, RuntimeError):
    """The disparity saturated at 0 or at 1 everywhere; the run cannot recover."""


def saturated_end(disp: torch.Tensor) -> str | None:
    """Which end a batch's sigmoid disparity ``disp`` (values in [0, 1]) sits at everywhere:
    ``"max-depth"`` (all below SATURATED_DISP), ``"min-depth"`` (all above 1 - SATURATED_DISP)
    or None. Either way the sigmoid's gradient is gone and the depth is one constant."""
    if float(disp.max()) < SATURATED_DISP:
        return "max-depth"
    if float(disp.min()) > 1.0 - SATURATED_DISP:
        return "min-depth"
    return None


#: Options a resumed run may change: they do not change what it trains (``threads`` may change
#: float rounding, as any change of thread count does), except where it ends — ``max_steps``,
#: ``epochs``, ``time_budget_min``: raising them is how a run is trained on across sessions,
#: and its learning-rate drop (at ``lr_drop`` of the end) moves with them. Every other field
#: must match.
RESUME_MAY_CHANGE = (
    "out", "progress", "workers", "threads", "preload", "log_every", "checkpoint_every",
    "max_steps", "epochs", "time_budget_min",
)  # fmt: skip
_PATH_FIELDS = ("data", "pretrained", "pose_pretrained", "init_depth", "init_encoder")
#: Files of a run folder written atomically, whose temporaries a kill can leave.
_RUN_FILES = ("last.pth", "best.pth", "config.json")


@dataclass
class TrainConfig:
    """Every knob of a training run (the CLI is built from these fields)."""

    data: str = ""
    """dataset root: a `simdepth generate` folder, or KITTI raw (with --dataset kitti)"""
    out: str = "runs/depth"
    """run folder"""
    dataset: str = "sim"
    """sim (generated layout) or kitti (raw layout + Monodepth2 split files)"""
    train_split: str = "train"
    """sim: split name; kitti: path of the training split file"""
    image_ext: str = "png"
    """kitti: image file extension (png, or jpg for Monodepth2's converted copies)"""
    val_split: str = "val"
    """sim: split name (empty: no validation); kitti: path of a split file (empty: none)"""
    mode: str = "M"
    """M (monocular video), MS (monocular video + stereo pairs) or S (stereo pairs only, no
    PoseNet; Monodepth2's S)"""
    preset: str = "bdedepth"
    """bdedepth (grid decoder, full-scale branch, RC + SP + distillation) or monodepth2"""
    backbone: str = "resnet18"
    """resnet18 or hrnet18"""
    height: int = 192
    """training image height"""
    width: int = 640
    """training image width"""
    resize_crop: bool | None = None
    """Resizing-Cropping view (default: on for bdedepth, off for monodepth2)"""
    split_permute: bool | None = None
    """Splitting-Permuting view (default: on for bdedepth, off for monodepth2)"""
    distill: bool | None = None
    """self-distillation terms; need RC or SP (default: on for bdedepth, off for monodepth2)"""
    detach: str = "none"
    """stop-gradient of the distillation: none (released code; default), teacher or student"""
    views_forward: str = "separate"
    """separate (a DepthNet pass per view, batch norm per view, as released) or joint"""
    sp_smooth: str = "restored"
    """SP-view smoothness: restored (as released) or permuted (in the permuted layout)"""
    rc_distill: str = "box"
    """RC distillation: box (rounded crop box, as released) or exact (sub-pixel resampling)"""
    pyramid: int = 1
    """image scales of the photometric term (1: full resolution, as released; n: its mean over
    the images average-pooled by 1, 2, ..., 2**(n-1), a departure, docs/training.md)"""
    automask: bool = True
    """Monodepth2's auto-mask (as released; --no-automask trains on every pixel, a departure
    measured on the indoor worlds in docs/models.md)"""
    full_scale: bool | None = None
    """full-scale encoder branch (default: on for bdedepth, off for monodepth2)"""
    decoder: str = ""
    """grid or unet (default: grid for bdedepth, unet for monodepth2)"""
    epochs: int = 20
    """epochs (paper: 20)"""
    max_steps: int = 0
    """stop after this many steps (0: epochs decide); the LR schedule follows it"""
    time_budget_min: float = 0.0
    """stop after this many minutes of training (0: no limit); the LR drop then follows time"""
    batch_size: int = 10
    """images per step and process (paper: 10)"""
    lr: float = 1e-4
    """AdamW learning rate, dropped 10x for the last quarter (paper: 1e-4; from random weights
    the full method trains better at 3e-4 on the street data in M, docs/training.md)"""
    lr_drop: float = 0.75
    """fraction of training after which the LR drops 10x (paper: 15 of 20 epochs)"""
    warmup_steps: int = 0
    """linear LR warm-up from lr / warmup-steps over the first steps (0: none, as released)"""
    distill_ramp_steps: int = 0
    """ramp the distillation weight lambda linearly from 0 over the first steps (0: constant
    lambda from step 0, as released; a departure for training from random weights)"""
    weight_decay: float = 1e-2
    """AdamW weight decay (PyTorch's default)"""
    clip_grad: float = 0.0
    """clip the gradient norm to this (0: off, as the released code's default --clip_grad -1)"""
    min_depth: float = 0.1
    max_depth: float = 100.0
    pretrained: str = ""
    """local ImageNet weights for the encoder (torchvision resnet18 / HRNet-W18-C file)"""
    pose_pretrained: str = ""
    """local ImageNet resnet18 weights for the PoseNet"""
    init_depth: str = ""
    """start from this simdepth checkpoint or shipped model's DepthNet (fine-tuning; its
    architecture must be this run's); its PoseNet too when the file has one"""
    init_encoder: str = ""
    """start the DepthNet's encoder from this checkpoint or shipped model's (as ImageNet
    weights would start it); decoder and PoseNet from scratch"""
    precision: str = "auto"
    """auto (bf16 with the grid decoder on a device with native bf16 -- AMX or AVX512-BF16 CPUs,
    recent GPUs -- else fp32; fp32 with the U-Net: from random weights the U-Net rows collapsed
    in bf16, docs/training.md), bf16 (autocast: the convolutions in bfloat16, the
    disparity heads and the losses in float32), bf16-encoder (decoder in float32 too) or fp32"""
    channels_last: bool = True
    """networks in channels-last memory format (faster convolutions on CPU and GPU)"""
    workers: int = 2
    """data-loader worker processes"""
    preload: bool = True
    """decode and resize the split's frames once into memory"""
    seed: int = 0
    checkpoint_every: int = 200
    """steps between checkpoints (atomic)"""
    log_every: int = 10
    """steps between TensorBoard scalars"""
    val_images: int = 200
    """validation images per evaluation (0: all)"""
    val_every: int = 0
    """steps between validations within an epoch, besides each epoch's end (0: at epoch ends
    only); every validation is a log.jsonl line, and the best of them is best.pth"""
    select_by: str = "auto"
    """the validation AbsRel that picks best.pth: metric (the depth as predicted), median (each
    image median-scaled first: for a stereo-trained run whose scale is to be calibrated
    afterwards) or auto (median for M, metric for S and MS: the protocol of the paper's
    tables)"""
    device: str = "cpu"
    """cpu or cuda"""
    sync_bn: bool = False
    """SyncBatchNorm across processes (DDP)"""
    threads: int = 0
    """torch CPU threads per process (0: PyTorch's default)"""
    progress: bool = True

    def __post_init__(self) -> None:
        problems = []
        if not 1 <= self.pyramid <= 6:
            problems.append(f"--pyramid must be 1 to 6 image scales, got {self.pyramid}")
        if self.mode not in MODES:
            problems.append(f"mode must be one of {', '.join(MODES)}, got {self.mode!r}")
        elif self.mode == "S" and self.pose_pretrained:
            problems.append(
                "--pose-pretrained starts a PoseNet, and S training has none: drop it or "
                "train --mode MS"
            )
        if self.select_by not in SELECT_BY:
            problems.append(
                f"--select-by must be one of {', '.join(SELECT_BY)}, got {self.select_by!r}"
            )
        elif self.select_by == "metric" and self.mode == "M":
            problems.append(
                "--select-by metric: a monocular (M) run learns depth up to an unknown scale, "
                "so its metric AbsRel says nothing of its quality; use median (or auto)"
            )
        if self.preset not in PRESETS:
            problems.append(f"preset must be one of {PRESETS}, got {self.preset!r}")
        if self.precision not in PRECISIONS:
            problems.append(
                f"precision must be one of {', '.join(PRECISIONS)}, got {self.precision!r}"
            )
        if self.dataset not in ("sim", "kitti"):
            problems.append(f"dataset must be sim or kitti, got {self.dataset!r}")
        for name in ("height", "width", "batch_size", "epochs"):
            if getattr(self, name) <= 0:
                problems.append(f"{name} must be positive, got {getattr(self, name)}")
        if self.height % 32 or self.width % 32:
            problems.append(
                f"height and width must be multiples of 32, got {self.height}x{self.width}"
            )
        if self.decoder not in ("", "grid", "unet"):
            problems.append(f"decoder must be grid or unet, got {self.decoder!r}")
        problems += self._range_problems()
        if problems:
            raise ValueError("; ".join(problems))
        # A preset gives the defaults; each component can be switched on or off over it
        # (the ablations of Table V: "baseline + X", "ours w/o X").
        full = self.preset == "bdedepth"
        distill_asked = self.distill
        for name in ("resize_crop", "split_permute", "distill", "full_scale"):
            if getattr(self, name) is None:
                setattr(self, name, full)
        if not self.decoder:
            self.decoder = "grid" if full else "unet"
        if self.precision == "auto":
            # Measured (docs/training.md): the Monodepth2 U-Net rows saturated to max depth in
            # bf16 in 3 of 8 seeded runs and in none of 3 in float32; the 6 grid-decoder runs did
            # not. bf16 only where the device has it natively: emulated, it is slower than fp32.
            from depth.hardware import native_bf16

            grid_bf16 = self.decoder == "grid" and native_bf16(self.device)
            self.precision = "bf16" if grid_bf16 else "fp32"
        if self.distill and not (self.resize_crop or self.split_permute):
            if distill_asked is None:
                self.distill = False  # both views off: nothing left to distil
            else:
                raise ValueError(
                    "--distill needs an augmented view to distil into: add --resize-crop "
                    "and/or --split-permute"
                )

    def _range_problems(self) -> list[str]:
        """What is wrong with the numeric options, the device and the objective's choices,
        each as a message naming the option and what it takes. Refused here, before any
        work, rather than as a division by zero, a silent no-op or a crash steps later."""
        problems = []

        def bad(x: float, lowest: float, inclusive: bool) -> bool:
            # NaN and inf compare false / pass comparisons: refuse them explicitly.
            return not math.isfinite(x) or (x < lowest if inclusive else x <= lowest)

        if bad(self.min_depth, 0.0, inclusive=False):
            problems.append(
                f"--min-depth must be a positive number (the depth of disparity 1, the nearest "
                f"the network predicts), got {self.min_depth}"
            )
        if bad(self.max_depth, 0.0, inclusive=False) or self.max_depth <= self.min_depth:
            problems.append(
                f"--max-depth must be above --min-depth (the depth range the disparity maps "
                f"to), got --min-depth {self.min_depth} --max-depth "
                f"{self.max_depth}; e.g. --min-depth 0.1 --max-depth 100"
            )
        for name, what in (
            ("checkpoint_every", "steps between checkpoints"),
            ("log_every", "steps between TensorBoard scalars"),
        ):
            if getattr(self, name) <= 0:
                problems.append(
                    f"--{name.replace('_', '-')} must be at least 1 ({what}), "
                    f"got {getattr(self, name)}"
                )
        for name, what in (
            ("max_steps", "0: the epochs decide"),
            ("warmup_steps", "0: no warm-up"),
            ("distill_ramp_steps", "0: constant lambda"),
            ("time_budget_min", "minutes; 0: no limit"),
            ("weight_decay", "0: off"),
            ("clip_grad", "0: off"),
            ("val_images", "0: all"),
            ("val_every", "0: at epoch ends only"),
            ("workers", "0: load in the main process"),
            ("threads", "0: PyTorch's default"),
        ):
            if bad(getattr(self, name), 0.0, inclusive=True):
                problems.append(
                    f"--{name.replace('_', '-')} must be 0 or more ({what}), "
                    f"got {getattr(self, name)}"
                )
        starts = [f"--{n.replace('_', '-')}" for n in ("pretrained", "init_depth", "init_encoder")
                  if getattr(self, n)]  # fmt: skip
        if len(starts) > 1:
            problems.append(
                f"{' and '.join(starts)} both give the DepthNet's starting weights: keep one"
            )
        if bad(self.lr, 0.0, inclusive=False):
            problems.append(f"--lr must be a positive number (paper: 1e-4), got {self.lr}")
        if bad(self.lr_drop, 0.0, inclusive=False) or self.lr_drop > 1:
            problems.append(
                f"--lr-drop must be in (0, 1] (the fraction of training after which the LR "
                f"drops 10x; paper: 0.75, 1: never), got {self.lr_drop}"
            )
        if self.device not in ("cpu", "cuda"):
            problems.append(f"--device must be cpu or cuda, got {self.device!r}")
        elif self.device == "cuda" and not torch.cuda.is_available():
            problems.append(
                "--device cuda: PyTorch sees no CUDA device here (torch.cuda.is_available() "
                "is false); train with --device cpu"
            )
        # The objective's choices, checked here so that a bad value stops the run before any
        # data is read.
        from depth.objective import CHOICES

        for name, allowed in CHOICES.items():
            if getattr(self, name) not in allowed:
                problems.append(
                    f"--{name.replace('_', '-')} must be one of {', '.join(allowed)}, "
                    f"got {getattr(self, name)!r}"
                )
        return problems


# ------------------------------------------------------------------------------------------
# Pieces


def build_datasets(cfg: TrainConfig):
    from depth.data import KittiTripletDataset, SimTripletDataset

    frame_ids = MODES[cfg.mode]
    common = dict(height=cfg.height, width=cfg.width, frame_ids=frame_ids, seed=cfg.seed)
    if cfg.dataset == "sim":
        train = SimTripletDataset(cfg.data, cfg.train_split, train=True, **common)
        val = (
            SimTripletDataset(
                cfg.data,
                cfg.val_split,
                train=False,
                with_depth=True,
                **{**common, "frame_ids": (0,)},
            )
            if cfg.val_split
            else None
        )
    else:
        train = KittiTripletDataset(
            cfg.data, cfg.train_split, ext=cfg.image_ext, train=True, **common
        )
        val = None  # KITTI validation needs projected LiDAR: evaluate with `simdepth eval-depth`
    return train, val


class EpochSampler(torch.utils.data.Sampler):
    """The epoch's permutation (from seed and epoch), this rank's share, from ``skip`` on."""

    def __init__(
        self, n: int, seed: int, epoch: int, rank: int, world: int, per_rank: int, skip: int = 0
    ):
        perm = np.random.default_rng([seed, epoch, 99]).permutation(n)
        self.indices = perm[rank::world][:per_rank][skip:].tolist()

    def __iter__(self):
        return iter(self.indices)

    def __len__(self) -> int:
        return len(self.indices)


def learning_rate(cfg: TrainConfig, step: int, total_steps: int, elapsed_s: float = 0.0) -> float:
    """The paper's schedule: ``lr``, then ``lr / 10`` for the last quarter of the steps (or of
    the time budget, when one is set); with ``warmup_steps``, ramped up linearly first."""
    if cfg.time_budget_min > 0:
        late = elapsed_s >= cfg.lr_drop * cfg.time_budget_min * 60.0
    else:
        late = step >= round(cfg.lr_drop * total_steps)
    warm = min(1.0, (step + 1) / cfg.warmup_steps) if cfg.warmup_steps > 0 else 1.0
    return cfg.lr * (0.1 if late else 1.0) * warm


def distill_scale(cfg: TrainConfig, step: int) -> float:
    """The factor on lambda at ``step``: ``(step + 1) / distill_ramp_steps`` until it reaches 1
    (always 1 without a ramp)."""
    if cfg.distill_ramp_steps <= 0:
        return 1.0
    return min(1.0, (step + 1) / cfg.distill_ramp_steps)


def objective_config(cfg: TrainConfig):
    """The ``depth.objective.ObjectiveConfig`` that a run of ``cfg`` trains with."""
    from depth.objective import ObjectiveConfig

    return ObjectiveConfig(
        resize_crop=cfg.resize_crop,
        split_permute=cfg.split_permute,
        distill=cfg.distill,
        detach=cfg.detach,
        views_forward=cfg.views_forward,
        sp_smooth=cfg.sp_smooth,
        rc_distill=cfg.rc_distill,
        automask=cfg.automask,
        pyramid=cfg.pyramid,
        min_depth=cfg.min_depth,
        max_depth=cfg.max_depth,
    )


def step_generator(cfg: TrainConfig, step: int, rank: int) -> torch.Generator:
    """The augmentation / auto-mask random stream of one step."""
    g = torch.Generator()
    g.manual_seed(int(np.random.default_rng([cfg.seed, step, rank, 7]).integers(2**62)))
    return g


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


# ------------------------------------------------------------------------------------------
# The run


def resume_conflicts(old: dict, cfg: TrainConfig) -> dict[str, tuple]:
    """The fields of ``cfg`` that differ from a run's saved ``config.json`` (``old``) and would
    change its result, as ``{field: (saved, given)}``. Fields a run was made before had their
    defaults then; paths are compared resolved."""
    saved = {**asdict(TrainConfig()), **old}
    diff = {}
    for key, given in asdict(cfg).items():
        if key in RESUME_MAY_CHANGE:
            continue
        was = saved.get(key)
        if key in _PATH_FIELDS and was and given:
            same = Path(was).resolve() == Path(given).resolve()
        else:
            same = was == given
        if not same:
            diff[key] = (was, given)
    return diff


def start_weights(cfg: TrainConfig) -> tuple[str, bool] | None:
    """The checkpoint a run's DepthNet starts from and whether it gives the encoder alone
    (``--init-encoder``), or None (random or ImageNet weights)."""
    if cfg.init_depth or cfg.init_encoder:
        return cfg.init_depth or cfg.init_encoder, bool(cfg.init_encoder)
    return None


def _check_start(ck, want, encoder_only: bool) -> None:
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
    _check_start(ck, depth_net.config, encoder_only)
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


def check_run_folder(cfg: TrainConfig, resume: bool, or_start: bool = False) -> bool:
    """Refuse, before anything is written, a start or resume the folder cannot honour; returns
    whether the run resumes.

    ``or_start`` (``--resume-or-start``): resume when the folder holds a ``last.pth``, and
    otherwise start from step 0 — in a missing or empty folder, or in a train-depth run
    stopped before its first checkpoint (its log and TensorBoard files, the only other files
    such a run writes, are replaced)."""
    out = Path(cfg.out)
    config = out / "config.json"
    if or_start:
        if not out.exists() or all(p.name == ".lock" for p in out.iterdir()):
            return False
        resume = True
    if not resume:
        if out.exists() and any(out.iterdir()):
            raise FileExistsError(
                f"run folder {out} is not empty: pass --resume to continue it "
                "or choose another --out"
            )
        return
    if not config.is_file():
        raise FileNotFoundError(
            f"--resume: {out} is not a train-depth run (no config.json); drop --resume to "
            "start a new run in an empty folder"
        )
    try:
        old = json.loads(config.read_text())
    except ValueError as err:
        raise ValueError(f"--resume: {config} is not valid JSON ({err})") from None
    if not isinstance(old, dict) or not {"preset", "backbone", "mode"} <= old.keys():
        raise ValueError(
            f"--resume: {out} is not a train-depth run ({config} is another command's); "
            "choose the run's own folder"
        )
    if not (out / "last.pth").is_file():
        if or_start:
            _clear_unstarted_run(out)
            return False
        raise FileNotFoundError(
            f"--resume: {out} has no last.pth (it was stopped before its first checkpoint); "
            f"nothing to resume: start it again with --resume-or-start, or without --resume "
            "in another --out"
        )
    diff = resume_conflicts(old, cfg)
    if diff:
        raise ValueError(
            f"--resume with options that change the run in {out}: "
            + ", ".join(f"--{k.replace('_', '-')} {a!r} -> {b!r}" for k, (a, b) in diff.items())
            + "; resume with the run's own options (config.json) or start a new run "
            f"(options a resume may change: {', '.join(RESUME_MAY_CHANGE)})"
        )
    return True


def _clear_unstarted_run(out: Path) -> None:
    """Remove what a train-depth run stopped before its first checkpoint wrote (config.json,
    log.jsonl, TensorBoard events, temporaries), so that it starts again from step 0; refuse,
    deleting nothing, if anything else is in the folder. Call it holding the folder's lock."""
    tb = out / "tb"
    ours = [out / "config.json", out / "log.jsonl", *out.glob(".*.tmp")]
    ours += list(tb.glob("events.out.tfevents.*"))
    others = [p for p in out.iterdir() if p not in ours and p.name not in (".lock", "tb")]
    if tb.is_dir():
        others += [p for p in tb.iterdir() if p not in ours]
    if others:
        names = ", ".join(sorted(str(p.relative_to(out)) for p in others)[:5])
        raise FileExistsError(
            f"--resume-or-start: {out} has no last.pth but holds files a train-depth run does "
            f"not write before its first checkpoint ({names}); choose another --out"
        )
    for p in ours:
        p.unlink(missing_ok=True)


def _log_entries(lines: list[str]) -> list[tuple[str, dict]]:
    """``(line, row)`` for each validation line of a ``log.jsonl``'s ``lines``; lines a kill cut
    short (or that are not a JSON object) are left out."""
    entries = []
    for line in lines:
        try:
            row = json.loads(line)
        except ValueError:
            continue
        if isinstance(row, dict):
            entries.append((line, row))
    return entries


def validation_log(run: Path | str) -> list[dict]:
    """The validations of a training run (``RUN/log.jsonl``), oldest first; [] without one."""
    path = Path(run) / "log.jsonl"
    lines = path.read_text().splitlines() if path.is_file() else []
    return [row for _, row in _log_entries(lines)]


def truncate_log(path: Path, step: int) -> list[dict]:
    """Drop the validation lines of ``log.jsonl`` after ``step`` (a kill after a validation
    but before the next checkpoint would otherwise give them twice once the run resumes) and
    lines a kill cut short; returns the rows kept."""
    from simdepth.io import atomic_write_text

    if not path.is_file():
        return []
    lines = path.read_text().splitlines()
    keep = [(line, row) for line, row in _log_entries(lines) if int(row.get("step", 0)) <= step]
    if [line for line, _ in keep] != lines:
        atomic_write_text(path, "".join(f"{line}\n" for line, _ in keep))
    return [row for _, row in keep]


def train(cfg: TrainConfig, resume: bool = False, or_start: bool = False) -> dict:
    """Run (or resume) training; returns the last validation numbers. ``or_start``: resume
    if the run folder has a checkpoint, else start (:func:`check_run_folder`).

    The run folder is locked (``.lock``) while it runs; SIGINT / SIGTERM save ``last.pth``
    and raise ``simdepth.errors.Interrupted``."""
    from simdepth.io import RunLock

    out = Path(cfg.out)
    rank = int(os.environ.get("RANK", "0"))
    if rank != 0:
        return _train(cfg, resume or (or_start and (out / "last.pth").is_file()))
    made = not out.exists()
    lock = RunLock(out, "train-depth")
    early = or_start and not made  # clearing an unstarted run deletes: only under the lock
    try:
        if early:
            lock.acquire()
        resume = check_run_folder(cfg, resume, or_start)  # a refusal writes nothing
        start = start_weights(cfg)
        if start and not resume:  # a file that does not fit is refused before any data
            from depth.checkpoint import load_checkpoint
            from depth.networks.depth_net import depth_net_config

            want = depth_net_config(cfg.backbone, cfg.decoder, cfg.full_scale)
            _check_start(load_checkpoint(start[0]), want, start[1])
        if not early:
            lock.acquire()
        return _train(cfg, resume)
    finally:
        lock.release()
        if made and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # refused after the lock: leave no empty folder of ours behind


def _train(cfg: TrainConfig, resume: bool) -> dict:
    return Trainer(cfg, resume).run()


class Trainer:
    """One training run: the processes and seeding, the data, the networks and optimiser
    (resumed from ``last.pth`` with ``resume``), then :meth:`run`'s epochs of steps with their
    checkpoints, validations and best-model selection. Built in that order, the random
    numbers each part draws are those of the run it resumes."""

    def __init__(self, cfg: TrainConfig, resume: bool) -> None:
        self.cfg, self.resume = cfg, resume
        self._processes()
        self._data()
        self._networks()
        self.step, self.best, self.last_val, self.trained_s = 0, math.inf, None, 0.0
        self.select = selection_key(cfg)
        if resume and self.last_path.exists():
            self._resume()
        self._parallel()
        self._logging()

    # -- setup

    def _processes(self) -> None:
        cfg = self.cfg
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        if self.world > 1 and not dist.is_initialized():
            dist.init_process_group("nccl" if cfg.device == "cuda" else "gloo")
        local = int(os.environ.get("LOCAL_RANK", 0))
        self.device = torch.device(f"cuda:{local}" if cfg.device == "cuda" else "cpu")
        if cfg.threads:
            torch.set_num_threads(cfg.threads)
        torch.manual_seed(cfg.seed)
        self.out = Path(cfg.out)
        self.last_path = self.out / "last.pth"
        if self.rank == 0 and self.resume:  # the folder is ours (locked): a kill's leftovers
            from simdepth.io import remove_stale_temporaries

            remove_stale_temporaries(self.out, _RUN_FILES)

    def _data(self) -> None:
        from depth.data import steps_per_epoch
        from simdepth.io import atomic_write_json

        cfg, world = self.cfg, self.world
        self.train_ds, self.val_ds = build_datasets(cfg)
        # The loader drops the last partial batch: a split smaller than one step's batches
        # would train nothing (steps_per_epoch still says 1). Refused before the folder is.
        if len(self.train_ds) < cfg.batch_size * world:
            procs = f" x {world} processes = {cfg.batch_size * world}" if world > 1 else ""
            raise ValueError(
                f"--batch-size {cfg.batch_size}{procs} is larger than the training split "
                f"({len(self.train_ds)} samples in {cfg.train_split!r}): not even one step per "
                f"epoch; use --batch-size {max(1, len(self.train_ds) // world)} or less, or a "
                "larger split" + (" or fewer processes" if world > 1 else "")
            )
        if self.rank == 0:
            self.out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(self.out / "config.json", asdict(cfg))
        self.scene = getattr(getattr(self.train_ds, "ds", None), "scene", "street")
        if cfg.preload:
            self.train_ds.preload(progress=cfg.progress and self.rank == 0)
        self.per_epoch = steps_per_epoch(len(self.train_ds), cfg.batch_size, world)
        self.total = cfg.max_steps or self.per_epoch * cfg.epochs
        self.epochs = math.ceil(self.total / self.per_epoch)

    def _networks(self) -> None:
        from depth.networks import PoseNet, build_depth_net

        cfg, device = self.cfg, self.device
        depth_net = build_depth_net(
            cfg.backbone, cfg.decoder, cfg.full_scale, cfg.pretrained or None
        ).to(device)
        # S trains on stereo pairs alone, whose pose is known: no PoseNet.
        pose_net = None if cfg.mode == "S" else PoseNet(cfg.pose_pretrained or None).to(device)
        start = start_weights(cfg)
        if start and not (self.resume and self.last_path.exists()):
            init_from_checkpoint(
                depth_net, pose_net, start[0], self.rank == 0, encoder_only=start[1]
            )
        depth_net.float32_decoder = cfg.precision == "bf16-encoder"
        if cfg.channels_last:
            depth_net = depth_net.to(memory_format=torch.channels_last)
            if pose_net is not None:
                pose_net = pose_net.to(memory_format=torch.channels_last)
        self.params = list(depth_net.parameters())
        if pose_net is not None:
            self.params += list(pose_net.parameters())
        self.depth_net, self.pose_net = depth_net, pose_net
        # The fused kernel does AdamW's update in one pass over each parameter (same update).
        self.optimizer = torch.optim.AdamW(
            self.params, lr=cfg.lr, weight_decay=cfg.weight_decay, fused=True
        )

    def _resume(self) -> None:
        from depth.checkpoint import load_checkpoint, load_released

        ck = load_checkpoint(self.last_path)
        if "optimizer" not in ck.extra:
            raise ValueError(
                f"{self.last_path} holds networks only (an inference file, such as best.pth), "
                "not the optimizer state --resume needs; resume from a run's own last.pth"
            )
        nets = [(self.depth_net.encoder, "encoder"), (self.depth_net.decoder, "depth")]
        if self.pose_net is not None:
            nets += [(self.pose_net.encoder, "pose_encoder"), (self.pose_net.decoder, "pose")]
        for module, key in nets:
            load_released(module, ck.states[key], key)
        self.optimizer.load_state_dict(ck.extra["optimizer"])
        self.step, self.best = int(ck.extra["step"]), float(ck.extra["best_abs_rel"])
        self.last_val = ck.extra.get("val") or None
        self.trained_s = float(ck.extra.get("train_seconds", 0.0))
        if self.rank == 0:
            print(f"resumed {self.last_path} at step {self.step}", file=sys.stderr)
            # Validations up to the checkpoint stay, later ones are run again; the best of
            # those kept counts (best.pth may have been written after the checkpoint).
            for row in truncate_log(self.out / "log.jsonl", self.step):
                self.best = min(self.best, float(row.get(self.select, math.inf)))
                if int(row.get("step", -1)) == self.step:
                    self.last_val = row

    def _parallel(self) -> None:
        from depth.objective import BDEdepthObjective

        cfg = self.cfg
        if self.world > 1:
            if cfg.sync_bn:
                convert = torch.nn.SyncBatchNorm.convert_sync_batchnorm
                self.depth_net = convert(self.depth_net)
                if self.pose_net is not None:
                    self.pose_net = convert(self.pose_net)
            ddp = torch.nn.parallel.DistributedDataParallel
            self.depth_net = ddp(self.depth_net)
            if self.pose_net is not None:
                self.pose_net = ddp(self.pose_net)
        self.objective = BDEdepthObjective(self.depth_net, self.pose_net, objective_config(cfg))
        self.autocast = torch.autocast(
            self.device.type, dtype=torch.bfloat16, enabled=cfg.precision != "fp32"
        )

    def _logging(self) -> None:
        from torch.utils.tensorboard import SummaryWriter
        from tqdm import tqdm

        cfg, rank = self.cfg, self.rank
        self.writer = (
            SummaryWriter(str(self.out / "tb"), purge_step=self.step) if rank == 0 else None
        )
        if self.writer is not None and self.step == 0:
            self.writer.add_text(
                "config", "\n".join(f"    {k}: {v}" for k, v in asdict(cfg).items())
            )
        # A time budget is what ends such a run: the bar then counts its seconds (with a true
        # ETA) and shows the step beside, instead of a step total that is only an upper bound.
        self.timed = cfg.time_budget_min > 0
        self.bar = tqdm(
            total=round(cfg.time_budget_min * 60) if self.timed else self.total,
            initial=round(self.trained_s) if self.timed else self.step,
            unit="s" if self.timed else "step",
            desc="train-depth (time budget)" if self.timed else "train-depth",
            dynamic_ncols=True,
            disable=not cfg.progress or rank != 0,
            bar_format=(
                "{l_bar}{bar}| {n:.0f}/{total_fmt} s [{elapsed}<{remaining}{postfix}]"
                if self.timed
                else None
            ),
        )
        self.t_data = self.t_step = 0.0
        self.out_of_time = False
        self.losses: list[float] = []
        self.dead_steps = 0  # consecutive steps with a saturated (collapsed) disparity

    # -- checkpoints and validation

    def elapsed(self) -> float:
        """Training seconds, those of the run it resumes included."""
        return time.perf_counter() - self.t_start

    def checkpoint(self, epoch: int) -> None:
        if self.rank == 0:
            save_run_checkpoint(
                self.last_path, self.cfg, self.depth_net, self.pose_net, self.optimizer,
                self.step, epoch, self.best, self.last_val, train_seconds=self.elapsed(),
            )  # fmt: skip

    def validate(self, epoch: int) -> None:
        """Validation against the exact depth, its log line, and the best checkpoint."""
        net = self.depth_net.module if hasattr(self.depth_net, "module") else self.depth_net
        val = validate(self.cfg, net, self.val_ds, self.device, self.scene)
        self.last_val = val | {"step": self.step, "epoch": epoch}
        self.last_val["train_seconds"] = round(self.elapsed(), 1)
        if self.writer is not None:
            for k in ("abs_rel", "rmse", "delta1", "abs_rel_median", "scale", "spread"):
                self.writer.add_scalar(f"val/{k}", self.last_val[k], self.step)
        with open(self.out / "log.jsonl", "a") as f:
            f.write(json.dumps(self.last_val) + "\n")
        if self.last_val[self.select] < self.best:
            self.best = self.last_val[self.select]
            save_run_checkpoint(
                self.out / "best.pth", self.cfg, self.depth_net, self.pose_net, self.optimizer,
                self.step, epoch, self.best, self.last_val, resume_state=False,
            )  # fmt: skip

    def validates_at(self, n: int) -> bool:
        """Whether the run validates after step ``n`` (an epoch's end, or --val-every)."""
        return n % self.per_epoch == 0 or (self.cfg.val_every > 0 and n % self.cfg.val_every == 0)

    def validated_at(self, n: int) -> bool:
        return (self.last_val or {}).get("step") == n

    # -- the loop

    def run(self) -> dict:
        from simdepth.io import StopSignals

        self.t_start = time.perf_counter() - self.trained_s  # a resumed run's time counts
        step, per_epoch = self.step, self.per_epoch
        # A kill (or a stop) between a checkpoint and the validation of its step: now.
        if self.val_ds is not None and self.rank == 0 and step > 0 and self.validates_at(step):
            if not self.validated_at(step):
                self.validate((step - 1) // per_epoch)
        self.depth_net.train()
        if self.pose_net is not None:
            self.pose_net.train()
        with StopSignals() as stop:  # Ctrl-C / SIGTERM: save at the end of the step
            for epoch in range(self.step // per_epoch, self.epochs):
                self._epoch(epoch, stop)
                # -- end of epoch: validation against the exact depth, best checkpoint
                ended = self.step >= self.total or self.out_of_time
                if (
                    self.val_ds is not None
                    and self.rank == 0
                    and (self.step % per_epoch == 0 or ended)
                    and not self.validated_at(self.step)
                ):
                    self.validate(epoch)
                if ended:
                    break
        return self._finish()

    def _loader(self, epoch: int):
        from depth.data import collate
        from simdepth.io import StopSignals

        cfg = self.cfg
        self.train_ds.set_epoch(epoch)
        skip = self.step - epoch * self.per_epoch
        sampler = EpochSampler(
            len(self.train_ds), cfg.seed, epoch, self.rank, self.world,
            self.per_epoch * cfg.batch_size, skip * cfg.batch_size,
        )  # fmt: skip
        return torch.utils.data.DataLoader(
            self.train_ds,
            batch_size=cfg.batch_size,
            sampler=sampler,
            num_workers=cfg.workers,
            collate_fn=collate,
            drop_last=True,
            persistent_workers=False,
            worker_init_fn=StopSignals.ignore_in_worker,
        )

    def _epoch(self, epoch: int, stop) -> None:
        """The steps of one epoch (from where a resumed run stopped), until its end, the step
        total or the time budget."""
        from simdepth.errors import Interrupted

        cfg = self.cfg
        t0 = time.perf_counter()
        for batch in self._loader(epoch):
            if self.step >= self.total:
                break
            if cfg.time_budget_min > 0 and self.elapsed() >= cfg.time_budget_min * 60.0:
                self.out_of_time = True
                break
            t1 = time.perf_counter()
            loss, terms, lr, grad_norm = self._step(batch)
            t2 = time.perf_counter()
            self.t_data, self.t_step = self.t_data + (t1 - t0), self.t_step + (t2 - t1)
            self._report(loss, terms, lr, grad_norm, t2 - t0)
            step = self.step
            if step % cfg.checkpoint_every == 0 or stop.signum is not None:
                self.checkpoint(epoch)
            # --val-every within the epoch (its end validates after the loop); a stop leaves
            # it to the resume, which runs it first.
            mid_epoch = step % self.per_epoch != 0 and step < self.total
            if self.val_ds is not None and self.rank == 0 and stop.signum is None:
                if mid_epoch and self.validates_at(step):
                    self.validate(epoch)
            if stop.signum is not None:
                name = signal.Signals(stop.signum).name
                raise Interrupted(
                    f"stopped by {name} after step {step}: saved {self.last_path}; run the same "
                    "command with --resume to continue",
                    stop.signum,
                )
            t0 = time.perf_counter()

    def _step(self, batch: dict):
        """One optimisation step on ``batch``: ``(loss, terms, lr, grad_norm)``."""
        cfg, step = self.cfg, self.step
        batch = {
            k: ({f: v.to(self.device) for f, v in b.items()} if isinstance(b, dict)
                else b.to(self.device))
            for k, b in batch.items()
        }  # fmt: skip
        lr = learning_rate(cfg, step, self.total, self.elapsed())
        for g in self.optimizer.param_groups:
            g["lr"] = lr
        with self.autocast:
            terms = self.objective(
                batch, step_generator(cfg, step, self.rank), distill_scale(cfg, step)
            )
        loss = terms["loss"]
        if not torch.isfinite(loss):
            if self.rank == 0:
                print(
                    f"\nloss is {loss.item()} at step {step}: stopping; the last good checkpoint "
                    f"{self.last_path} is kept (resume with a lower --lr or fp32)",
                    file=sys.stderr,
                )
            raise FloatingPointError(f"non-finite loss at step {step}")
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        # The norm is only worked out when it is clipped or logged (pre-clip in both).
        grad_norm = None
        if cfg.clip_grad > 0:
            grad_norm = torch.nn.utils.clip_grad_norm_(self.params, cfg.clip_grad)
        elif self._logging_now():
            grad_norm = torch.nn.utils.get_total_norm(
                [p.grad for p in self.params if p.grad is not None]
            )
        self.optimizer.step()
        self.step += 1
        self._check_collapse(terms["disp"])
        self.losses.append(float(loss.detach()))
        return loss, terms, lr, grad_norm

    def _logging_now(self, after: int = 0) -> bool:
        """Whether step ``self.step + 1 - after`` is one the log records."""
        return self.writer is not None and (self.step + 1 - after) % self.cfg.log_every == 0

    def _check_collapse(self, disp: torch.Tensor) -> None:
        """A disparity saturated at 0 or 1 everywhere (depth = max or min depth) has no
        gradient left: such a run never recovers, so it is stopped instead of burning the
        budget."""
        end = saturated_end(disp)
        self.dead_steps = self.dead_steps + 1 if end else 0
        if self.dead_steps < COLLAPSE_STEPS:
            return
        value = 0 if end == "max-depth" else 1
        since = self.step - self.dead_steps + 1
        if self.rank == 0:
            print(
                f"\ntraining collapsed: the disparity has been saturated at {value} (depth = "
                f"--{end} everywhere) for {self.dead_steps} steps, since step {since}; it "
                "cannot recover. Start again with another --seed, a lower --lr, --clip-grad 1, "
                "or --pretrained ImageNet weights.",
                file=sys.stderr,
            )
        raise TrainingCollapsed(
            f"disparity saturated at {value} (depth = --{end}) since step {since}"
        )

    def _report(self, loss, terms: dict, lr: float, grad_norm, seconds: float) -> None:
        """The progress bar after a step, and the TensorBoard log on logging steps."""
        cfg, step, writer = self.cfg, self.step, self.writer
        if self.timed:
            self.bar.n = min(self.elapsed(), self.bar.total)
        else:
            self.bar.update(1)
        self.bar.set_postfix(
            step=step,
            loss=f"{loss.item():.4f}",
            samples_s=f"{cfg.batch_size * self.world / max(seconds, 1e-9):.1f}",
        )
        if not self._logging_now(after=1):
            return
        for k, v in terms.items():
            if v.dim() == 0:
                writer.add_scalar(f"loss/{k}", float(v.detach()), step)
        writer.add_scalar("lr", lr, step)
        writer.add_scalar("grad_norm", float(grad_norm), step)
        writer.add_scalar("train/spread", batch_spread(terms["disp"], cfg), step)
        fraction = self.t_data / max(self.t_data + self.t_step, 1e-9)
        writer.add_scalar("time/data_fraction", fraction, step)
        writer.add_image("disp", (terms["disp"][0] / terms["disp"][0].max()).cpu(), step)

    def _finish(self) -> dict:
        self.checkpoint(self.epochs - 1)
        self.bar.close()
        warning = scale_warning(self.cfg, self.last_val) if self.rank == 0 else None
        if warning:
            print(f"warning: {warning}", file=sys.stderr)
        if self.writer is not None:
            self.writer.close()
        if self.world > 1:
            dist.barrier()
        return {
            "step": self.step,
            "val": self.last_val,
            "best_abs_rel": self.best,
            "best_by": self.select,
            "losses": self.losses,
            "train_seconds": self.elapsed(),
            "data_fraction": self.t_data / max(self.t_data + self.t_step, 1e-9),
        }


# ------------------------------------------------------------------------------------------
# CLI


@dataclass
class TrainResume:
    """Whether ``simdepth train-depth`` starts a run or continues one."""

    resume: bool = False
    """continue the run in --out from last.pth"""
    resume_or_start: bool = False
    """continue the run in --out if it has a last.pth, else start it (also a run stopped before
    its first checkpoint)"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, TrainConfig)
    add_dataclass_arguments(p, TrainResume)


def config_from_args(args) -> TrainConfig:
    from simdepth.options import dataclass_from_args

    return dataclass_from_args(TrainConfig, args)


def run(args) -> int:
    from simdepth.errors import UserError

    if not args.data:
        raise UserError("--data is required (a `simdepth generate` folder or KITTI raw root)")
    try:
        cfg = config_from_args(args)
        result = train(cfg, resume=args.resume, or_start=args.resume_or_start)
    except ValueError as err:  # bad options or data files
        raise UserError(str(err)) from None
    except FloatingPointError as err:  # a loss that went non-finite
        raise UserError(str(err)) from None
    if int(os.environ.get("RANK", "0")) == 0:
        result.pop("losses")
        print(json.dumps(result))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m depth.train`` / ``torchrun -m depth.train``: the same as
    ``simdepth train-depth`` (and ``torchrun -m simdepth train-depth``)."""
    from simdepth.cli import main as simdepth_main

    return simdepth_main(["train-depth", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
