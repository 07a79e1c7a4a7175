"""Camera-rig trajectories: KITTI-like drives along the street, collision-free indoor walks.

A trajectory gives, per frame, the rig's ground position and orientation (x forward, y left,
z up); the rig's cameras then follow from the model's kinematics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from envs.occupancy import occupancy_from_model, shortest_path

STATIC_EPS = 0.01
"""a frame whose rig moved less than this (metres) since the previous frame is static"""


@dataclass
class Trajectory:
    """Per-frame rig poses. ``positions`` (N, 3) metres; ``yaw``, ``pitch``, ``roll`` (N,) radians
    (``pitch`` positive nose-down); ``timestamps`` (N,) seconds."""

    positions: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray
    roll: np.ndarray
    timestamps: np.ndarray

    def __len__(self) -> int:
        return len(self.timestamps)

    def quat(self, i: int) -> np.ndarray:
        """MuJoCo quaternion of frame ``i``: yaw about z, then pitch about y, then roll about x."""
        q = np.zeros(4)
        R = rig_rotation(self.yaw[i], self.pitch[i], self.roll[i])
        mujoco.mju_mat2Quat(q, R.reshape(9))
        return q

    def static_frames(self) -> np.ndarray:
        """Indices of frames that moved less than ``STATIC_EPS`` since the previous frame."""
        step = np.linalg.norm(np.diff(self.positions, axis=0), axis=1)
        return np.nonzero(np.concatenate([[False], step < STATIC_EPS]))[0]


def rig_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    cy, sy, cp, sp, cr, sr = (
        math.cos(yaw),
        math.sin(yaw),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(roll),
        math.sin(roll),
    )
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return Rz @ Ry @ Rx


def _smooth_noise(rng: np.random.Generator, n: int, scale: float, corr: int) -> np.ndarray:
    """Zero-mean noise of standard deviation ~``scale`` correlated over ~``corr`` frames."""
    white = rng.normal(0.0, 1.0, n + 4 * corr)
    kernel = np.hanning(2 * corr + 1)
    kernel /= np.sqrt((kernel**2).sum())
    return scale * np.convolve(white, kernel, mode="same")[2 * corr : 2 * corr + n]


def street_speed_profile(rng: np.random.Generator, frames: int, fps: float) -> np.ndarray:
    """Arc length ``s`` (metres) per frame: speeds drift between 5 and 15 m/s with bounded
    acceleration, and about half of the sequences hold one stop of 1 to 3 s."""
    dt = 1.0 / fps
    v = rng.uniform(5.0, 15.0)
    target, hold = v, 0.0
    stop_at = (
        int(rng.integers(frames // 5, max(frames // 5 + 1, frames // 2)))
        if rng.random() < 0.5
        else -1
    )
    stop_len = int(rng.uniform(1.0, 3.0) * fps)
    s = np.zeros(frames)
    for i in range(1, frames):
        hold -= dt
        if hold <= 0:
            target, hold = rng.uniform(5.0, 15.0), rng.uniform(2.0, 5.0)
        want = (
            0.0
            if stop_at >= 0 and stop_at <= i < stop_at + stop_len + int(v / 4.0 * fps)
            else target
        )
        # Brake hard enough to stop within the stop window; accelerate gently.
        v = float(np.clip(want, v - 6.0 * dt, v + 2.0 * dt))
        v = max(v, 0.0)
        if want == 0.0 and v < 0.3:
            v = 0.0
        s[i] = s[i - 1] + v * dt
    return s


def street_drive(layout: dict, rng: np.random.Generator, s: np.ndarray, fps: float) -> Trajectory:
    """Drive along the street's centreline at arc lengths ``s`` in the right-hand lane, with
    occasional smooth lane changes and small pitch/roll vibration."""
    line, lane = layout["centreline"], layout["lane_offset"]
    n = len(s)
    lateral = np.full(n, -lane)
    i = int(rng.integers(10, 40))
    while i < n:  # lane changes, each over ~3 s
        dur = int(3.0 * fps)
        a, b = lateral[i - 1], -lateral[i - 1]
        ramp = 0.5 - 0.5 * np.cos(np.linspace(0, math.pi, dur))
        seg = a + (b - a) * ramp
        lateral[i : i + dur] = seg[: max(0, min(dur, n - i))]
        lateral[i + dur :] = b
        i += dur + int(rng.integers(30, 80))
    x, y, h = line.at(s, lateral)
    # Heading follows the path direction (lane changes turn the car a little).
    ds = np.gradient(s)
    dlat = np.gradient(lateral)
    yaw = h + np.arctan2(dlat, np.maximum(ds, 1e-6)) * (ds > 1e-4)
    pitch = _smooth_noise(rng, n, math.radians(0.3), 3)
    roll = _smooth_noise(rng, n, math.radians(0.3), 3)
    return Trajectory(np.stack([x, y, np.zeros(n)], 1), yaw, pitch, roll, np.arange(n) / fps)


def _walk_points(grid, rng: np.random.Generator, frames: int, fps: float, connectivity: int):
    """Shortest paths between random free cells of ``grid``'s largest connected piece of free
    space: the way points, their length, the length needed for ``frames`` and the speed."""
    n, labels = cv2.connectedComponents(
        (~grid.occupied).astype(np.uint8), connectivity=connectivity
    )
    if n < 2:
        raise RuntimeError("indoor scene has no free space for a walk")
    sizes = np.bincount(labels[~grid.occupied].ravel(), minlength=n)  # label 0: obstacles
    free = np.argwhere((labels == int(np.argmax(sizes))) & ~grid.occupied)
    speed = rng.uniform(0.4, 1.0)
    need = speed * frames / fps + 2.0
    start = grid.to_world(*free[int(rng.integers(len(free)))])
    points = [np.array([start])]
    total, tries = 0.0, 0
    while total < need and tries < 200:
        tries += 1
        goal = grid.to_world(*free[int(rng.integers(len(free)))])
        if math.dist(goal, points[-1][-1]) < 2.0:
            continue
        path = shortest_path(grid, tuple(points[-1][-1]), goal)
        if path is None or len(path) < 2:
            continue
        points.append(path[1:])
        total += float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return np.concatenate(points), total, need, speed


def indoor_walk(
    scene, rng: np.random.Generator, frames: int, fps: float, clearance: float = 0.45
) -> Trajectory:
    """A smooth, collision-free walk through the rooms: shortest paths between random free
    points on the occupancy grid (obstacles grown by ``clearance``), smoothed, walked at
    0.4–1.0 m/s with the view following the direction of travel."""
    model = scene.model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    x0, y0, x1, y1 = scene.layout["bounds"]
    grid = occupancy_from_model(
        model, data, (x0 - 0.5, y0 - 0.5, x1 + 0.5, y1 + 0.5), res=0.1, exclude_bodies=("rig",)
    ).inflate(clearance)
    # Walk inside the largest connected piece of free space, so every goal is reachable. Its
    # cells 8-connected first (as always); the shortest path does not squeeze between two
    # diagonal cells, so where a start behind such a pinch reaches no goal, the 4-connected
    # piece is walked instead.
    for connectivity in (8, 4):
        pts, total, need, speed = _walk_points(grid, rng, frames, fps, connectivity)
        if total >= need:
            break
    else:
        raise RuntimeError("could not plan a long enough indoor walk")
    # Resample by arc length, then smooth with a ~0.8 m moving average.
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    fine = np.arange(0.0, arc[-1], 0.05)
    px, py = np.interp(fine, arc, pts[:, 0]), np.interp(fine, arc, pts[:, 1])
    k = 17
    pad = k // 2
    px = np.convolve(np.pad(px, pad, mode="edge"), np.ones(k) / k, mode="valid")
    py = np.convolve(np.pad(py, pad, mode="edge"), np.ones(k) / k, mode="valid")
    seg = np.hypot(np.diff(px), np.diff(py))
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    v = np.clip(speed + _smooth_noise(rng, frames, 0.15, 10), 0.25, 1.2)
    s = np.concatenate([[0.0], np.cumsum(v[1:] / fps)])
    s = np.minimum(s, arc[-1])
    x, y = np.interp(s, arc, px), np.interp(s, arc, py)
    heading = np.unwrap(np.arctan2(np.gradient(py), np.gradient(px)))
    yaw = np.interp(s, arc, heading)
    # Smooth the view direction (people turn their head ahead of and gentler than the path).
    yaw = np.convolve(np.pad(yaw, 3, mode="edge"), np.ones(7) / 7, mode="valid")
    yaw += _smooth_noise(rng, frames, math.radians(4.0), 8)
    pitch = _smooth_noise(rng, frames, math.radians(1.5), 6)
    roll = _smooth_noise(rng, frames, math.radians(0.5), 6)
    return Trajectory(
        np.stack([x, y, np.zeros(frames)], 1), yaw, pitch, roll, np.arange(frames) / fps
    )
