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


@dataclass
class DemoRun:
    """What the demo's stages share: its config and budget, the report's lines, and the
    timings and results the stages add."""

    cfg: DemoConfig
    budget: Budget
    out: Path
    lines: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    results: dict[str, dict] = field(default_factory=dict)
    depth_results: dict[str, dict] = field(default_factory=dict)

    @property
    def flavour(self) -> str:
        return "quick" if self.cfg.quick else "full"

    @property
    def minutes(self) -> float:
        return self.budget.depth_minutes if self.cfg.quick else self.cfg.depth_minutes

    def rel(self, path: Path) -> str:
        return _rel(path, self.out)


def run_demo(cfg: DemoConfig) -> Path:
    """Every stage of the demo in turn; returns the report's path."""
    run = DemoRun(cfg, QUICK if cfg.quick else FULL, Path(cfg.out))
    run.out.mkdir(parents=True, exist_ok=True)
    _introduce(run)
    gcfg, data, ds = _generate_data(run)
    ckpt = _train_depth(run, data)
    protocol, cols = _evaluate_depth(run, ckpt, data, ds)
    shipped = _evaluate_shipped(run, gcfg, protocol, cols)
    rows, nav, episodes = _navigate(run, ckpt, shipped)
    ppo_note = _ppo(run, ckpt, nav, episodes, rows) if cfg.ppo else []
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


def _generate_data(run: DemoRun):
    """Stage 1: the indoor dataset (reused from an earlier demo run with the same config)."""
    from depth.readers.sim import SimDataset
    from envs.generate import GenerateConfig, generate
    from envs.show import contact_sheet
    from simdepth.io import atomic_write_png

    t0 = _stage("generate indoor dataset")
    b, cfg = run.budget, run.cfg
    data = run.out / "data" / f"indoor_{run.flavour}"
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
    atomic_write_png(run.out / "contact_sheet.png", contact_sheet(ds, frames=3), compression=6)
    run.timings["generate"] = time.perf_counter() - t0
    run.lines += [
        "## Dataset",
        "",
        f"{gcfg.sequences} stereo sequences x {gcfg.frames} frames at {gcfg.width}x"
        f"{gcfg.height} (`{run.rel(data)}`; splits: {len(ds.split('train'))} train, "
        f"{len(ds.split('val'))} val, {len(ds.split('test'))} test images). RGB | exact depth:",
        "",
        "![contact sheet](contact_sheet.png)",
        "",
    ]
    return gcfg, data, ds


