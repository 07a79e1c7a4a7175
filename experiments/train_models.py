"""Train a depth model to ship with simdepth (issue 12): BDEdepth for one world, at the
environments' camera size, on generated data, scored on worlds no training split has seen.

    python -m experiments.train_models --world street --minutes 120          # this CPU
    python -m experiments.train_models --world indoor --device cuda --threads 0 \\
        --batch-size 12 --workers 8 --minutes 8                               # a GPU

What it does, each step skipped when its output is complete (so a killed run goes on where it
stopped, the training resuming with what is left of its minutes):

1. ``simdepth generate`` the training data, ``OUT/data/{world}`` (``--sequences`` worlds of
   ``--frames`` stereo frames at the camera size, run seed ``--data-seed``: scene seeds
   ``1000 * seed + k``, validation and test splits inside it);
2. ``simdepth generate`` an unseen test set, ``OUT/data/{world}_unseen`` (run seed
   ``--unseen-seed``, whose scene seeds no training split has);
3. ``simdepth train-depth`` (BDEdepth preset, ``--mode`` MS by default so that depth is
   metric, without Splitting-Permuting unless ``--split-permute``: from random weights the
   full method learned far less in the same steps, docs/models.md) for ``--minutes`` of wall
   clock, ``--train-extra`` adding options;
4. ``simdepth eval-depth`` of ``best.pth`` on the unseen test set (``sim`` protocol);
5. ``simdepth export-model --name {world}`` into ``--model-dir`` (default: the package's), and
   ``OUT/{world}_card.json``, the model card's numbers (data, seeds, commands, steps, wall time,
   machine, metrics with AbsRel per distance band and the depth-boundary errors).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path

from experiments.common import (
    REPO,
    SIMDEPTH,
    Job,
    eval_job,
    generate_if_missing,
    last_validation,
    load_metrics,
    run_jobs,
    trained_seconds,
)
from simdepth.options import parse_dataclasses

#: Per world: the scene and the environments' camera size (envs/pointnav.py: 320x96); the data
#: is rendered from the navigation robot's camera rig (``--camera robot``).
WORLDS = {"street": ("street", 96, 320), "indoor": ("indoor", 96, 320)}


def machine() -> str:
    import torch

    if torch.cuda.is_available():
        return f"{torch.cuda.get_device_name(0)} (CUDA), {os.cpu_count()} CPU cores"
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, no GPU"


@dataclass
class TrainModelOptions:
    """The world, its training and unseen test data, the training, and where the model goes."""

    world: str = field(metadata={"choices": sorted(WORLDS)})
    """the world the model is for"""
    out: Path = Path("runs/models")
    """data, runs, cards"""
    minutes: float = 120.0
    """training wall clock"""
    sequences: int = 32
    """generated training worlds"""
    frames: int = 100
    """frames per sequence"""
    data_seed: int = 10
    """run seed of the training data"""
    unseen_seed: int = 90
    """run seed of the unseen test"""
    unseen_sequences: int = 2
    """sequences of the unseen test"""
    mode: str = field(default="MS", metadata={"choices": ("M", "MS", "S")})
    """train-depth's supervision: M (monocular), MS or S (stereo)"""
    batch_size: int = 4
    """images per step"""
    device: str = "cpu"
    """cpu or cuda"""
    seed: int = 0
    """training seed"""
    threads: int = 1
    """torch threads (0: all)"""
    workers: int = 1
    """data-loader processes"""
    split_permute: bool = field(default=False, metadata={"action": "store_true"})
    """train with Splitting-Permuting too (the full BDEdepth objective)"""
    gen_workers: int = 2
    """rendering processes"""
    train_extra: str = ""
    """more train-depth options, one string (--train-extra='--lr 3e-4')"""
    model_dir: str | None = None
    """where to export (default: the package's)"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(p, TrainModelOptions, argv=argv)
    if args.minutes <= 0 or args.sequences < 3 or args.unseen_sequences < 1:
        p.error("--minutes must be positive, --sequences at least 3, --unseen-sequences >= 1")
    scene, h, w = WORLDS[args.world]
    data = args.out / "data" / args.world
    unseen = args.out / "data" / f"{args.world}_unseen"
    # The robot's camera rig (envs/scenes/config.py ROBOT_RIGS): the view the agents see.
    size = ["--height", str(h), "--width", str(w), "--stereo", "--camera", "robot",
            "--workers", str(args.gen_workers)]  # fmt: skip
    gen = ["--scene", scene, "--sequences", str(args.sequences), "--frames", str(args.frames),
           "--seed", str(args.data_seed), *size]  # fmt: skip
    gen_unseen = ["--scene", scene, "--sequences", str(args.unseen_sequences + 1),
                  "--val-sequences", "0", "--test-sequences", str(args.unseen_sequences),
                  "--frames", str(args.frames), "--seed", str(args.unseen_seed), *size]  # fmt: skip
    if args.unseen_seed == args.data_seed:
        p.error("--unseen-seed must differ from --data-seed (its worlds must be unseen)")
    generate_if_missing(data, gen)
    generate_if_missing(unseen, gen_unseen)

    run = args.out / args.world
    train = [*SIMDEPTH, "train-depth", "--data", str(data), "--out", str(run), "--preset",
             "bdedepth", "--mode", args.mode, "--height", str(h), "--width", str(w),
             "--batch-size", str(args.batch_size), "--max-steps", "10000000",
             "--time-budget-min", str(args.minutes), "--seed", str(args.seed),
             "--threads", str(args.threads), "--workers", str(args.workers),
             "--device", args.device, "--val-images", "80", "--checkpoint-every", "100",
             "--no-progress", *([] if args.split_permute else ["--no-split-permute"]),
             *args.train_extra.split()]  # fmt: skip
    if trained_seconds(run) < args.minutes * 60:
        if (run / "last.pth").exists():
            train.append("--resume")
        run_jobs([Job(f"train {args.world}", train, args.out / f"{args.world}.log", run=run)], 1)
    report = args.out / f"{args.world}_unseen_report"
    best = run / "best.pth"
    run_jobs([eval_job(f"eval {args.world}", run, unseen, "sim", report, args.device,
                       checkpoint="best.pth")], 1)  # fmt: skip
    export = [*SIMDEPTH, "export-model", "--checkpoint", str(best), "--name", args.world,
              "--description", f"BDEdepth {args.mode}, {w}x{h}, {args.world} worlds"]  # fmt: skip
    if args.model_dir:
        export += ["--model-dir", args.model_dir]
    subprocess.run(export, check=True, cwd=REPO)

    metrics = json.loads((report / "metrics.json").read_text())
    card = {
        "world": args.world,
        "data": {"generate": gen, "unseen_generate": gen_unseen},
        "train_command": " ".join(train[2:]),
        "steps": last_validation(run).get("step"),
        "train_minutes": trained_seconds(run) / 60,
        "machine": machine(),
        "metrics": load_metrics(report),
        "bands": [{k: b[k] for k in ("lo", "hi", "abs_rel", "n_pixels")} for b in metrics["bins"]],
        "val": last_validation(run),
    }
    (args.out / f"{args.world}_card.json").write_text(json.dumps(card, indent=1))
    print(json.dumps(card["metrics"], indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
