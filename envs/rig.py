"""The camera rig of the simulator's scenes as a depth model's :class:`depth.rig.Rig`: the
nominal rig of a scene family and camera, with the spread of its per-scene jitter (what the
predicted-depth wrappers compare a model's rig with before a world is loaded)."""

from __future__ import annotations

from dataclasses import replace

from depth.geometry import intrinsics_from_fovy
from depth.rig import Rig
from envs.scenes.config import SceneConfig


class _Edge:
    """A stand-in random generator whose ``uniform(lo, hi)`` gives ``lo + t (hi - lo)``."""

    def __init__(self, t: float) -> None:
        self.t = t

    def uniform(self, lo: float, hi: float) -> float:
        return lo + self.t * (hi - lo)


def scene_rig(scene: str, camera: str = "robot", height: int = 96, width: int = 320) -> Rig:
    """The nominal rig of ``envs.scenes`` scenes of family ``scene`` with camera rig
    ``camera`` (``robot``: the navigation robot's, ``dataset``: the KITTI / NYUv2-like one) at
    ``height`` x ``width``, with the spread of the per-scene jitter of the default
    ``SceneConfig`` in the ranges."""
    cfg = SceneConfig(scene=scene, camera=camera)
    lo, mid, hi = (cfg.rig(_Edge(t)) for t in (0.0, 0.5, 1.0))  # type: ignore[arg-type]
    rig = Rig.from_fovy(
        mid.fovy_deg, height, width,
        camera_height=mid.height, pitch_deg=mid.pitch_deg, baseline=mid.baseline,
        camera_height_range=(lo.height, hi.height),
        pitch_range_deg=(lo.pitch_deg, hi.pitch_deg),
        source=f"envs/scenes/config.py: the {scene} scenes' {camera} rig",
    )  # fmt: skip
    f_lo = intrinsics_from_fovy(hi.fovy_deg, height, width)[1, 1]
    f_hi = intrinsics_from_fovy(lo.fovy_deg, height, width)[1, 1]
    return replace(rig, focal_range=(float(f_lo), float(f_hi)))
