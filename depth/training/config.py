"""The configuration of a depth training run: ``TrainConfig`` (every knob; the CLI is built
from its fields), the choices its fields take, and the objective's share of it."""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

PRESETS = ("bdedepth", "monodepth2")
#: Training modes and the frames each target is warped from (Monodepth2's M, S and MS).
MODES = {"M": (0, -1, 1), "MS": (0, -1, 1, "s"), "S": (0, "s")}
PRECISIONS = ("auto", "bf16", "bf16-encoder", "fp32")
SELECT_BY = ("auto", "metric", "median")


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
    depth_hints: bool = False
    """depth hints (a departure from the paper, Watson et al. 2019): semi-global matching on
    each target's stereo pair pulls the depth towards it where it reprojects better than the
    prediction (MS or S only; docs/training.md, "Depth hints")"""
    hint_weight: float = 1.0
    """weight of the depth-hint term"""
    hint_loss: str = "metric"
    """the hint term's distance: metric, log(1 + |D - H|) as Watson et al., or relative,
    |log D - log H|, which weighs a near obstacle's error as much as the far wall's"""
    hint_disparities: int = 128
    """disparities the hints' matcher searches (a multiple of 16): the nearest hint is
    ``fx * baseline / (hint_disparities - 1)``, 0.55 m on the street robot rig at 128"""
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
        if self.depth_hints and "s" not in MODES.get(self.mode, ()):
            problems.append(
                f"--depth-hints match each target against its stereo partner, which "
                f"--mode {self.mode} does not load: train --mode MS or S"
            )
        if self.hint_disparities < 16 or self.hint_disparities % 16:
            problems.append(
                f"--hint-disparities must be a positive multiple of 16, got {self.hint_disparities}"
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
            ("hint_weight", "0: the hint term is logged but not trained"),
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
        hints=cfg.depth_hints,
        hint_weight=cfg.hint_weight,
        hint_loss=cfg.hint_loss,
        min_depth=cfg.min_depth,
        max_depth=cfg.max_depth,
    )
