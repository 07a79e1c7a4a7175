"""``simdepth demo``: the main job on built-in defaults, stage by stage, into one report.

Stages: generate a small dataset of each scene and write its contact sheet. Every stage is
also a command of its own (``simdepth generate``, ``simdepth show``)."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path


@dataclass
class DemoConfig:
    """What ``simdepth demo`` runs."""

    out: str = "demo_out"
    """report folder"""
    quick: bool = False
    """a ~2-minute version: fewer and smaller frames"""
    workers: int = 2
    """generator worker processes"""
    seed: int = 0
    """run seed"""


def _stage(name: str):
    print(f"\n== {name}", file=sys.stderr, flush=True)
    return time.perf_counter()


def run_demo(cfg: DemoConfig) -> Path:
    from envs.generate import GenerateConfig, generate
    from envs.dataset import SimDataset
    from envs.io import atomic_write_png, atomic_write_text
    from envs.show import contact_sheet

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    lines = ["# simdepth demo report", ""]
    for scene in ("street", "indoor"):
        t0 = _stage(f"generate {scene}")
        size = (96, 320) if cfg.quick else (192, 640)
        if scene == "indoor":
            size = (120, 160) if cfg.quick else (240, 320)
        gcfg = GenerateConfig(scene=scene, sequences=3 if cfg.quick else 8,
                              frames=10 if cfg.quick else 30, height=size[0], width=size[1],
                              stereo=True, seed=cfg.seed)
        data = out / "data" / scene
        try:  # a second demo run reuses what the first rendered
            generate(gcfg, data, workers=cfg.workers, resume=(data / "manifest.json").exists())
        except ValueError:  # rendered with another config (e.g. --quick): start afresh
            generate(gcfg, data, workers=cfg.workers, overwrite=True)
        sheet = contact_sheet(SimDataset(data), frames=3)
        atomic_write_png(out / f"{scene}_contact_sheet.png", sheet, compression=6)
        timings[f"generate {scene}"] = time.perf_counter() - t0
        lines += [f"## {scene} dataset", "",
                  f"{gcfg.sequences} stereo sequences x {gcfg.frames} frames at "
                  f"{gcfg.width}x{gcfg.height}, in `data/{scene}`.", "",
                  f"![{scene}]({scene}_contact_sheet.png)", ""]
    lines += ["## Wall time by stage", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in timings.items()]
    report = out / "report.md"
    atomic_write_text(report, "\n".join(lines) + "\n")
    return report


def add_arguments(p) -> None:
    d = DemoConfig()
    p.add_argument("--out", default=d.out, help="report folder")
    p.add_argument("--quick", action="store_true", help="a ~2-minute version")
    p.add_argument("--workers", type=int, default=d.workers, help="generator worker processes")
    p.add_argument("--seed", type=int, default=d.seed, help="run seed")


def run(args) -> int:
    report = run_demo(DemoConfig(out=args.out, quick=args.quick, workers=args.workers, seed=args.seed))
    print(report.resolve())
    return 0
