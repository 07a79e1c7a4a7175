"""``simdepth train-depth``: BDEdepth self-supervised training, M (monocular) or MS (+ stereo).

A run (``depth.training.trainer``) reads top to bottom: the config, seeding, data, networks,
then the loop. Everything random is a pure function of (seed, epoch, step), so ``--resume``
after a kill continues exactly.

    simdepth train-depth --data data/street --out runs/street_bdedepth --epochs 20
    torchrun --nproc_per_node 2 -m simdepth train-depth --data data/street --out runs/ddp

The run folder holds ``config.json``, TensorBoard logs (``tb/``), ``last.pth`` (every
``--checkpoint-every`` steps and at the end; what resume needs), ``best.pth`` (lowest
validation AbsRel, metric or median-scaled as ``--select-by`` says; the networks only, for
inference) and
``log.jsonl`` (one line per validation).

This module is the command: :func:`train` and the CLI. The run's parts live in
``depth.training`` (config, schedule, run folder, checkpoints, validation, health, the
``Trainer``); every public name of theirs is importable from here too.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from depth.training.checkpoints import (
    check_start,
    init_from_checkpoint,
    save_run_checkpoint,
    start_weights,
)
from depth.training.config import (
    MODES,
    PRECISIONS,
    PRESETS,
    SELECT_BY,
    TrainConfig,
    objective_config,
)
from depth.training.health import (
    COLLAPSE_STEPS,
    SATURATED_DISP,
    CollapseWatch,
    TrainingCollapsed,
    saturated_end,
)
from depth.training.run_folder import (
    RESUME_MAY_CHANGE,
    check_run_folder,
    resume_conflicts,
    truncate_log,
    validation_log,
)
from depth.training.schedule import (
    EpochSampler,
    build_datasets,
    distill_scale,
    learning_rate,
    step_generator,
)
from depth.training.trainer import Trainer
from depth.training.validation import (
    FLAT_SPREAD,
    SCALE_WARNING,
    batch_spread,
    scale_warning,
    selection_key,
    validate,
)

__all__ = [
    "COLLAPSE_STEPS",
    "FLAT_SPREAD",
    "MODES",
    "PRECISIONS",
    "PRESETS",
    "RESUME_MAY_CHANGE",
    "SATURATED_DISP",
    "SCALE_WARNING",
    "SELECT_BY",
    "CollapseWatch",
    "EpochSampler",
    "TrainConfig",
    "TrainResume",
    "Trainer",
    "TrainingCollapsed",
    "add_arguments",
    "batch_spread",
    "build_datasets",
    "check_run_folder",
    "config_from_args",
    "distill_scale",
    "init_from_checkpoint",
    "learning_rate",
    "main",
    "objective_config",
    "resume_conflicts",
    "run",
    "saturated_end",
    "save_run_checkpoint",
    "scale_warning",
    "selection_key",
    "start_weights",
    "step_generator",
    "train",
    "truncate_log",
    "validate",
    "validation_log",
]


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
            check_start(load_checkpoint(start[0]), want, start[1])
        if not early:
            lock.acquire()
        return _train(cfg, resume)
    finally:
        lock.release()
        if made and out.is_dir() and not any(out.iterdir()):
            out.rmdir()  # refused after the lock: leave no empty folder of ours behind


def _train(cfg: TrainConfig, resume: bool) -> dict:
    return Trainer(cfg, resume).run()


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