def _train_config(run: DemoRun, data: Path, run_dir: Path):
    from depth.train import TrainConfig

    return TrainConfig(
        data=str(data),
        out=str(run_dir),
        mode="MS",
        preset="bdedepth",
        height=SIZE[0],
        width=SIZE[1],
        max_steps=100_000,
        time_budget_min=run.minutes,
        batch_size=4,
        precision="auto",  # bf16 where the CPU has it natively, else float32
        workers=0,
        val_images=8 if run.cfg.quick else 20,
        checkpoint_every=100,
        seed=run.cfg.seed,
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


def _train_depth(run: DemoRun, data: Path) -> Path:
    """Stage 2: BDEdepth MS on the dataset for the budget (reused when already trained)."""
    from depth.train import train

    minutes = run.minutes
    t0 = _stage(f"train BDEdepth (MS) for {minutes:g} min")
    run_dir = run.out / f"depth_{run.flavour}"
    tcfg = _train_config(run, data, run_dir)
    trained = reused_training(run_dir)
    if trained is not None:
        print(f"reusing the trained model in {run_dir}", file=sys.stderr)
    else:
        shutil.rmtree(run_dir, ignore_errors=True)
        trained = train(tcfg)
    run.timings["train depth"] = time.perf_counter() - t0
    val = trained["val"] or {}
    run.lines += [
        "## Depth training",
        "",
        f"BDEdepth (ResNet18, grid decoder, full-scale branch, RC + SP + self-distillation), "
        f"MS mode (video + stereo pairs: metric scale), {SIZE[1]}x{SIZE[0]}, batch 4, "
        f"{tcfg.precision} on the CPU, depth range {tcfg.min_depth:g}-{tcfg.max_depth:g} m, "
        f"{trained['step']} steps {training_took(trained)} "
        f"(`simdepth train-depth --data {data} --mode MS --height {SIZE[0]} --width {SIZE[1]} "
        f"--time-budget-min {minutes:g} ...`). Last validation on the val split: abs_rel "
        f"{val.get('abs_rel', float('nan')):.3f}, δ<1.25 {val.get('delta1', float('nan')):.3f}. "
        "Minutes of a 2-core CPU are far too little for useful depth (the paper trains 20 "
        "epochs on a GPU, from ImageNet weights); the demo shows the pipeline, and the "
        "navigation rows below show what depth this poor costs a robot.",
        "",
    ]
    return run_dir / "best.pth"


def _scored(est, ds, data: Path, protocol, config, folder: Path, ckpt) -> dict:
    """``est`` against the exact depth of ``ds``'s test split, its report in ``folder``."""
    from depth.eval_depth import checkpoint_info
    from depth.eval_report import write_report
    from depth.evaluation import evaluate, sim_samples

    entries = ds.split("test")
    evaluation = evaluate(
        sim_samples(ds, entries),
        lambda image: est.predict(image)[0],
        protocol,
        config,
        input_size=est.input_size,
        n_examples=3,
        total=len(entries),
    )
    about = {
        "checkpoint": checkpoint_info(ckpt, est),
        "eval": {"data": str(data), "split": "test", "input_size": list(est.input_size)},
    }
    return write_report(folder, evaluation, about)


def _evaluate_depth(run: DemoRun, ckpt: Path, data: Path, ds):
    """Stage 3: the demo's model against the exact depth of the test split."""
    from depth.estimator import DepthEstimator
    from depth.protocols import get_protocol
    from simdepth.io import markdown_table

    t0 = _stage("evaluate depth against the exact depth")
    est = DepthEstimator.from_checkpoint(ckpt, engine=run.cfg.engine)
    protocol = get_protocol("sim", "indoor")
    eval_dir = run.out / "eval_depth"
    report = _scored(est, ds, data, protocol, protocol.metric_config("MS"), eval_dir, ckpt)
    m = report["metrics"]
    run.depth_results["depth"] = m
    run.timings["eval depth"] = time.perf_counter() - t0
    cols = list(report["protocol"]["columns"])
    where = run.rel(eval_dir)
    run.lines += [
        "## Depth against the exact depth",
        "",
        f"{report['n_images']} test images (unseen scenes), metric scale (no median scaling), "
        f"protocol `{protocol.name}` (`simdepth eval-depth --checkpoint {ckpt} --data {data} "
        f"--protocol sim --out {eval_dir}`; full report: [{where}/report.md]({where}/report.md)).",
        "",
        *markdown_table(cols, [[f"{m[c]:.3f}" for c in cols]]),
        "",
        "RGB | true depth | predicted depth | error:",
        "",
        f"![examples]({where}/examples.png)",
        "",
        f"![abs_rel against distance]({where}/abs_rel_vs_distance.png)",
        "",
    ]
    return protocol, cols


def _evaluate_shipped(run: DemoRun, gcfg, protocol, cols):
    """Stage 3b: the shipped indoor model on an unseen world at its input size; its
    estimator, or None where none is shipped."""
    from depth.pretrained import model_path
    from depth.readers.sim import SimDataset
    from envs.generate import generate
    from simdepth.io import markdown_table

    shipped = _shipped_model(run.cfg.engine)
    if shipped is None:
        return None
    t0 = _stage(f"evaluate the shipped model {SHIPPED!r}")
    cfg = run.cfg
    h, w = shipped.input_size
    sdata = run.out / "data" / f"indoor_{run.flavour}_{w}x{h}"
    scfg = replace(gcfg, sequences=2, val_sequences=0, test_sequences=1, height=h, width=w,
                   frames=min(gcfg.frames, 24), seed=cfg.seed + 500)  # fmt: skip
    try:
        generate(scfg, sdata, workers=cfg.workers, resume=(sdata / "manifest.json").exists())
    except ValueError:
        generate(scfg, sdata, workers=cfg.workers, overwrite=True)
    config = protocol.metric_config("MS" if shipped.scale == "metric" else "M")
    sdir = run.out / "eval_shipped"
    sreport = _scored(shipped, SimDataset(sdata), sdata, protocol, config, sdir,
                      model_path(SHIPPED))  # fmt: skip
    sm = sreport["metrics"]
    run.timings["eval shipped model"] = time.perf_counter() - t0
    run.lines += [
        f"## The shipped model `{SHIPPED}` against the exact depth",
        "",
        f"The indoor model that comes with simdepth (docs/models.md; "
        f"`DepthEstimator.from_pretrained('{SHIPPED}')`), on {sreport['n_images']} frames of "
        f"an unseen indoor world rendered at its input size, {w}x{h} (`{run.rel(sdata)}`), "
        f"{'metric scale' if shipped.scale == 'metric' else 'median scaling'} "
        f"(full report: [{run.rel(sdir)}/report.md]({run.rel(sdir)}/report.md)).",
        "",
        *markdown_table(cols, [[f"{sm[c]:.3f}" for c in cols]]),
        "",
        "RGB | true depth | the shipped model's depth | error:",
        "",
        f"![shipped model examples]({run.rel(sdir)}/examples.png)",
        "",
    ]
    run.depth_results["shipped depth"] = sm
    return shipped


def _navigate(run: DemoRun, ckpt: Path, shipped):
    """Stage 4: the mapping planner and the gap follower on true, shipped-predicted, the
    demo's own predicted and no depth, the same episodes."""
    import torch

    from agents.baseline import EvalConfig, GapFollowerConfig, evaluate_baseline
    from agents.observations import ObsConfig
    from agents.planner import NOT_EXACT, PlannerConfig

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
            t0 = _stage(f"navigate: {name} on {title}")
            # The planner's error allowance for depth that is not exact (docs/agents.md).
            planner = PlannerConfig() if key == "true-depth" else PlannerConfig(**NOT_EXACT)
            tag = key if policy == "gap" else f"{policy}_{key}"
            video_here = key == "pred-depth" and policy == "gap"
            ecfg = EvalConfig(
                out=str(run.out / f"nav_baseline_{tag}"), video_episodes=2 if video_here else 0,
                **episodes,
            )  # fmt: skip
            res = evaluate_baseline(ocfg, ecfg, GapFollowerConfig(), policy=policy, planner=planner)
            run.results[f"baseline {tag}"] = res["summary"]
            rows.append(_nav_row(f"{name}, {title}", res["summary"]))
            run.timings[f"baseline {tag}"] = time.perf_counter() - t0
    return rows, nav, episodes


def _ppo(run: DemoRun, ckpt: Path, nav: dict, episodes: dict, rows: list) -> list[str]:
    """Stage 5: a short PPO run on predicted depth, scored on the first episodes; the
    report's note on it."""
    from agents.agent_config import AgentConfig
    from agents.baseline import EvalConfig
    from agents.eval_agent import evaluate_agent
    from agents.observations import ObsConfig
    from agents.train_agent import train_agent

    b = run.budget
    t0 = _stage(f"PPO on predicted depth, {b.ppo_steps} steps")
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
    t0 = _stage("PPO: evaluate on the fixed episodes")
    ppo_episodes = {**episodes, "episodes": b.ppo_episodes}
    res = evaluate_agent(
        agent_dir, EvalConfig(out=str(agent_dir / "eval"), video_episodes=0, **ppo_episodes)
    )
    run.results["ppo pred-depth"] = res["summary"]
    rows.append(_nav_row(f"PPO, pred-depth, {summary['steps']} steps", res["summary"]))
    run.timings["ppo eval"] = time.perf_counter() - t0
    return [
        f"PPO trained for {summary['steps']} steps ({summary['seconds']:.0f} s, "
        f"{summary['steps_per_s']:.1f} steps/s, 2 envs): far too little to learn to "
        "navigate; it is here to show the training path working end to end "
        f"(`simdepth train-agent --obs pred-depth --depth-checkpoint {ckpt} --steps "
        f"{b.ppo_steps} --envs 2`). Its first {b.ppo_episodes} episodes are the baseline's first.",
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
        f"--depth-error 0.1` on depth that is not exact; the shipped model: `--obs pred-depth "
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
