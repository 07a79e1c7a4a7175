"""Drawing PointNav episodes: a goal in the scene's episode area and a start at a geodesic
distance in range from it (:class:`EpisodeSampler`), and the top-down map of an episode that
``render()`` returns."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from envs.nav_world import GoalField, NavWorld, Pose2D, wrap_angle


@dataclass
class EpisodeSampler:
    """Starts and goals of one scene: a start ``min_goal_distance``-``max_goal_distance`` m
    (geodesic) from its goal, ``start_clearance`` m from obstacles, and with
    ``blocked_straight_line`` one whose straight line to the goal an obstacle cuts."""

    world: NavWorld
    scene_seed: int
    min_goal_distance: float
    max_goal_distance: float
    start_clearance: float
    blocked_straight_line: bool

    def draw(
        self,
        rng: np.random.Generator,
        start: Sequence[float] | None,
        goal: Sequence[float] | None,
    ) -> tuple[Pose2D, GoalField]:
        """The start pose and the goal's field, each given or drawn."""
        world = self.world
        grid = world.free_space
        if start is not None:
            if len(start) != 3:
                raise ValueError(f"start must be (x, y, yaw), got {start!r}")
            start_pose = Pose2D(float(start[0]), float(start[1]), wrap_angle(float(start[2])))
            if not world.is_free(start_pose.x, start_pose.y):
                raise ValueError(f"start {tuple(start)} is not in free space for the robot")
        if goal is not None:
            if len(goal) != 2:
                raise ValueError(f"goal must be (x, y), got {goal!r}")
            if not world.is_free(float(goal[0]), float(goal[1])):
                raise ValueError(f"goal {tuple(goal)} is not in free space for the robot")
            self._goal_field = GoalField(grid, (float(goal[0]), float(goal[1])))
            if start is None:
                start_pose = self._start(rng)
                if start_pose is None:
                    raise ValueError(
                        f"no free start lies {self.min_goal_distance}-{self.max_goal_distance} m "
                        f"from goal {tuple(goal)}"
                    )
            if not math.isfinite(self._goal_field.field[grid.to_cell(start_pose.x, start_pose.y)]):
                raise ValueError(f"goal {tuple(goal)} cannot be reached from start {start_pose}")
            return start_pose, self._goal_field
        area = np.argwhere(world.episode_area)
        if len(area) == 0:
            raise RuntimeError(f"scene {self.scene_seed} has no free space for the robot")
        for _ in range(50):
            gi, gj = area[int(rng.integers(len(area)))]
            self._goal_field = GoalField(grid, grid.to_world(gi, gj))
            if start is not None:
                d = self._goal_field.field[grid.to_cell(start_pose.x, start_pose.y)]
                if self.min_goal_distance <= d <= self.max_goal_distance and (
                    not self.blocked_straight_line
                    or grid.segments_blocked(start_pose.xy, self._goal_field.goal)[0]
                ):
                    return start_pose, self._goal_field
                continue
            drawn = self._start(rng)
            if drawn is not None:
                return drawn, self._goal_field
        raise RuntimeError(
            f"could not draw a start and goal {self.min_goal_distance}-{self.max_goal_distance} m "
            f"apart in scene {self.scene_seed}"
        )

    def _start(self, rng: np.random.Generator) -> Pose2D | None:
        field = self._goal_field.field
        ok = (
            self.world.episode_area
            & (field >= self.min_goal_distance)
            & (field <= self.max_goal_distance)
        )
        if self.start_clearance > 0:
            ok &= self.world.obstacle_distance() >= self.start_clearance
        cells = np.argwhere(ok)
        if len(cells) == 0:
            return None
        grid = self.world.free_space
        if self.blocked_straight_line:
            tries = cells[rng.permutation(len(cells))[:256]]
            xy = np.stack(grid.to_world(tries[:, 0], tries[:, 1]), axis=1)
            blocked = grid.segments_blocked(xy, self._goal_field.goal)
            if not blocked.any():
                return None
            cells = tries[blocked]
        i, j = cells[int(rng.integers(len(cells)))]
        x, y = grid.to_world(i, j)
        return Pose2D(float(x), float(y), float(rng.uniform(-math.pi, math.pi)))


MAP_SIDE = 480
"""Longest side of the top-down map, pixels (an integer scale of the scene's grid)."""


def map_base(world: NavWorld, max_side: int = MAP_SIDE) -> np.ndarray:
    """The scene's map without the episode: obstacles dark, the cells too close to them for
    the robot's centre grey, the rest light; ``max_side`` pixels at most."""
    grid = world.free_space
    h, w = grid.occupied.shape
    scale = max(1, int(max_side // max(h, w)))
    img = np.full((h, w, 3), 235, np.uint8)
    img[grid.occupied] = (170, 170, 170)  # too close for the robot's centre
    img[world.occupancy.occupied] = (60, 60, 60)  # obstacles
    return cv2.resize(img, (w * scale, h * scale), interpolation=cv2.INTER_NEAREST)


def top_down_map(
    base: np.ndarray,
    world: NavWorld,
    planned: np.ndarray,
    driven: Sequence,
    goal: tuple[float, float],
    success_distance: float,
) -> np.ndarray:
    """The episode on :func:`map_base`: shortest path blue, path driven red, goal green, robot
    blue with its heading yellow; +y up."""
    grid = world.free_space
    scale = base.shape[0] // grid.occupied.shape[0]
    img = base.copy()

    def px(xy) -> tuple[int, int]:
        return (
            int(round(((xy[0] - grid.x0) / grid.res) * scale)),
            int(round(((xy[1] - grid.y0) / grid.res) * scale)),
        )

    if len(planned) > 1:
        pts = np.array([px(p) for p in planned], np.int32)
        cv2.polylines(img, [pts], False, (90, 160, 240), max(1, scale // 2), cv2.LINE_AA)
    if len(driven) > 1:
        pts = np.array([px(p) for p in driven], np.int32)
        cv2.polylines(img, [pts], False, (220, 60, 60), max(1, scale // 2), cv2.LINE_AA)
    r_goal = max(2, int(success_distance / grid.res * scale))
    cv2.circle(img, px(goal), r_goal, (40, 170, 60), -1, cv2.LINE_AA)
    pose = world.pose
    r = max(2, int(0.25 / grid.res * scale))
    cv2.circle(img, px(pose.xy), r, (30, 60, 200), -1, cv2.LINE_AA)
    tip = pose.xy + 0.5 * np.array([math.cos(pose.yaw), math.sin(pose.yaw)])
    cv2.line(img, px(pose.xy), px(tip), (250, 200, 40), max(1, scale // 2), cv2.LINE_AA)
    # Image rows grow with y: flip so that +y points up, as on a map.
    return np.ascontiguousarray(img[::-1])
