"""``simdepth demo``: the main job on built-in defaults, stage by stage, into one report.

| stage | what | its own command |
|---|---|---|
| generate | a small indoor stereo dataset, and its contact sheet | ``simdepth generate``, ``simdepth show`` |
| train depth | BDEdepth (MS: stereo pairs give metres) for a few minutes on the CPU | ``simdepth train-depth`` |
| eval depth | the trained model against the exact depth of the test split | ``simdepth eval-depth`` |
| navigate | the mapping planner and the gap-following baseline on true, shipped-predicted, the demo's own predicted and no depth, same episodes | ``simdepth baseline`` |
| PPO | a short PPO run on predicted depth, scored on the same episodes | ``simdepth train-agent``, ``simdepth eval-agent`` |

Everything lands in ``--out`` (default ``demo_out/``): ``report.md`` with the metrics, the
figures, the plot and the video, and ``timings.json`` (wall time by stage). The full run fits
in 20 minutes on two CPU cores; ``--quick`` is a ~2-minute version (tiny budgets everywhere:
it shows the pipeline working, not meaningful numbers). A second run reuses the rendered data
and the trained depth model of the first.

This module runs the stages in turn and writes the report around them; the stages live in
``agents.demo_depth`` (generate, train depth, eval depth) and ``agents.demo_navigation``
(navigate, PPO), what they share (config, budgets, :class:`DemoRun`) in ``agents.demo_run``.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path

from agents.demo_depth import (
    evaluate_depth,
    evaluate_shipped,
    generate_data,
    reused_training,
    train_depth,
    training_took,
)
from agents.demo_navigation import NAV_HEADER, navigate, ppo
from agents.demo_run import FULL, QUICK, SHIPPED, SIZE, DemoConfig, DemoRun

__all__ = ["DemoConfig", "add_arguments", "reused_training", "run", "run_demo", "training_took"]


def run_demo(cfg: DemoConfig) -> Path:
    """Every stage of the demo in turn; returns the report's path."""
    run = DemoRun(cfg, QUICK if cfg.quick else FULL, Path(cfg.out))
    run.out.mkdir(parents=True, exist_ok=True)
    _introduce(run)
    gcfg, data, ds = generate_data(run)
    ckpt = train_depth(run, data)
    protocol, cols = evaluate_depth(run, ckpt, data, ds)
    shipped = evaluate_shipped(run, gcfg, protocol, cols)
    rows, nav, episodes = navigate(run, ckpt, shipped)
    ppo_note = ppo(run, ckpt, nav, episodes, rows) if cfg.ppo else []
    return _write_report(run, rows, ppo_note)


def _introduce(run: DemoRun) -> None:
    quick = run.cfg.quick
    run.lines += [
        "# simdepth demo report",
        "",
        f"{'Quick' if quick else 'Full'} run (`simdepth demo{' --quick' if quick else ''}`"
        f", seed {run.cfg.seed}): an indoor dataset rendered with exact depth, BDEdepth trained "
        f"on it for {run.minutes:g} min on this CPU, scored against the exact depth, then the "
        "navigation environment driven on the predicted depth.",
        "",
    ]
    if quick:
        run.lines += [
            "> `--quick` uses tiny budgets to show every stage working; its numbers mean "
            "little. Run `simdepth demo` for the full version.",
            "",
        ]


def _write_report(run: DemoRun, rows: list, ppo_note: list[str]) -> Path:
    """Stage 6: the navigation table, a video frame, the timings; report.md and the JSONs."""
    import cv2

    from simdepth.io import atomic_write_json, atomic_write_png, atomic_write_text, markdown_table

    b, seed, out = run.budget, 1000 + run.cfg.seed, run.out
    video = out / "nav_baseline_pred-depth" / "episodes.mp4"
    run.lines += [
        "## Navigation on predicted depth",
        "",
        f"PointNav indoors (unseen scenes 100-107, {SIZE[1]}x{SIZE[0]} camera, "
        f"{b.max_episode_steps}-step limit), episodes `reset(seed={seed} + i)`, the "
        "same for every row (`simdepth baseline --policy planner|gap --obs "
        f"true-depth|pred-depth --episodes {b.episodes} --seed {seed} "
        f"--max-episode-steps {b.max_episode_steps}`, the planner with `--depth-filter 5 "
        "--depth-error 0.1` on depth that is not exact and `--edge-filter 0.12 --edge-rows` "
        "besides on predicted depth; the shipped model: `--obs pred-depth "
        f"--depth-model {SHIPPED}`; no depth: `--obs noisy-depth --noise-missing 1`).",
        "",
        *markdown_table(NAV_HEADER, rows),
        "",
        *ppo_note,
        f"Video ([{run.rel(video)}]({run.rel(video)})): the gap follower on predicted depth, "
        "RGB | predicted depth | true depth beside the top-down map (path driven red, "
        "shortest path blue, goal green). First frame:",
        "",
    ]
    cap = cv2.VideoCapture(str(video))
    ok, frame = cap.read()
    cap.release()
    if ok:
        atomic_write_png(out / "video_frame.png", cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
        run.lines += ["![video frame](video_frame.png)", ""]
    total = sum(run.timings.values())
    stages = [[k, f"{v:.1f}"] for k, v in run.timings.items()] + [["total", f"{total:.1f}"]]
    run.lines += ["## Wall time by stage", "", *markdown_table(["stage", "seconds"], stages), ""]
    atomic_write_json(
        out / "timings.json",
        {"flavour": run.flavour, "stages": run.timings, "total": total,
         "config": asdict(run.cfg)},
    )  # fmt: skip
    atomic_write_json(out / "results.json", {**run.depth_results, "navigation": run.results})
    path = out / "report.md"
    atomic_write_text(path, "\n".join(run.lines) + "\n")
    return path


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, DemoConfig)


def run(args: argparse.Namespace) -> int:
    from simdepth.errors import UserError
    from simdepth.options import dataclass_from_args

    cfg = dataclass_from_args(DemoConfig, args)
    if cfg.workers < 1 or not cfg.depth_minutes > 0:
        raise UserError("--workers must be >= 1 and --depth-minutes positive")
    report = run_demo(cfg)
    print(report.resolve())
    return 0
