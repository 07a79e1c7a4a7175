"""The reactive gap-following controller (:class:`GapFollower`), the non-learned baseline of
``simdepth baseline --policy gap`` and the mapping planner's fallback.

The controller (:class:`GapFollower`), each step:

1. back-projects the depth image into the robot frame with the camera's calibration (its
   intrinsics, mast height, pitch and mount, which a robot knows) and keeps the points between
   ``min_height`` and ``max_height`` above the floor: a virtual laser scan of obstacles;
2. for candidate headings across the field of view, measures the free distance along a
   corridor as wide as the robot plus ``margin``;
3. keeps the obstacle points of the last ``memory`` steps, moved by its own motion (dead
   reckoning from the commanded action), so that obstacles it has turned away from, or that
   dropped below the camera's view as it came close, still count; a step whose command did
   not move the robot (the goal vector did not change: it hit something it cannot see) adds
   points just ahead of it, as a bumper would;
4. over the full circle of headings, picks the free one closest to the goal's bearing (free:
   clear for ``min(goal distance, lookahead)``; nearer choices on the side of the last detour
   win ties, against dithering); it drives only toward headings inside the camera's field of
   view, and turns in place toward any other, slowing for turns and near obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass
class GapFollowerConfig:
    """Knobs of the reactive gap-following controller."""

    lookahead: float = 1.0
    """free distance a heading needs (or the goal's distance when nearer), m"""
    margin: float = 0.12
    """clearance added to the robot's radius on each side of a corridor, m"""
    min_height: float = 0.12
    """points lower than this above the floor are floor, not obstacles, m"""
    max_height: float = 1.9
    """points higher than this are ceiling or overhangs the robot passes under, m"""
    headings: int = 31
    """candidate headings across the field of view"""
    stride: int = 2
    """use every stride-th pixel of the depth image in each direction"""
    slow_distance: float = 1.0
    """full speed only with at least this much free space ahead, m"""
    memory: int = 40
    """steps an obstacle point is remembered"""
    memory_radius: float = 6.0
    """obstacle points farther than this from the robot are not remembered, m"""


class GapFollower:
    """The reactive controller as an episode policy: ``reset(env)`` reads the camera's
    calibration from the environment, ``policy(obs)`` maps an observation with ``depth``
    (uint8) and ``pointgoal`` to a continuous action ``(forward, turn)`` in [-1, 1]."""

    def __init__(self, config: GapFollowerConfig | None = None) -> None:
        self.config = config or GapFollowerConfig()
        self._side = 1.0

    def reset(self, env) -> None:
        from depth.geometry import intrinsics_from_fovy, make_pose
        from envs.nav_world import ROBOT_RADIUS

        base = env.unwrapped
        if base.discrete_actions:
            raise ValueError("GapFollower drives continuous actions; use discrete_actions=False")
        rig = base.world.scene.rig
        self.K = intrinsics_from_fovy(rig.fovy_deg, base.height, base.width)
        p = math.radians(rig.pitch_deg)
        # Camera axes (OpenCV: x right, y down, z forward) in the robot frame (x forward,
        # y left, z up) for a camera pitched down by p; the mount sits 0.155 m ahead of the
        # base centre, the left camera half a baseline to the left (sim_assets/robot.xml).
        R = np.array(
            [[0.0, -math.sin(p), math.cos(p)], [-1.0, 0.0, 0.0], [0.0, -math.cos(p), -math.sin(p)]]
        )
        self.T_robot_cam = make_pose(R, (0.155, rig.baseline / 2, rig.height))
        self.max_depth = float(base.max_depth)
        self.step_turn = base.max_turn * base.control_dt
        self.step_forward = base.max_forward * base.control_dt
        self.half_fov = math.atan((base.width / 2) / self.K[0, 0])
        self.half_width = ROBOT_RADIUS + self.config.margin
        self._dt = base.control_dt
        self.success_distance = float(base.success_distance)
        self._side = 1.0
        self._memory: list[list] = []
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        s = self.config.stride
        v, u = np.mgrid[0 : base.height : s, 0 : base.width : s]
        self._rays = np.stack(
            [
                (u - self.K[0, 2]) / self.K[0, 0],
                (v - self.K[1, 2]) / self.K[1, 1],
                np.ones(u.shape),
            ],
            -1,
        ).reshape(-1, 3)
        # How far a point's height moves per metre of planar depth along each ray: half a
        # level of the uint8 depth encoding (max_depth / 255 m) moves it by half that much.
        self._rise = np.abs(self._rays @ R[2])
        self.half_level = 0.5 * self.max_depth / 255.0

    def points(self, depth_m: np.ndarray) -> np.ndarray:
        """The 3-D points ``(N, 3)`` (forward, left, up; m, robot frame) of a depth map
        ``(H, W)`` in metres (0 = no reading; ``max_depth`` and beyond = nothing near)."""
        return self.points_and_tolerance(depth_m)[0]

    def points_and_tolerance(
        self, depth_m: np.ndarray, relative_error: float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`points`, and per point ``(N,)`` the height by which the depth encoding's
        rounding (half a level) can lift or lower it, m: a floor point on a ray that dips
        steeply, near the robot, moves more than one far off. With ``relative_error``, also
        what a depth error of that fraction of the depth can lift it by."""
        from depth.geometry import transform_points

        s = self.config.stride
        z = depth_m[::s, ::s].reshape(-1)
        keep = (z > 0) & (z < 0.999 * self.max_depth)
        pts = transform_points(self.T_robot_cam, self._rays[keep] * z[keep, None])
        return pts, (self.half_level + relative_error * z[keep]) * self._rise[keep]

    def obstacles(self, depth_m: np.ndarray) -> np.ndarray:
        """Obstacle points ``(N, 2)`` (forward, left; m, robot frame) of a depth map: its
        points between ``min_height`` and ``max_height`` above the floor, the floor taken
        as reaching ``min_height`` plus what the encoding's rounding can lift it by."""
        pts, tol = self.points_and_tolerance(depth_m)
        c = self.config
        band = (pts[:, 2] > c.min_height + tol) & (pts[:, 2] < c.max_height)
        return pts[band, :2]

    def clearance(self, points: np.ndarray, headings: np.ndarray) -> np.ndarray:
        """Free distance along each heading (rad, left positive) in a corridor of half-width
        ``robot radius + margin``, capped at ``lookahead``, m."""
        cap = self.config.lookahead
        if len(points) == 0:
            return np.full(len(headings), cap)
        c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
        along = points[None, :, 0] * c + points[None, :, 1] * s
        lateral = -points[None, :, 0] * s + points[None, :, 1] * c
        blocked = (np.abs(lateral) < self.half_width) & (along > 0)
        dist = np.where(blocked, along - self.half_width, np.inf).min(1)
        return np.clip(dist, 0.0, cap)

    def _motion(self, action: np.ndarray) -> tuple[float, float]:
        """``(forward m, turn rad)`` one step of ``action`` commands (wheel limits included)."""
        from envs.nav_world import body_velocity

        a = np.clip(action, -1.0, 1.0)
        v, w = body_velocity(a[0] * self.step_forward / self._dt, a[1] * self.step_turn / self._dt)
        return v * self._dt, w * self._dt

    def _remember(self, goal: np.ndarray) -> None:
        """Move the remembered points by the last step's motion, or add bumper points when
        the command did not move the robot."""
        if self._last is None:
            return
        action, last_goal = self._last
        forward, turn = self._motion(action)
        if abs(forward) > 0.02 and np.linalg.norm(goal - last_goal) < 0.2 * abs(forward):
            ahead = math.copysign(self.half_width - 0.05, forward)
            bump = np.array([[ahead, y] for y in np.linspace(-0.2, 0.2, 5)])
            self._memory.append([bump, 0])
            return  # it did not move: nothing to shift
        # Points in the new robot frame: p' = R(-turn) (p - t), with the chord of the arc.
        t = forward * np.array([math.cos(turn / 2), math.sin(turn / 2)])
        c, s = math.cos(turn), math.sin(turn)
        R = np.array([[c, s], [-s, c]])
        for entry in self._memory:
            entry[0] = (entry[0] - t) @ R.T
            entry[1] += 1
        self._memory = [e for e in self._memory if e[1] < self.config.memory]

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        from envs.depth_encoding import decode_depth

        c = self.config
        goal_dist, bearing = float(obs["pointgoal"][0]), float(obs["pointgoal"][1])
        goal = goal_dist * np.array([math.cos(bearing), math.sin(bearing)])
        self._remember(goal)
        depth = decode_depth(obs["depth"], "uint8", self.max_depth)
        depth[obs["depth"][..., 0] == 0] = 0.0  # level 0: a dropped reading, not an obstacle
        seen = self.obstacles(depth)
        # One point per 5 cm cell, within reach: keeps memory and the clearance test cheap.
        # (Points are kept well beyond the lookahead: a low obstacle seen at a distance drops
        # below the camera's view as the robot comes close, and must stay remembered.)
        seen = seen[np.abs(seen).max(1) < c.memory_radius]
        self._memory.append([np.unique(np.round(seen / 0.05), axis=0) * 0.05, 0])
        points = np.concatenate([e[0] for e in self._memory])
        headings = np.linspace(-math.pi, math.pi, 4 * c.headings, endpoint=False)
        free = self.clearance(points, headings)
        # Success needs the centre within success_distance of the goal: no need to go closer.
        need = max(0.05, min(goal_dist - 0.8 * self.success_distance, c.lookahead))
        ok = free >= need - 1e-6
        if not ok.any():
            ok = free >= min(need, c.slow_distance) / 2
        if not ok.any():  # boxed in: turn in place toward the side of the last detour
            action = np.array([0.0, self._side], np.float32)
        else:
            diff = np.abs(np.angle(np.exp(1j * (headings - bearing))))
            # Ties (within ~5 degrees) go to the side of the last detour.
            cost = diff - 0.08 * (np.sign(headings - bearing) == self._side)
            k = int(np.argmin(np.where(ok, cost, np.inf)))
            theta = float(headings[k])
            if diff[k] > 0.05:
                self._side = math.copysign(1.0, math.sin(theta - bearing))
            turn = float(np.clip(theta / self.step_turn, -1.0, 1.0))
            if abs(theta) > self.half_fov * 0.8:  # do not drive where the camera cannot see
                action = np.array([0.0, turn], np.float32)
            else:
                speed = min(1.0, free[k] / c.slow_distance, goal_dist / self.step_forward)
                action = np.array([speed * math.cos(theta) ** 2, turn], np.float32)
        self._last = (action, goal)
        return action
