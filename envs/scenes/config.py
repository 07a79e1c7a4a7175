"""Scene configuration (typed data) and the built scene."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from envs.scenes.builder import RigConfig

SCENES = ("street", "indoor")

# Per-scene defaults for the camera rig. Street: KITTI-like (1.65 m, 0.54 m baseline, the
# vertical field of view of KITTI's 375-row images, fy ~ 721 px). Indoor: NYUv2-like heights.
RIG_DEFAULTS = {
    "street": RigConfig(height=1.65, pitch_deg=0.0, fovy_deg=29.0, baseline=0.54),
    "indoor": RigConfig(height=1.25, pitch_deg=5.0, fovy_deg=50.0, baseline=0.20),
}

# The navigation robot's cameras (``camera="robot"``): lower and pitched down so that the
# ground and a 0.5-0.7 m obstacle are in view from about 0.6 m (indoor) and 0.7 m (street) in
# front of the lens, where the dataset rigs above see them only from 1.3 m and 3.7 m. The
# baselines stay the dataset rigs', so that MS training on robot-rig data keeps its scale.
ROBOT_RIGS = {
    "street": RigConfig(height=1.2, pitch_deg=15.0, fovy_deg=40.0, baseline=0.54),
    "indoor": RigConfig(height=1.0, pitch_deg=15.0, fovy_deg=50.0, baseline=0.20),
}
CAMERAS = ("dataset", "robot")


@dataclass
class SceneConfig:
    """Everything that decides a scene: the same config and seed give identical images."""

    scene: str = "street"
    """scene family: ``street`` (KITTI-like) or ``indoor`` (NYUv2-like)"""
    seed: int = 0
    """scene seed: layout, textures, lights and trajectory all follow from it"""
    stereo: bool = True
    """add the right camera ``cam3``"""
    camera: str = "dataset"
    """whose camera rig: ``dataset`` (KITTI-like street, NYUv2-like indoor) or ``robot`` (the
    navigation robot's, ``ROBOT_RIGS``: lower and pitched down)"""
    camera_height: float | None = None
    """camera height in metres (None: the rig's, dataset 1.65 street / 1.25 indoor)"""
    camera_height_jitter: float | None = None
    """uniform +- jitter of the camera height per scene (None: dataset 0.05 street / 0.25
    indoor, robot 0.05)"""
    pitch_deg: float | None = None
    """downward camera pitch in degrees (None: the rig's, dataset 0 street / 5 indoor)"""
    pitch_jitter_deg: float = 2.0
    """uniform +- jitter of the pitch per scene, degrees"""
    fovy_deg: float | None = None
    """vertical field of view in degrees (None: the rig's, dataset 29 street / 50 indoor)"""
    fovy_jitter_deg: float = 1.0
    """uniform +- jitter of the field of view per scene, degrees"""
    baseline: float | None = None
    """stereo baseline in metres (None: 0.54 street, 0.20 indoor)"""
    texture_seed: int | None = None
    """seed of the textures alone (None: the scene seed; fix it to keep textures constant)"""
    color_jitter: float = 0.25
    """relative jitter of the base colours of materials"""
    light_jitter: float = 0.3
    """relative jitter of light intensities (and the sun's direction)"""
    shadows: bool = False
    """cast shadows from the sun (street) or the ceiling lights (indoor); halves render speed"""
    texture_size: int = 256
    """side of each generated texture in pixels"""
    length: float = 300.0
    """street: road length in metres (the generator sets it from the trajectory)"""
    rooms: tuple[int, int] | None = None
    """indoor: grid of rooms (None: drawn from 2x2 ... 3x2)"""

    def __post_init__(self) -> None:
        if self.scene not in SCENES:
            raise ValueError(f"unknown scene {self.scene!r}; choose one of {', '.join(SCENES)}")
        if self.camera not in CAMERAS:
            raise ValueError(
                f"unknown camera rig {self.camera!r}; choose one of {', '.join(CAMERAS)}"
            )
        if self.texture_size < 16:
            raise ValueError(f"texture_size must be >= 16, got {self.texture_size}")

    def rig(self, rng: np.random.Generator) -> RigConfig:
        """The rig of this scene, with the jitter drawn from ``rng``."""
        d = (ROBOT_RIGS if self.camera == "robot" else RIG_DEFAULTS)[self.scene]
        height = d.height if self.camera_height is None else self.camera_height
        hj = self.camera_height_jitter
        if hj is None:
            hj = 0.25 if (self.scene, self.camera) == ("indoor", "dataset") else 0.05
        pitch = d.pitch_deg if self.pitch_deg is None else self.pitch_deg
        fovy = d.fovy_deg if self.fovy_deg is None else self.fovy_deg
        return RigConfig(
            height=height + rng.uniform(-hj, hj),
            pitch_deg=pitch + rng.uniform(-self.pitch_jitter_deg, self.pitch_jitter_deg),
            fovy_deg=fovy + rng.uniform(-self.fovy_jitter_deg, self.fovy_jitter_deg),
            baseline=d.baseline if self.baseline is None else self.baseline,
        )


@dataclass
class Scene:
    """A built scene: the compiled model, the spec and texture files that reproduce it, the
    rig, and layout facts the trajectory planner and the navigation environment use."""

    config: SceneConfig
    spec: mujoco.MjSpec
    assets: dict[str, bytes]
    model: mujoco.MjModel
    rig: RigConfig
    layout: dict = field(default_factory=dict)

    def save(self, folder: str | Path) -> Path:
        """Write ``scene.xml`` and its textures to ``folder``; returns the XML path.

        ``mujoco.MjModel.from_xml_path`` on it rebuilds the identical world."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name, data in self.assets.items():
            (folder / name).write_bytes(data)
        path = folder / "scene.xml"
        path.write_text(self.spec.to_xml())
        (folder / "scene_config.json").write_text(json.dumps(asdict(self.config), indent=1))
        return path
