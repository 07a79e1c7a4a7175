"""What ``simdepth generate`` renders: its configuration (:class:`GenerateConfig`), each
sequence's scene, trajectory and calibration (:func:`plan_sequence`, rebuilt from the config
alone) and the metadata files written beside the frames."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from depth.readers.sim import (
    poses_file,
)
from simdepth.io import atomic_write_json, atomic_write_text

FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")
#: Indoors, the nearest the camera rig's walk comes to walls and furniture (m): the robot rig as
#: near as the navigating robot drives (envs/nav_world.py ROBOT_RADIUS 0.25 plus 0.1), the
#: dataset rig with the walk's older, wider margin.
WALK_CLEARANCE = {"robot": 0.35, "dataset": 0.45}


@dataclass
class GenerateConfig:
    """What ``simdepth generate`` renders. The same config gives byte-identical datasets."""

    scene: str = "street"
    """scene family: street (KITTI-like) or indoor (NYUv2-like)"""
    sequences: int = 8
    """number of sequences (each on its own scene seed)"""
    frames: int = 100
    """frames per sequence"""
    height: int = 192
    """image height in pixels"""
    width: int = 640
    """image width in pixels"""
    stereo: bool = False
    """also render the right camera (image_03, depth_03, poses_03)"""
    camera: str = "dataset"
    """camera rig: ``dataset`` (KITTI-like street, NYUv2-like indoor) or ``robot`` (the
    navigation robot's, lower and pitched down: data for the depth models agents use)"""
    seed: int = 0
    """run seed; sequence k uses scene seed 1000 * seed + k"""
    fps: float = 10.0
    """frame rate (KITTI: 10)"""
    val_sequences: int | None = None
    """sequences held out for validation (None: 1 in 8, at least 1 when sequences >= 3)"""
    test_sequences: int | None = None
    """sequences held out for testing, on scene seeds disjoint from training (None: as val)"""
    baseline: float | None = None
    """stereo baseline in metres (None: 0.54 street, 0.20 indoor)"""
    shadows: bool = False
    """cast shadows (about half the render speed)"""
    texture_size: int = 256
    """side of each procedural texture, pixels"""
    color_jitter: float = 0.25
    """relative jitter of material base colours (raise it for an unseen-appearance test set)"""
    light_jitter: float = 0.3
    """relative jitter of light intensities and the sun's direction"""

    def validate(self) -> None:
        from envs.scenes import SCENES

        problems = []
        from envs.scenes.config import CAMERAS

        if self.scene not in SCENES:
            problems.append(f"unknown scene {self.scene!r} (choose from {', '.join(SCENES)})")
        if self.camera not in CAMERAS:
            problems.append(f"unknown --camera {self.camera!r} (choose from {', '.join(CAMERAS)})")
        for name in ("sequences", "height", "width"):
            if getattr(self, name) <= 0:
                problems.append(f"--{name} must be positive, got {getattr(self, name)}")
        if self.frames < 3:
            problems.append(
                f"--frames must be at least 3 (training needs frames -1, 0, +1), got {self.frames}"
            )
        if self.height > 4096 or self.width > 4096:
            problems.append(f"image size {self.height}x{self.width} exceeds 4096 pixels a side")
        if self.fps <= 0:
            problems.append(f"--fps must be positive, got {self.fps}")
        for name in ("color_jitter", "light_jitter"):
            if not 0 <= getattr(self, name) <= 1:
                problems.append(
                    f"--{name.replace('_', '-')} must be in [0, 1], got {getattr(self, name)}"
                )
        if self.baseline is not None and self.baseline <= 0:
            problems.append(f"--baseline must be positive, got {self.baseline}")
        if problems:
            raise ValueError("; ".join(problems))

    def held_out(self) -> tuple[int, int]:
        """``(val, test)`` sequence counts."""
        auto = max(1, round(self.sequences / 8)) if self.sequences >= 3 else 0
        val = auto if self.val_sequences is None else self.val_sequences
        test = auto if self.test_sequences is None else self.test_sequences
        if val + test >= self.sequences and self.sequences > 0 and (val or test):
            raise ValueError(
                f"{val} val + {test} test sequences leave none of {self.sequences} for training"
            )
        return val, test

    def sequence_names(self) -> list[str]:
        return [f"{self.scene}_{self.seed:03d}_{k:04d}" for k in range(self.sequences)]

    def scene_seed(self, k: int) -> int:
        return 1000 * self.seed + k

    def split_of(self, k: int) -> str:
        """train / val / test of sequence ``k``: the last sequences are test, those before val."""
        val, test = self.held_out()
        if k >= self.sequences - test:
            return "test"
        if k >= self.sequences - test - val:
            return "val"
        return "train"


@dataclass
class SequencePlan:
    """One sequence: its scene, trajectory and camera calibration (cheap to rebuild)."""

    name: str
    scene: object
    trajectory: object
    K: np.ndarray
    poses: dict[str, np.ndarray] = field(default_factory=dict)


def plan_sequence(cfg: GenerateConfig, k: int) -> SequencePlan:
    """Build sequence ``k``'s scene and trajectory and read its camera poses (no rendering)."""
    import mujoco

    from envs.camera import camera_intrinsics, camera_pose
    from envs.scenes import SceneConfig, build_scene
    from envs.trajectories import indoor_walk, street_drive, street_speed_profile

    seed = cfg.scene_seed(k)
    traj_rng = np.random.default_rng([seed, 2])
    scfg = SceneConfig(
        scene=cfg.scene,
        seed=seed,
        stereo=cfg.stereo,
        camera=cfg.camera,
        baseline=cfg.baseline,
        shadows=cfg.shadows,
        texture_size=cfg.texture_size,
        color_jitter=cfg.color_jitter,
        light_jitter=cfg.light_jitter,
    )
    if cfg.scene == "street":
        s = street_speed_profile(traj_rng, cfg.frames, cfg.fps)
        scfg.length = float(math.ceil(s[-1] + 120.0))  # the far plane (100 m) stays on the road
        scene = build_scene(scfg)
        traj = street_drive(scene.layout, traj_rng, s, cfg.fps)
    else:
        scene = build_scene(scfg)
        # The robot's rig walks as near to furniture and walls as the navigating robot drives,
        # so that depth models see the near range agents need.
        clearance = WALK_CLEARANCE[cfg.camera]
        traj = indoor_walk(scene, traj_rng, cfg.frames, cfg.fps, clearance=clearance)
    data = mujoco.MjData(scene.model)
    cams = ["cam2", "cam3"] if cfg.stereo else ["cam2"]
    poses = {c: np.zeros((cfg.frames, 4, 4)) for c in cams}
    for i in range(cfg.frames):
        set_rig(scene.model, data, traj, i)
        for c in cams:
            poses[c][i] = camera_pose(data, c)
    K = camera_intrinsics(scene.model, "cam2", cfg.height, cfg.width)
    return SequencePlan(
        name=cfg.sequence_names()[k], scene=scene, trajectory=traj, K=K, poses=poses
    )


def set_rig(model, data, traj, i: int) -> None:
    """Place the camera rig at frame ``i`` of ``traj`` and update kinematics and cameras."""
    import mujoco

    data.mocap_pos[0] = traj.positions[i]
    data.mocap_quat[0] = traj.quat(i)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


def poses_text(poses) -> str:
    """Poses ``(N, 4, 4)`` as KITTI-odometry lines: the top 3x4 rows, 12 numbers a line."""
    return "".join(" ".join(f"{v:.9e}" for v in T[:3].reshape(-1)) + "\n" for T in poses)


def calibration(
    K: np.ndarray, height: int, width: int, rig, fps: float, T_cam2_cam3: np.ndarray | None
) -> dict:
    """The ``calib.json`` of a sequence: ``K`` (pixels) at ``height`` x ``width``, the rig's
    height, pitch and field of view, the depth conventions, and with ``T_cam2_cam3`` (the
    right camera in the left one's frame) the stereo baseline."""
    from envs.camera import FAR_M, NEAR_M

    calib = {
        "K": K.tolist(),
        "height": height,
        "width": width,
        "fovy_deg": rig.fovy_deg,
        "camera_height": rig.height,
        "pitch_deg": rig.pitch_deg,
        "near": NEAR_M,
        "far": FAR_M,
        "depth": "planar z-depth, float32 metres, 0 = no surface within far",
        "pixel_centre": "pixel (u, v) centre at x = u, y = v (OpenCV)",
        "fps": fps,
    }
    if T_cam2_cam3 is not None:
        calib["baseline"] = rig.baseline
        calib["T_cam2_cam3"] = np.round(T_cam2_cam3, 9).tolist()
    return calib


def write_sequence_metadata(cfg: GenerateConfig, plan: SequencePlan, seq_dir: Path) -> None:
    """calib.json, poses, timestamps, static frames and the scene XML of one sequence."""
    from depth.geometry import relative_pose

    T23 = None
    if cfg.stereo:
        T23 = relative_pose(plan.poses["cam3"][0], plan.poses["cam2"][0])  # cam3 -> cam2 frame
    calib = calibration(plan.K, cfg.height, cfg.width, plan.scene.rig, cfg.fps, T23)
    atomic_write_json(seq_dir / "calib.json", calib)
    atomic_write_text(poses_file(seq_dir, "02"), poses_text(plan.poses["cam2"]))
    if cfg.stereo:
        atomic_write_text(poses_file(seq_dir, "03"), poses_text(plan.poses["cam3"]))
    atomic_write_text(
        seq_dir / "timestamps.txt", "".join(f"{t:.6f}\n" for t in plan.trajectory.timestamps)
    )
    atomic_write_text(
        seq_dir / "static_frames.txt", "".join(f"{i}\n" for i in plan.trajectory.static_frames())
    )
    scene_dir = seq_dir / "scene"
    for name, data in plan.scene.assets.items():
        if not (scene_dir / name).exists():
            from simdepth.io import atomic_write_bytes

            atomic_write_bytes(scene_dir / name, data)
    atomic_write_text(scene_dir / "scene.xml", plan.scene.spec.to_xml())
