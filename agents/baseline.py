"""``simdepth baseline``: a non-learned controller that reads depth, evaluated on fixed episodes.

It measures what depth quality costs a navigator without any RL budget: the same controller,
the same episodes, on true, noisy or predicted depth (``--obs``).

    simdepth baseline --obs true-depth --episodes 20 --seed 1000 --out runs/baseline_true
    simdepth baseline --obs pred-depth --depth-checkpoint runs/indoor/best.pth --out runs/b_pred
    simdepth baseline --policy planner --obs true-depth --out runs/planner_true

``--policy gap`` (the default) is the reactive controller below; ``--policy planner`` the
mapping planner of ``agents/planner.py``.

The controller is :class:`agents.gap_follower.GapFollower`.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from agents.gap_follower import GapFollower, GapFollowerConfig  # noqa: F401  (re-exported)
from agents.observations import ObsConfig
from simdepth.errors import UserError

if TYPE_CHECKING:  # the depth model is loaded only for pred-depth and fused-depth
    from agents.depth_source import DepthSource


@dataclass
class EvalConfig:
    """Which fixed episodes an evaluation runs, and where it writes."""

    episodes: int = 20
    """number of fixed episodes"""
    seed: int = 1000
    """episode i is env.reset(seed=seed + i)"""
    eval_scene_seeds: str = "100-107"
    """scenes of the fixed episodes (disjoint from the training scenes 0-7 by default)"""
    out: str = ""
    """output folder (results.json, results.md, episodes.mp4)"""
    video_episodes: int = 2
    """episodes in the video (0: no video)"""
    progress: bool = True
    """progress bar"""


#: ``--policy`` names: the reactive gap follower, and the mapping planner (agents/planner.py).
POLICIES = {"gap": "gap-following baseline", "planner": "mapping planner"}


@dataclass
class BaselineOptions:
    """Which controller ``simdepth baseline`` runs."""

    policy: str = "gap"
    """the controller: gap (the gap-following baseline) or planner (the mapping planner)"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from agents.planner import PlannerConfig
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, BaselineOptions)
    add_dataclass_arguments(p, ObsConfig)
    add_dataclass_arguments(p, EvalConfig)
    add_dataclass_arguments(p, GapFollowerConfig)
    add_dataclass_arguments(p, PlannerConfig)


def evaluate_baseline(
    obs_cfg: ObsConfig,
    eval_cfg: EvalConfig,
    ctl: GapFollowerConfig,
    source: DepthSource | None = None,
    policy: str = "gap",
    planner=None,
) -> dict:
    """Run a baseline controller (``policy``: ``POLICIES``) on the fixed episodes; writes the
    results when ``eval_cfg.out``. ``planner``: the ``PlannerConfig`` of ``policy="planner"``."""
    from agents.evaluation import run_episodes, write_results
    from agents.planner import MappingPlanner, PlannerConfig

    if policy not in POLICIES:
        raise UserError(f"unknown --policy {policy!r}; the known ones: {', '.join(POLICIES)}")
    if obs_cfg.obs == "rgb":
        raise UserError(
            "the baseline reads depth: choose --obs true-depth, noisy-depth, pred-depth, "
            "stereo-depth or fused-depth"
        )
    out = Path(eval_cfg.out) if eval_cfg.out else None
    if obs_cfg.predicted and source is None:
        from agents.depth_source import load_depth_source

        source = load_depth_source(obs_cfg)  # once, so that a --calibrate runs once
    planner = planner or PlannerConfig()
    controller = GapFollower(ctl) if policy == "gap" else MappingPlanner(planner)
    result = run_episodes(
        obs_cfg,
        controller,
        eval_cfg.episodes,
        eval_cfg.seed,
        scene_seeds=eval_cfg.eval_scene_seeds,
        out=out,
        video_episodes=eval_cfg.video_episodes,
        progress=eval_cfg.progress,
        source=source,
    )
    if out is not None:
        about = {
            "policy": POLICIES[policy],
            "obs": asdict(obs_cfg),
            "eval": asdict(eval_cfg),
            "controller": asdict(ctl) if policy == "gap" else asdict(planner),
        }
        if source is not None:
            about["depth_scale"] = source.estimator.meta.depth_scale  # metres per network unit
            about["pred_scale"] = source.scale
        write_results(out, f"{POLICIES[policy].capitalize()} on {obs_cfg.obs}", result, about)
    return result


def run(args: argparse.Namespace) -> int:
    import torch

    from simdepth.options import dataclass_from_args

    torch.set_num_threads(1)  # rendering and torch threads fight otherwise (docs/environment.md)

    obs_cfg = dataclass_from_args(ObsConfig, args)
    eval_cfg = dataclass_from_args(EvalConfig, args)
    if eval_cfg.episodes < 1:
        raise UserError("--episodes must be at least 1")
    from agents.planner import PlannerConfig

    result = evaluate_baseline(
        obs_cfg,
        eval_cfg,
        dataclass_from_args(GapFollowerConfig, args),
        policy=args.policy,
        planner=dataclass_from_args(PlannerConfig, args),
    )
    print(json.dumps(result["summary"]))
    if eval_cfg.out:
        print(f"results written to {Path(eval_cfg.out) / 'results.md'}", file=sys.stderr)
    return 0
