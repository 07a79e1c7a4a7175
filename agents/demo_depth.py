"""The depth stages of ``simdepth demo``: the indoor dataset, a few minutes of BDEdepth
training on it, and its model and the shipped one scored against the exact depth."""

from __future__ import annotations

import shutil
import sys
import time
from dataclasses import replace
from pathlib import Path

from agents.demo_run import SHIPPED, SIZE, DemoRun, stage


def _shipped_model(engine: str):
    """The shipped indoor model's estimator, or None where none is shipped."""
    from depth.estimator import DepthEstimator
    from depth.pretrained import known_models

    if SHIPPED not in known_models():
        print(f"no shipped {SHIPPED!r} depth model: its rows are left out", file=sys.stderr)
        return None
    return DepthEstimator.from_pretrained(SHIPPED, engine=engine)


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


def generate_data(run: DemoRun):
    """Stage 1: the indoor dataset (reused from an earlier demo run with the same config)."""
    from depth.readers.sim import SimDataset
    from envs.generate import GenerateConfig, generate
    from envs.show import contact_sheet
    from simdepth.io import atomic_write_png

    t0 = stage("generate indoor dataset")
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


def train_depth(run: DemoRun, data: Path) -> Path:
    """Stage 2: BDEdepth MS on the dataset for the budget (reused when already trained)."""
    from depth.train import train

    minutes = run.minutes
    t0 = stage(f"train BDEdepth (MS) for {minutes:g} min")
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


def evaluate_depth(run: DemoRun, ckpt: Path, data: Path, ds):
    """Stage 3: the demo's model against the exact depth of the test split."""
    from depth.estimator import DepthEstimator
    from depth.protocols import get_protocol
    from simdepth.io import markdown_table

    t0 = stage("evaluate depth against the exact depth")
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


def evaluate_shipped(run: DemoRun, gcfg, protocol, cols):
    """Stage 3b: the shipped indoor model on an unseen world at its input size; its
    estimator, or None where none is shipped."""
    from depth.pretrained import model_path
    from depth.readers.sim import SimDataset
    from envs.generate import generate
    from simdepth.io import markdown_table

    shipped = _shipped_model(run.cfg.engine)
    if shipped is None:
        return None
    t0 = stage(f"evaluate the shipped model {SHIPPED!r}")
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
