"""How good the stereo yardstick is: SGBM depth (``depth.stereo.sgbm_depth``) on the navigation
robot's stereo pair against the exact depth of the same frames.

    python -m experiments.stereo_accuracy [--frames 20] [--scene-seeds 100-107] [--compare]

For each world (indoor, street) it renders ``--frames`` frames from the robot's rig at
``--height`` x ``--width`` (frame ``i``: scene ``seeds[i % len(seeds)]``, a random pose drawn by
``reset(seed=i)``; the default seeds are the evaluation scenes, unseen in training and in the
tuning of the defaults) and prints, over the pixels whose exact depth is valid (``MIN_DEPTH``
to the world's ``max_depth``, as the evaluation's ``depth_abs_rel``): AbsRel over the matched
pixels (pooled over all frames' pixels), coverage (the matched fraction of the valid pixels),
δ < 1.25 over the matched pixels, and the matcher's time per frame. ``--compare`` adds
the defaults without the left padding (``pad_left=False``: the left ``num_disparities``
columns unmatched) and OpenCV's usual settings (5x5 blocks, 96 disparities, uniqueness 10,
speckle window 100, P1/P2 8/32, 3-way mode, no padding) beside the defaults.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass, field, replace

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from agents.observations import parse_seeds  # noqa: E402
from depth.metrics import MIN_DEPTH, valid_mask  # noqa: E402
from depth.stereo import StereoConfig, sgbm_depth  # noqa: E402
from envs.camera import camera_intrinsics  # noqa: E402
from envs.pointnav import PointNavEnv  # noqa: E402
from simdepth.options import parse_dataclasses  # noqa: E402

OPENCV_USUAL = StereoConfig(
    block_size=5, num_disparities=96, uniqueness_ratio=10, speckle_window=100, p1_factor=8,
    p2_factor=32, mode="3way", pad_left=False,
)  # fmt: skip
"""OpenCV's usual settings (its stereo_match sample's), before tuning."""


def frames(scene: str, n: int, seeds: tuple[int, ...], height: int, width: int):
    """``n`` frames ``(left, right, exact depth, fx, baseline)`` of ``scene``'s robot rig."""
    env = PointNavEnv(
        scene=scene, height=height, width=width, scene_seeds=seeds, depth_encoding="float",
        obs_keys=("rgb", "stereo_rgb", "depth", "pointgoal"), info_depth_true=True,
    )  # fmt: skip
    try:
        for i in range(n):
            obs, info = env.reset(seed=i, options={"scene_seed": seeds[i % len(seeds)]})
            world = env.world
            fx = float(camera_intrinsics(world.model, "robot/cam2", height, width)[0, 0])
            yield obs["rgb"], obs["stereo_rgb"], info["depth_true"], fx, world.scene.rig.baseline
    finally:
        env.close()


def score(data, config: StereoConfig, max_depth: float) -> dict[str, float]:
    """AbsRel and δ < 1.25 over the matched valid pixels, coverage, ms per frame."""
    err = delta = matched = valid = 0.0
    seconds = 0.0
    for left, right, truth, fx, baseline in data:
        t0 = time.perf_counter()
        pred = sgbm_depth(left, right, fx, baseline, config=config)
        seconds += time.perf_counter() - t0
        v = valid_mask(truth, MIN_DEPTH, max_depth)
        m = v & (pred > 0)
        t, p = truth[m].astype(np.float64), pred[m].astype(np.float64)
        err += float(np.sum(np.abs(p - t) / t))
        delta += float(np.sum(np.maximum(p / t, t / p) < 1.25))
        matched += float(m.sum())
        valid += float(v.sum())
    return {
        "abs_rel": err / max(matched, 1.0),
        "coverage": matched / max(valid, 1.0),
        "delta1": delta / max(matched, 1.0),
        "ms": 1000.0 * seconds / max(len(data), 1),
    }


@dataclass
class StereoAccuracyOptions:
    """The worlds, frames and camera size scored, and the settings compared."""

    frames: int = 20
    """frames per world"""
    scene_seeds: str = "100-107"
    """scene seeds, e.g. 100-107"""
    scenes: list[str] = field(default_factory=lambda: ["indoor", "street"], metadata={"nargs": "+"})
    """the worlds"""
    height: int = 96
    """camera height, pixels"""
    width: int = 320
    """camera width, pixels"""
    compare: bool = field(default=False, metadata={"action": "store_true"})
    """also OpenCV's usual settings"""


def main(argv: list[str] | None = None) -> None:
    from envs.depth_encoding import NAV_MAX_DEPTH

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(ap, StereoAccuracyOptions, argv=argv)
    seeds = parse_seeds(args.scene_seeds)
    configs = {"defaults": StereoConfig()}
    if args.compare:
        configs["defaults, no padding"] = replace(StereoConfig(), pad_left=False)
        configs["opencv usual"] = OPENCV_USUAL
    print("| world | settings | frames | AbsRel (matched) | coverage | δ<1.25 | ms / frame |")
    print("|---|---|---|---|---|---|---|")
    for scene in args.scenes:
        data = list(frames(scene, args.frames, seeds, args.height, args.width))
        for name, config in configs.items():
            r = score(data, config, NAV_MAX_DEPTH[scene])
            print(
                f"| {scene} | {name} | {len(data)} | {r['abs_rel']:.3f} | {r['coverage']:.3f} "
                f"| {r['delta1']:.3f} | {r['ms']:.0f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
