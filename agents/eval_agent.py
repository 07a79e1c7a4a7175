"""``simdepth eval-agent``: score a trained agent on fixed episodes.

    simdepth eval-agent --agent runs/agents/Indoor__true-depth__0__1700000000 --episodes 20

Rebuilds the agent's environment and observation kind from the run's ``config.json``, drives
the deterministic policy through episodes ``seed .. seed + N - 1`` (``agents.evaluation``:
the same episodes the baseline meets) and writes ``results.json``, ``results.md`` and
``episodes.mp4`` (RGB | the depth it sees | true depth, beside the top-down map) into
``--out`` (default ``RUN/eval_seed{S}``).
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from agents.baseline import EvalConfig
from agents.observations import ObsConfig
from simdepth.errors import UserError
from simdepth.io import check_writable

MODEL_FILES = {"final": "model.zip", "best": "best_model.zip", "last": "last.zip"}


@dataclass
class EvalAgentOptions:
    """Which agent ``simdepth eval-agent`` scores."""

    agent: str = field(metadata={"metavar": "RUN"})
    """a train-agent run folder"""
    which: str = field(default="final", metadata={"choices": sorted(MODEL_FILES)})
    """which saved agent"""
    shield_steer: bool | None = None
    """with a --shield run: steer refused forward commands round the obstacle, or not (--no-shield-steer); default: as the run trained (runs from before the option turned on the spot)"""
    obs: str | None = None
    """score it on another depth observation than it trained on (zero-shot), e.g. pred-depth for an agent trained on true-depth; default: as trained"""
    depth_checkpoint: str | None = None
    """with --obs pred-depth or fused-depth: the depth model (a file or a shipped model's name)"""


class SB3Policy:
    """A stable-baselines3 model as an episode policy: its observation keys only,
    deterministic actions."""

    def __init__(self, model, keys: tuple[str, ...]) -> None:
        self.model, self.keys = model, keys

    def reset(self, env) -> None:
        """A PPO policy keeps no state between episodes."""

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        action, _ = self.model.predict({k: obs[k] for k in self.keys}, deterministic=True)
        return action


def load_agent(run: str | Path, which: str = "final"):
    """``(model, obs_config)`` of a ``train-agent`` run folder: the network its config.json
    describes, with the tensors of its agent file (nothing in the file is unpickled:
    :mod:`agents.agent_io`)."""
    from agents.agent_config import AgentConfig
    from agents.agent_io import load_into, new_model, policy_spaces_env

    run = Path(run)
    config = run / "config.json"
    if not config.is_file():
        raise UserError(f"--agent {run}: no config.json (not a train-agent run folder?)")
    path = run / MODEL_FILES[which]
    if not path.is_file():
        raise UserError(f"--agent {run}: no {path.name} (has the run finished?)")
    try:
        saved = json.loads(config.read_text())
        # Runs trained before --shield-steer existed had the shield that turns on the spot.
        saved["obs"].setdefault("shield_steer", False)
        obs, agent = ObsConfig(**saved["obs"]), AgentConfig(**saved["agent"])
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as err:
        raise UserError(f"--agent {run}: config.json is not a train-agent config ({err})") from None
    return load_into(new_model(agent, policy_spaces_env(obs)), path), obs


def evaluate_agent(
    run: str | Path,
    cfg: EvalConfig,
    which: str = "final",
    shield_steer: bool | None = None,
    on: dict | None = None,
) -> dict:
    """Score the agent of ``run`` on ``cfg``'s episodes; writes the results to ``cfg.out``
    (default ``RUN/eval_seed{seed}``). ``shield_steer`` overrides the run's (None: as
    trained); ``on`` changes its observation (``{"obs": "pred-depth", "depth_checkpoint":
    "indoor"}``: zero-shot on another depth of the same image shape)."""
    import torch

    from agents.evaluation import run_episodes, write_results

    torch.set_num_threads(1)  # rendering and torch threads fight otherwise
    model, obs = load_agent(run, which)
    if shield_steer is not None:
        obs = replace(obs, shield_steer=shield_steer)
    if on:
        obs = zero_shot(obs, on)
    out = Path(cfg.out) if cfg.out else Path(run) / f"eval_seed{cfg.seed}"
    try:  # before the episodes: their results must have somewhere to go
        check_writable(out)
    except OSError as err:
        raise UserError(str(err)) from None
    result = run_episodes(
        obs,
        SB3Policy(model, obs.policy_keys),
        cfg.episodes,
        cfg.seed,
        scene_seeds=cfg.eval_scene_seeds,
        out=out,
        video_episodes=cfg.video_episodes,
        progress=cfg.progress,
    )
    about = {
        "policy": f"PPO {run} ({MODEL_FILES[which]}, {model.num_timesteps} steps)",
        "obs": asdict(obs),
        "eval": {**asdict(cfg), "out": str(out)},
    }
    write_results(out, f"PPO on {obs.obs}", result, about)
    result["out"] = str(out)
    return result


def zero_shot(trained: ObsConfig, on: dict) -> ObsConfig:
    """``trained`` with the observation ``on`` asks for, refused where the policy could not
    read it (an image of another kind)."""
    obs = replace(trained, **{k: v for k, v in on.items() if v is not None})
    if obs.image_key != trained.image_key:
        raise UserError(
            f"the agent trained on {trained.obs} (its image: {trained.image_key}); --obs "
            f"{obs.obs} gives a {obs.image_key} image it cannot read: choose a depth kind"
        )
    return obs


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, EvalAgentOptions)
    add_dataclass_arguments(p, EvalConfig)


def run(args: argparse.Namespace) -> int:
    from simdepth.options import dataclass_from_args

    cfg = dataclass_from_args(EvalConfig, args)
    if cfg.episodes < 1:
        raise UserError("--episodes must be at least 1")
    on = {"obs": args.obs, "depth_checkpoint": args.depth_checkpoint}
    if args.depth_checkpoint and not args.obs:
        raise UserError("--depth-checkpoint goes with --obs pred-depth or fused-depth")
    result = evaluate_agent(args.agent, cfg, args.which, args.shield_steer, on)
    print(json.dumps(result["summary"]))
    print(f"results written to {Path(result['out']) / 'results.md'}", file=sys.stderr)
    return 0
