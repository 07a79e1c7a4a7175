"""Agent training speed: PPO environment steps per second (rollouts and updates together) for
each observation kind at 1 and 4 environments, and the demo's wall time by stage.

    python -m benchmarks.bench_agent                       # 96x320 camera, 512 steps per cell
    python -m benchmarks.bench_agent --demo demo_out/timings.json   # add a demo's stage times

Each cell trains a fresh agent for ``--warmup`` steps (process start, scene building, first
update), then times ``--steps`` more. ``pred-depth`` runs the default BDEdepth network
(ResNet18, grid decoder, full-scale branch) with untrained weights: speed does not depend on
them; it runs on each of ``--engines`` (depth.engine), with the fast path (bf16 where the CPU
has it natively), and ``torch-float32`` is the torch engine without it (eager float32, the
path before the engines existed). Its rows give the speed-up over the torch engine at the same
number of environments, and over torch float32 where that ran. Prints a Markdown table (for
``docs/benchmarks.md``) with the CPU's name.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from simdepth.options import parse_dataclasses

os.environ.setdefault("MUJOCO_GL", "egl")


@dataclass
class BenchConfig:
    """What the benchmark measures."""

    kinds: str = "true-depth,noisy-depth,pred-depth,rgb"
    """observation kinds, comma-separated"""
    envs: str = "1,4"
    """environment counts, comma-separated"""
    engines: str = "torch,openvino"
    """depth engines of the pred-depth cells, comma-separated (torch-float32: torch without the
    fast path)"""
    steps: int = 512
    """timed steps per cell"""
    warmup: int = 128
    """untimed steps first"""
    height: int = 96
    """camera height"""
    width: int = 320
    """camera width"""
    demo: str = ""
    """a demo's timings.json to add to the report"""
    json: str = ""
    """also write the table here (JSON)"""


def bench_cell(kind: str, n_envs: int, cfg: BenchConfig, ckpt: Path, engine: str = "torch") -> dict:
    import torch
    from stable_baselines3 import PPO

    from agents.env_factory import make_train_env
    from agents.extractor import DepthGoalExtractor
    from agents.observations import ObsConfig

    torch.set_num_threads(1)
    obs = ObsConfig(
        obs=kind,
        height=cfg.height,
        width=cfg.width,
        depth_checkpoint=str(ckpt) if kind == "pred-depth" else "",
        depth_engine="torch" if engine == "torch-float32" else engine,
        depth_fast=engine != "torch-float32",
    )
    subprocess = n_envs > 1 and (os.cpu_count() or 1) > 1
    venv = make_train_env(obs, n_envs, 0, subprocess)
    n_steps = max(16, 128 // n_envs)
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=n_steps,
        batch_size=64,
        n_epochs=4,
        policy_kwargs=dict(features_extractor_class=DepthGoalExtractor),
        seed=0,
        device="cpu",
    )
    model.learn(cfg.warmup)
    t0 = time.perf_counter()
    model.learn(cfg.steps, reset_num_timesteps=False)
    seconds = time.perf_counter() - t0
    venv.close()
    return {
        "kind": kind,
        "engine": engine if kind == "pred-depth" else "",
        "envs": n_envs,
        "vec": "subproc" if subprocess else "dummy",
        "steps_per_s": cfg.steps / seconds,
    }


def main(argv: list[str] | None = None) -> int:
    from depth.checkpoint import save_checkpoint
    from depth.networks import build_depth_net

    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    (cfg,) = parse_dataclasses(p, BenchConfig, argv=argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        ckpt = save_checkpoint(
            root / "bdedepth.pth",
            build_depth_net(),
            height=cfg.height,
            width=cfg.width,
            use_stereo=True,
            max_depth=10.0,
        )
        for kind in cfg.kinds.split(","):
            for n in (int(x) for x in cfg.envs.split(",")):
                for engine in cfg.engines.split(",") if kind == "pred-depth" else ["torch"]:
                    row = bench_cell(kind, n, cfg, ckpt, engine)
                    print(json.dumps(row), file=sys.stderr, flush=True)
                    rows.append(row)
    from depth.hardware import cpu_description

    print(
        f"PPO training steps/s ({cfg.height}x{cfg.width} camera, n_steps 128 per update across "
        f"envs, batch 64, 4 epochs, {cfg.steps} timed steps, {os.cpu_count()} CPU cores, "
        f"{cpu_description()}):\n"
    )
    base = {e: {r["envs"]: r["steps_per_s"] for r in rows if r["engine"] == e}
            for e in ("torch", "torch-float32")}  # fmt: skip

    def ratio(r: dict, engine: str) -> str:
        b = base[engine].get(r["envs"])
        return f"{r['steps_per_s'] / b:.2f}" if r["engine"] and b else ""

    print("| observation | engine | envs | vec env | steps/s | × torch | × torch float32 |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['kind']} | {r['engine']} | {r['envs']} | {r['vec']} "
            f"| {r['steps_per_s']:.1f} | {ratio(r, 'torch')} | {ratio(r, 'torch-float32')} |"
        )
    if cfg.json:
        from simdepth.io import atomic_write_json

        command = "python -m benchmarks.bench_agent " + " ".join(argv or sys.argv[1:])
        atomic_write_json(cfg.json, {"what": "PPO training steps/s", "command": command.strip(),
                                     "cpu": cpu_description(), "rows": rows})  # fmt: skip
    if cfg.demo:
        t = json.loads(Path(cfg.demo).read_text())
        print(f"\nDemo wall time by stage ({t['flavour']} run):\n")
        print("| stage | seconds |\n|---|---|")
        for k, v in t["stages"].items():
            print(f"| {k} | {v:.1f} |")
        print(f"| total | {t['total']:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
