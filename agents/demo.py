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
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from depth.engine import ENGINE_CHOICES


@dataclass
class DemoConfig:
    """What ``simdepth demo`` runs."""

    out: str = "demo_out"
    """report folder"""
    quick: bool = False
    """a ~2-minute version: tiny dataset, seconds of depth training, few and short episodes"""
    workers: int = 2
    """generator worker processes"""
    seed: int = 0
    """run seed"""
    depth_minutes: float = 5.0
    """depth-training budget of the full run, minutes (quick: 0.3)"""
    ppo: bool = True
    """include the short PPO stage"""
    engine: str = field(default="auto", metadata={"choices": ENGINE_CHOICES})
    """depth inference engine: auto (OpenVINO where the fast extra is installed), torch or openvino"""


@dataclass(frozen=True)
class Budget:
    """The sizes of one demo flavour."""

    sequences: int
    frames: int
    depth_minutes: float
    episodes: int
    max_episode_steps: int
    ppo_steps: int
    ppo_episodes: int


FULL = Budget(8, 40, 5.0, 10, 200, 1024, 3)
QUICK = Budget(3, 10, 0.3, 2, 40, 128, 1)
SIZE = (64, 192)  # camera and network alike; small, so that minutes of CPU training do something
SHIPPED = "indoor"  # the shipped model the demo navigates on beside its own


def _shipped_model(engine: str):
    """The shipped indoor model's estimator, or None where none is shipped."""
    from depth.estimator import DepthEstimator
    from depth.pretrained import known_models

    if SHIPPED not in known_models():
        print(f"no shipped {SHIPPED!r} depth model: its rows are left out", file=sys.stderr)
        return None
    return DepthEstimator.from_pretrained(SHIPPED, engine=engine)


def _stage(name: str) -> float:
    print(f"\n== {name}", file=sys.stderr, flush=True)
    return time.perf_counter()


def _rel(path: Path, root: Path) -> str:
    return str(path.relative_to(root))


NAV_HEADER = [
    "policy",
    "episodes",
    "success rate",
    "collision-free success",
    "SPL",
    "collisions / episode",
    "path length [m]",
]


def _nav_row(name: str, summary: dict) -> list[str]:
    s = summary
    return [
        name, str(s["episodes"]), f"{s['success_rate']:.2f}",
        f"{s['collision_free_success']:.2f}", f"{s['spl']:.3f}",
        f"{s['collisions']:.1f}", f"{s['path_length']:.2f}",
    ]  # fmt: skip


def reused_training(run_dir: Path) -> dict | None:
    """What an earlier demo's finished depth run in ``run_dir`` reached, as ``train`` reports it
    (step, last validation, training seconds) with ``reused`` set; None when there is none."""
    from depth.train import validation_log

    log = validation_log(run_dir)
    if not (log and (run_dir / "last.pth").exists() and (run_dir / "best.pth").exists()):
        return None
    return {"step": log[-1]["step"], "val": log[-1], "train_seconds":
            log[-1].get("train_seconds"), "reused": run_dir}  # fmt: skip


def training_took(trained: dict) -> str:
    """How long the depth run took, for the report ("in 312 s", and where it was reused from)."""
    seconds = trained.get("train_seconds")
    took = f"in {seconds:.0f} s" if seconds is not None else "in an earlier run"
    return f"{took}, reused from {trained['reused']}" if trained.get("reused") else took


