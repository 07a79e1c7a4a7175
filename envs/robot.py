"""The differential-drive robot of ``sim_assets/robot.xml`` and its camera rig."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from envs.scenes.builder import RigConfig
from sim_assets import asset_path

WHEEL_RADIUS = 0.07
WHEEL_SEPARATION = 0.34
MAX_WHEEL_SPEED = 20.0  # rad/s, the actuators' control range
PREFIX = "robot/"


def load_robot_spec(rig: RigConfig | None = None) -> mujoco.MjSpec:
    """The robot's spec, its mast and cameras set from ``rig`` (height, pitch, fovy, baseline)."""
    spec = mujoco.MjSpec.from_file(str(asset_path("robot.xml")))
    if rig is not None:
        mount = spec.body("camera_mount")
        p = math.radians(rig.pitch_deg)
        # The lenses sit 0.035 m ahead of the mount along its pitched axis; the mount is placed
        # so that they are at (0.155, +-baseline / 2, height) in the base frame for any pitch,
        # where the controllers' calibration puts them.
        mount.pos = [0.155 - 0.035 * math.cos(p), 0.0, rig.height + 0.035 * math.sin(p)]
        mount.quat = [math.cos(p / 2), 0.0, math.sin(p / 2), 0.0]
        for cam, y in (("cam2", rig.baseline / 2), ("cam3", -rig.baseline / 2)):
            c = spec.camera(cam)
            c.pos = [0.035, y, 0.0]
            c.fovy = rig.fovy_deg
        spec.geom("mast").size = [0.015, rig.height / 2 - 0.1, 0]
        spec.geom("mast").pos = [0.10, 0.0, rig.height / 2]
    return spec


def add_robot(
    scene: mujoco.MjSpec, pos=(0.0, 0.0, 0.0), yaw: float = 0.0, rig: RigConfig | None = None
) -> None:
    """Attach the robot to ``scene`` at ``pos`` facing ``yaw``; its names get the ``robot/``
    prefix (``robot/cam2``, ``robot/wheel_left``, ...)."""
    frame = scene.worldbody.add_frame(
        pos=list(pos), quat=[math.cos(yaw / 2), 0, 0, math.sin(yaw / 2)]
    )
    frame.attach_body(load_robot_spec(rig).body("base"), PREFIX, "")


def wheel_speeds(forward: float, turn: float) -> np.ndarray:
    """Wheel angular velocities ``(left, right)`` in rad/s for a body speed ``forward`` (m/s)
    and turn rate ``turn`` (rad/s, counter-clockwise), clipped to the actuators' range."""
    left = (forward - turn * WHEEL_SEPARATION / 2) / WHEEL_RADIUS
    right = (forward + turn * WHEEL_SEPARATION / 2) / WHEEL_RADIUS
    return np.clip([left, right], -MAX_WHEEL_SPEED, MAX_WHEEL_SPEED)
