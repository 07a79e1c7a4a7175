"""The navigation stages of ``simdepth demo``: the mapping planner and the gap follower on
true, predicted and no depth, and a short PPO run on predicted depth, all on the same
episodes; the rows of the report's navigation table."""

from __future__ import annotations

import shutil
import time
from pathlib import Path

from agents.demo_run import SHIPPED, SIZE, DemoRun, stage

NAV_HEADER = [
    "policy",
    "episodes",
    "success rate",
    "collision-free success",
    "SPL",
    "collisions / episode",
    "path length [m]",
]


def nav_row(name: str, summary: dict) -> list[str]:
    s = summary
    return [
        name, str(s["episodes"]), f"{s['success_rate']:.2f}",
        f"{s['collision_free_success']:.2f}", f"{s['spl']:.3f}",
        f"{s['collisions']:.1f}", f"{s['path_length']:.2f}",
    ]  # fmt: skip


def navigate(run: DemoRun, ckpt: Path, shipped):
    """Stage 4: the mapping planner and the gap follower on true, shipped-predicted, the
    demo's own predicted and no depth, the same episodes."""
    import torch

    from agents.baseline import EvalConfig, GapFollowerConfig, evaluate_baseline
    from agents.observations import ObsConfig
    from agents.planner import NOT_EXACT, PlannerConfig, network_settings

    torch.set_num_threads(1)  # rendering and torch threads fight otherwise
    b = run.budget
    nav = dict(env_id="SimDepth/PointNav-Indoor-v0", height=SIZE[0], width=SIZE[1],
               max_episode_steps=b.max_episode_steps, depth_engine=run.cfg.engine)  # fmt: skip
    episodes = dict(episodes=b.episodes, seed=1000 + run.cfg.seed, eval_scene_seeds="100-107")
    # (folder and results key, table row, observation); the shipped model's row runs the
    # camera at the model's input size, the others at the demo's.
    nav_rows = [("true-depth", "true depth", ObsConfig(obs="true-depth", **nav))]
    if shipped is not None:
        size = dict(nav, height=shipped.input_size[0], width=shipped.input_size[1])
        nav_rows.append((
            "shipped-depth",
            f"shipped model `{SHIPPED}` ({size['width']}x{size['height']} camera)",
            ObsConfig(obs="pred-depth", depth_checkpoint=SHIPPED, **size),
        ))  # fmt: skip
    nav_rows += [
        ("pred-depth", f"the demo's {run.minutes:g}-minute model",
         ObsConfig(obs="pred-depth", depth_checkpoint=str(ckpt), **nav)),
        ("no-depth", "no depth (every pixel dropped)",
         ObsConfig(obs="noisy-depth", noise_missing=1.0, **nav)),
    ]  # fmt: skip
    rows = []
    for policy, name in (("planner", "mapping planner"), ("gap", "gap-following baseline")):
        for key, title, ocfg in nav_rows:
            t0 = stage(f"navigate: {name} on {title}")
            # The planner's error allowance for depth that is not exact, and for a network's
            # depth its edge filter (docs/agents.md).
            settings = {"true-depth": {}, "no-depth": NOT_EXACT}.get(
                key, network_settings(ocfg.env_id)
            )
            planner = PlannerConfig(**settings)
            tag = key if policy == "gap" else f"{policy}_{key}"
            video_here = key == "pred-depth" and policy == "gap"
            ecfg = EvalConfig(
                out=str(run.out / f"nav_baseline_{tag}"), video_episodes=2 if video_here else 0,
                **episodes,
            )  # fmt: skip
            res = evaluate_baseline(ocfg, ecfg, GapFollowerConfig(), policy=policy, planner=planner)
            run.results[f"baseline {tag}"] = res["summary"]
            rows.append(nav_row(f"{name}, {title}", res["summary"]))
            run.timings[f"baseline {tag}"] = time.perf_counter() - t0
    return rows, nav, episodes


def ppo(run: DemoRun, ckpt: Path, nav: dict, episodes: dict, rows: list) -> list[str]:
    """Stage 5: a short PPO run on predicted depth, scored on the first episodes; the
    report's note on it."""
    from agents.agent_config import AgentConfig
    from agents.baseline import EvalConfig
    from agents.eval_agent import evaluate_agent
    from agents.observations import ObsConfig
    from agents.train_agent import train_agent

    b = run.budget
    t0 = stage(f"PPO on predicted depth, {b.ppo_steps} steps")
    agent_dir = run.out / f"ppo_pred-depth_{run.flavour}"
    shutil.rmtree(agent_dir, ignore_errors=True)
    ocfg = ObsConfig(obs="pred-depth", depth_checkpoint=str(ckpt), **nav)
    acfg = AgentConfig(
        out=str(agent_dir),
        steps=b.ppo_steps,
        envs=2,
        # --quick: 128 steps do not pay for starting two environment processes
        vec="dummy" if run.cfg.quick else "auto",
        seed=run.cfg.seed,
        n_steps=64,
        batch_size=64,
        eval_every=0,
        checkpoint_every=1024,
    )
    summary = train_agent(ocfg, acfg)
    run.timings["ppo train"] = time.perf_counter() - t0
    t0 = stage("PPO: evaluate on the fixed episodes")
    ppo_episodes = {**episodes, "episodes": b.ppo_episodes}
    res = evaluate_agent(
        agent_dir, EvalConfig(out=str(agent_dir / "eval"), video_episodes=0, **ppo_episodes)
    )
    run.results["ppo pred-depth"] = res["summary"]
    rows.append(nav_row(f"PPO, pred-depth, {summary['steps']} steps", res["summary"]))
    run.timings["ppo eval"] = time.perf_counter() - t0
    return [
        f"PPO trained for {summary['steps']} steps ({summary['seconds']:.0f} s, "
        f"{summary['steps_per_s']:.1f} steps/s, 2 envs): far too little to learn to "
        "navigate; it is here to show the training path working end to end "
        f"(`simdepth train-agent --obs pred-depth --depth-checkpoint {ckpt} --steps "
        f"{b.ppo_steps} --envs 2`). Its first {b.ppo_episodes} episodes are the baseline's first.",
        "",
    ]
