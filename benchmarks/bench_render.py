"""Rendering throughput: plain mujoco.Renderer vs the dataset generator (1 and 2 workers).

    python -m benchmarks.bench_render [--scene street] [--frames 100] [--sequences 2]

Prints frames/s for
  (a) a plain ``mujoco.Renderer`` RGB + depth loop on the same scenes, poses and size,
  (b) ``simdepth generate`` end to end (scene building, rendering, PNG/npy writing) in one worker,
  (c) the same with two worker processes,
and the ratios (b)/(a) (target >= 0.8) and (c)/(b) (target >= 1.7 on 2 cores).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402

from envs.generate import generate  # noqa: E402
from envs.plan import GenerateConfig, plan_sequence, set_rig  # noqa: E402
from simdepth.options import parse_dataclasses  # noqa: E402


@dataclass
class RenderBenchOptions:
    """The scenes and frames rendered."""

    scene: str = field(default="street", metadata={"choices": ("street", "indoor")})
    """the world"""
    frames: int = 100
    """frames per sequence"""
    sequences: int = 2
    """sequences (scenes)"""
    height: int = 192
    """image height, pixels"""
    width: int = 640
    """image width, pixels"""


def plain_renderer_fps(cfg: GenerateConfig) -> float:
    """(a): scenes built beforehand (not timed), then Renderer RGB + depth per frame."""
    plans = [plan_sequence(cfg, k) for k in range(cfg.sequences)]
    n, t = 0, 0.0
    for plan in plans:
        model = plan.scene.model
        data = mujoco.MjData(model)
        with mujoco.Renderer(model, cfg.height, cfg.width) as r:
            t0 = time.perf_counter()
            for i in range(cfg.frames):
                set_rig(model, data, plan.trajectory, i)
                r.update_scene(data, "cam2")
                r.render()
                r.enable_depth_rendering()
                r.render()
                r.disable_depth_rendering()
                n += 1
            t += time.perf_counter() - t0
    return n / t


def generator_fps(cfg: GenerateConfig, workers: int) -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        generate(cfg, Path(tmp) / "ds", workers=workers, progress=False)
        return cfg.sequences * cfg.frames / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    (a,) = parse_dataclasses(p, RenderBenchOptions, argv=argv)
    cfg = GenerateConfig(
        scene=a.scene,
        sequences=a.sequences,
        frames=a.frames,
        height=a.height,
        width=a.width,
        val_sequences=0,
        test_sequences=0,
    )
    print(
        f"scene={a.scene} {a.sequences} sequences x {a.frames} frames at {a.width}x{a.height}, "
        f"mono, {os.cpu_count()} CPUs, MUJOCO_GL={os.environ['MUJOCO_GL']}"
    )
    fa = plain_renderer_fps(cfg)
    print(f"(a) mujoco.Renderer RGB+depth loop : {fa:7.2f} frames/s")
    fb = generator_fps(cfg, 1)
    print(f"(b) generator, 1 worker, end to end: {fb:7.2f} frames/s")
    fc = generator_fps(cfg, 2)
    print(f"(c) generator, 2 workers           : {fc:7.2f} frames/s")
    print(f"(b)/(a) = {fb / fa:.2f}  (target >= 0.8)")
    print(f"(c)/(b) = {fc / fb:.2f}  (target >= 1.7)")


if __name__ == "__main__":
    main()