def run_demo(cfg: DemoConfig) -> Path:
    import torch

    from agents.baseline import EvalConfig, GapFollowerConfig, evaluate_baseline
    from agents.observations import ObsConfig
    from depth.estimator import DepthEstimator
    from depth.eval_depth import checkpoint_info
    from depth.eval_report import write_report
    from depth.evaluation import evaluate, sim_samples
    from depth.protocols import get_protocol
    from depth.readers.sim import SimDataset
    from depth.train import TrainConfig, train
    from envs.generate import GenerateConfig, generate
    from envs.show import contact_sheet
    from simdepth.io import atomic_write_json, atomic_write_png, atomic_write_text, markdown_table

    b = QUICK if cfg.quick else FULL
    results_extra: dict[str, dict] = {}
    minutes = b.depth_minutes if cfg.quick else cfg.depth_minutes
    flavour = "quick" if cfg.quick else "full"
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    lines = [
        "# simdepth demo report",
        "",
        f"{'Quick' if cfg.quick else 'Full'} run (`simdepth demo{' --quick' if cfg.quick else ''}`"
        f", seed {cfg.seed}): an indoor dataset rendered with exact depth, BDEdepth trained "
        f"on it for {minutes:g} min on this CPU, scored against the exact depth, then the "
        "navigation environment driven on the predicted depth.",
        "",
    ]
    if cfg.quick:
        lines += [
            "> `--quick` uses tiny budgets to show every stage working; its numbers mean "
            "little. Run `simdepth demo` for the full version.",
            "",
        ]

    # -- 1. data
    t0 = _stage("generate indoor dataset")
    data = out / "data" / f"indoor_{flavour}"
    gcfg = GenerateConfig(
        scene="indoor",
        sequences=b.sequences,
        frames=b.frames,
        height=SIZE[0],
        width=SIZE[1],
        stereo=True,
        camera="robot",  # the view the navigating robot has
        seed=cfg.seed,
        texture_size=128,
    )
    try:  # a second demo run reuses what the first rendered
        generate(gcfg, data, workers=cfg.workers, resume=(data / "manifest.json").exists())
    except ValueError:  # rendered with another config: start afresh
        generate(gcfg, data, workers=cfg.workers, overwrite=True)
    ds = SimDataset(data)
    sheet = contact_sheet(ds, frames=3)
    atomic_write_png(out / "contact_sheet.png", sheet, compression=6)
    timings["generate"] = time.perf_counter() - t0
    lines += [
        "## Dataset",
        "",
        f"{gcfg.sequences} stereo sequences x {gcfg.frames} frames at {gcfg.width}x"
        f"{gcfg.height} (`{_rel(data, out)}`; splits: {len(ds.split('train'))} train, "
        f"{len(ds.split('val'))} val, {len(ds.split('test'))} test images). RGB | exact depth:",
        "",
        "![contact sheet](contact_sheet.png)",
        "",
    ]

    # -- 2. depth training
    t0 = _stage(f"train BDEdepth (MS) for {minutes:g} min")
    run_dir = out / f"depth_{flavour}"
    tcfg = TrainConfig(
        data=str(data),
        out=str(run_dir),
        mode="MS",
        preset="bdedepth",
        height=SIZE[0],
        width=SIZE[1],
        max_steps=100_000,
        time_budget_min=minutes,
        batch_size=4,
        precision="auto",  # bf16 where the CPU has it natively, else float32
        workers=0,
        val_images=8 if cfg.quick else 20,
        checkpoint_every=100,
        seed=cfg.seed,
        # Indoor range (the released NYUv2 setting caps at 10 m). A min depth of 0.5 m, not
        # 0.1, puts the untrained network's output (sigmoid 0.5 -> about 1 m instead of
        # 0.2 m) near the rooms' depths, so that minutes of training start from the right
        # scale (measured: val abs_rel 0.49 against 0.88 after 35 steps).
        min_depth=0.5,
        max_depth=10.0,
        # One thread: on two shared cores, OpenMP workers waiting on each other made steps
        # ten times slower (docs/benchmarks.md, depth inference).
        threads=1,
    )
    trained = reused_training(run_dir)
    if trained is not None:
        print(f"reusing the trained model in {run_dir}", file=sys.stderr)
    else:
        shutil.rmtree(run_dir, ignore_errors=True)
        trained = train(tcfg)
    ckpt = run_dir / "best.pth"
    timings["train depth"] = time.perf_counter() - t0
    val = trained["val"] or {}
    took = training_took(trained)
    lines += [
        "## Depth training",
        "",
        f"BDEdepth (ResNet18, grid decoder, full-scale branch, RC + SP + self-distillation), "
        f"MS mode (video + stereo pairs: metric scale), {SIZE[1]}x{SIZE[0]}, batch 4, "
        f"{tcfg.precision} on the CPU, depth range {tcfg.min_depth:g}-{tcfg.max_depth:g} m, {trained['step']} steps {took} "
        f"(`simdepth train-depth --data {data} --mode MS --height {SIZE[0]} --width {SIZE[1]} "
        f"--time-budget-min {minutes:g} ...`). Last validation on the val split: abs_rel "
        f"{val.get('abs_rel', float('nan')):.3f}, δ<1.25 {val.get('delta1', float('nan')):.3f}. "
        "Minutes of a 2-core CPU are far too little for useful depth (the paper trains 20 "
        "epochs on a GPU, from ImageNet weights); the demo shows the pipeline, and the "
        "navigation rows below show what depth this poor costs a robot.",
        "",
    ]

    # -- 3. depth evaluation against the exact depth
    t0 = _stage("evaluate depth against the exact depth")
    est = DepthEstimator.from_checkpoint(ckpt, engine=cfg.engine)
    protocol = get_protocol("sim", "indoor")
    config = protocol.metric_config("MS")
    entries = ds.split("test")
    samples = sim_samples(ds, entries)
    evaluation = evaluate(
        samples,
        lambda image: est.predict(image)[0],
        protocol,
        config,
        input_size=est.input_size,
        n_examples=3,
        total=len(entries),
    )
    eval_dir = out / "eval_depth"
    report = write_report(
        eval_dir,
        evaluation,
        {
            "checkpoint": checkpoint_info(ckpt, est),
            "eval": {"data": str(data), "split": "test", "input_size": list(est.input_size)},
        },
    )
    m = report["metrics"]
    timings["eval depth"] = time.perf_counter() - t0
    cols = list(report["protocol"]["columns"])
    lines += [
        "## Depth against the exact depth",
        "",
        f"{report['n_images']} test images (unseen scenes), metric scale (no median scaling), "
        f"protocol `{protocol.name}` (`simdepth eval-depth --checkpoint {ckpt} --data {data} "
        f"--protocol sim --out {eval_dir}`; full report: "
        f"[{_rel(eval_dir, out)}/report.md]({_rel(eval_dir, out)}/report.md)).",
        "",
        *markdown_table(cols, [[f"{m[c]:.3f}" for c in cols]]),
        "",
        "RGB | true depth | predicted depth | error:",
        "",
        f"![examples]({_rel(eval_dir, out)}/examples.png)",
        "",
        f"![abs_rel against distance]({_rel(eval_dir, out)}/abs_rel_vs_distance.png)",
        "",
    ]

    # -- 3b. the shipped indoor model on unseen frames at its input size
    shipped = _shipped_model(cfg.engine)
    if shipped is not None:
        from depth.pretrained import model_path

        t0 = _stage(f"evaluate the shipped model {SHIPPED!r}")
        h, w = shipped.input_size
        sdata = out / "data" / f"indoor_{flavour}_{w}x{h}"
        scfg = replace(gcfg, sequences=2, val_sequences=0, test_sequences=1, height=h, width=w,
                       frames=min(gcfg.frames, 24), seed=cfg.seed + 500)  # fmt: skip
        try:
            generate(scfg, sdata, workers=cfg.workers, resume=(sdata / "manifest.json").exists())
        except ValueError:
            generate(scfg, sdata, workers=cfg.workers, overwrite=True)
        sds = SimDataset(sdata)
        sentries = sds.split("test")
        sevaluation = evaluate(
            sim_samples(sds, sentries),
            lambda image: shipped.predict(image)[0],
            protocol,
            protocol.metric_config("MS" if shipped.scale == "metric" else "M"),
            input_size=shipped.input_size,
            n_examples=3,
            total=len(sentries),
        )  # fmt: skip
        sdir = out / "eval_shipped"
        sreport = write_report(
            sdir,
            sevaluation,
            {"checkpoint": checkpoint_info(model_path(SHIPPED), shipped),
             "eval": {"data": str(sdata), "split": "test", "input_size": list(shipped.input_size)}},
        )  # fmt: skip
        sm = sreport["metrics"]
        timings["eval shipped model"] = time.perf_counter() - t0
        lines += [
            f"## The shipped model `{SHIPPED}` against the exact depth",
            "",
            f"The indoor model that comes with simdepth (docs/models.md; "
            f"`DepthEstimator.from_pretrained('{SHIPPED}')`), on {sreport['n_images']} frames of "
            f"an unseen indoor world rendered at its input size, {w}x{h} (`{_rel(sdata, out)}`), "
            f"{'metric scale' if shipped.scale == 'metric' else 'median scaling'} "
            f"(full report: [{_rel(sdir, out)}/report.md]({_rel(sdir, out)}/report.md)).",
            "",
            *markdown_table(cols, [[f"{sm[c]:.3f}" for c in cols]]),
            "",
            "RGB | true depth | the shipped model's depth | error:",
            "",
            f"![shipped model examples]({_rel(sdir, out)}/examples.png)",
            "",
        ]
        results_extra["shipped depth"] = sm

    # -- 4. navigation: the baseline on true and on predicted depth
    torch.set_num_threads(1)  # rendering and torch threads fight otherwise
    nav = dict(
        env_id="SimDepth/PointNav-Indoor-v0",
        height=SIZE[0],
        width=SIZE[1],
        max_episode_steps=b.max_episode_steps,
        depth_engine=cfg.engine,
    )
    episodes = dict(episodes=b.episodes, seed=1000 + cfg.seed, eval_scene_seeds="100-107")
    rows = []
    results: dict[str, dict] = {}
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
        ("pred-depth", f"the demo's {minutes:g}-minute model",
         ObsConfig(obs="pred-depth", depth_checkpoint=str(ckpt), **nav)),
        ("no-depth", "no depth (every pixel dropped)",
         ObsConfig(obs="noisy-depth", noise_missing=1.0, **nav)),
    ]  # fmt: skip
    from agents.planner import NOT_EXACT, PlannerConfig

    for policy, name in (("planner", "mapping planner"), ("gap", "gap-following baseline")):
        for key, title, ocfg in nav_rows:
            t0 = _stage(f"navigate: {name} on {title}")
            # The planner's error allowance for depth that is not exact (docs/agents.md).
            planner = PlannerConfig() if key == "true-depth" else PlannerConfig(**NOT_EXACT)
            tag = key if policy == "gap" else f"{policy}_{key}"
            video_here = key == "pred-depth" and policy == "gap"
            ecfg = EvalConfig(
                out=str(out / f"nav_baseline_{tag}"), video_episodes=2 if video_here else 0,
                **episodes,
            )  # fmt: skip
            res = evaluate_baseline(ocfg, ecfg, GapFollowerConfig(), policy=policy, planner=planner)
            results[f"baseline {tag}"] = res["summary"]
            rows.append(_nav_row(f"{name}, {title}", res["summary"]))
            timings[f"baseline {tag}"] = time.perf_counter() - t0
    video = out / "nav_baseline_pred-depth" / "episodes.mp4"

    # -- 5. a short PPO run on predicted depth, the same episodes
    ppo_note = []
    if cfg.ppo:
        from agents.eval_agent import evaluate_agent
        from agents.train_agent import AgentConfig, train_agent

        t0 = _stage(f"PPO on predicted depth, {b.ppo_steps} steps")
        agent_dir = out / f"ppo_pred-depth_{flavour}"
        shutil.rmtree(agent_dir, ignore_errors=True)
        ocfg = ObsConfig(obs="pred-depth", depth_checkpoint=str(ckpt), **nav)
        acfg = AgentConfig(
            out=str(agent_dir),
            steps=b.ppo_steps,
            envs=2,
            # --quick: 128 steps do not pay for starting two environment processes
            vec="dummy" if cfg.quick else "auto",
            seed=cfg.seed,
            n_steps=64,
            batch_size=64,
            eval_every=0,
            checkpoint_every=1024,
        )
        summary = train_agent(ocfg, acfg)
        timings["ppo train"] = time.perf_counter() - t0
        t0 = _stage("PPO: evaluate on the fixed episodes")
        ppo_episodes = {**episodes, "episodes": b.ppo_episodes}
        res = evaluate_agent(
            agent_dir, EvalConfig(out=str(agent_dir / "eval"), video_episodes=0, **ppo_episodes)
        )
        results["ppo pred-depth"] = res["summary"]
        rows.append(_nav_row(f"PPO, pred-depth, {summary['steps']} steps", res["summary"]))
        timings["ppo eval"] = time.perf_counter() - t0
        ppo_note = [
            f"PPO trained for {summary['steps']} steps ({summary['seconds']:.0f} s, "
            f"{summary['steps_per_s']:.1f} steps/s, 2 envs): far too little to learn to "
            "navigate; it is here to show the training path working end to end "
            f"(`simdepth train-agent --obs pred-depth --depth-checkpoint {ckpt} --steps "
            f"{b.ppo_steps} --envs 2`). Its first {b.ppo_episodes} episodes are the baseline's first.",
            "",
        ]

    lines += [
        "## Navigation on predicted depth",
        "",
        f"PointNav indoors (unseen scenes 100-107, {SIZE[1]}x{SIZE[0]} camera, "
        f"{b.max_episode_steps}-step limit), episodes `reset(seed={1000 + cfg.seed} + i)`, the "
        "same for every row (`simdepth baseline --policy planner|gap --obs "
        f"true-depth|pred-depth --episodes {b.episodes} --seed {1000 + cfg.seed} "
        f"--max-episode-steps {b.max_episode_steps}`, the planner with `--depth-filter 5 "
        f"--depth-error 0.1` on depth that is not exact; the shipped model: `--obs pred-depth "
        f"--depth-model {SHIPPED}`; no depth: `--obs noisy-depth --noise-missing 1`).",
        "",
        *markdown_table(NAV_HEADER, rows),
        "",
        *ppo_note,
        f"Video ([{_rel(video, out)}]({_rel(video, out)})): the gap follower on predicted depth, "
        "RGB | predicted depth | true depth beside the top-down map (path driven red, "
        "shortest path blue, goal green). First frame:",
        "",
    ]
    import cv2

    cap = cv2.VideoCapture(str(video))
    ok, frame = cap.read()
    cap.release()
    if ok:
        atomic_write_png(out / "video_frame.png", cv2.cvtColor(frame, cv2.COLOR_BGR2RGB))
        lines += ["![video frame](video_frame.png)", ""]

    total = sum(timings.values())
    stages = [[k, f"{v:.1f}"] for k, v in timings.items()] + [["total", f"{total:.1f}"]]
    lines += ["## Wall time by stage", "", *markdown_table(["stage", "seconds"], stages), ""]
    atomic_write_json(
        out / "timings.json",
        {"flavour": flavour, "stages": timings, "total": total, "config": asdict(cfg)},
    )
    atomic_write_json(out / "results.json", {"depth": m, **results_extra, "navigation": results})
    path = out / "report.md"
    atomic_write_text(path, "\n".join(lines) + "\n")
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
