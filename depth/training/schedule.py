"""What each step of a run is fed, and with which settings: the datasets, the epoch's order
of samples, the learning rate, the distillation ramp and the step's random stream. Each is a
pure function of the config and (seed, epoch, step), so that a resumed run continues exactly."""

from __future__ import annotations

import numpy as np
import torch

from depth.training.config import MODES, TrainConfig


def build_datasets(cfg: TrainConfig):
    from depth.data import KittiTripletDataset, SimTripletDataset
    from depth.stereo import StereoConfig

    frame_ids = MODES[cfg.mode]
    common = dict(height=cfg.height, width=cfg.width, frame_ids=frame_ids, seed=cfg.seed)
    hints = StereoConfig(num_disparities=cfg.hint_disparities) if cfg.depth_hints else None
    if cfg.dataset == "sim":
        train = SimTripletDataset(cfg.data, cfg.train_split, train=True, hints=hints, **common)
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
            cfg.data, cfg.train_split, ext=cfg.image_ext, train=True, hints=hints, **common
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


def step_generator(cfg: TrainConfig, step: int, rank: int) -> torch.Generator:
    """The augmentation / auto-mask random stream of one step."""
    g = torch.Generator()
    g.manual_seed(int(np.random.default_rng([cfg.seed, step, rank, 7]).integers(2**62)))
    return g
