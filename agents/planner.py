"""A mapping planner for PointNav: depth into an occupancy map, a shortest path on it, replanned
every step as the map fills (``simdepth baseline --policy planner``).

Each step, :class:`MappingPlanner`

1. tracks its pose in the episode's start frame: the heading from its own commands (the
   wheels' kinematics, as odometry would), the position from the heading and the goal vector
   of ``pointgoal`` (GPS + compass, as in Habitat's PointNav), which leaves no drift;
2. back-projects the depth image with the camera's calibration (:meth:`GapFollower.obstacles`:
   points between ``min_height`` and ``max_height`` above the floor, the rest below it floor)
   onto a grid of ``map_resolution`` around the start; each cell the frame sees votes
   occupied when ``vote_share`` of its points stand above the floor, floor otherwise,
   and a cell becomes an obstacle when its votes sum to ``min_hits`` and stays one until they
   fall below ``min_hits - 1`` (``votes``: what keeps noisy depth from paving the floor with
   false obstacles; ``hysteresis``: what keeps the foot of an obstacle, floor from one side
   and obstacle from the other, from flickering as the robot turns); cells never seen are taken
   as free (an optimistic planner), but cost
   ``unknown_cost`` times more to cross than seen floor: the camera looks ahead and down and
   cannot see a low obstacle close in front, so paths over floor it has looked at from
   further away are the safe ones;
3. grows the obstacles by the robot's radius plus ``clearance`` and runs A* (8-connected, no
   corner cutting) from its cell to the goal's, a cell beside an obstacle costing up to
   ``proximity_cost`` more (falling off to nothing at ``proximity_range``): the environment
   counts a collision on its own 0.1 m grid, whose cells reach further than the obstacles in
   them, so paths keep to the middle of a gap where they can;
4. steers toward the path's point ``path_lookahead`` ahead (and at least ``min_target`` away),
   turning in place first when it points more than ``turn_in_place`` away from it, so that it
   looks where it is about to drive;
5. checks each forward step against the obstacle points themselves (kept on a grid ``FINE``
   times finer than the map, so a distance to them is good to a few centimetres, where a map
   cell's centre can be 7 cm off the surface it stands for): a step that would come nearer
   to one than the robot's radius plus ``step_margin``, and nearer than the robot is, is
   refused, and the robot takes the heading nearest the target's whose step is allowed
   instead (an arc, or a turn on the spot and the step after it), so that in a doorway or a
   corridor beside furniture it edges along rather than turning back and forth.

Before it first drives it turns a full circle on the spot (``scan``): the camera looks ahead
and down, and what stands beside or close in front of the start would otherwise be unknown,
hence free, to the planner.

A goal the map blocks off (a wall of false obstacles from noisy depth, or the goal itself
inside a grown obstacle) is planned around with less clearance, then, failing that, driven
at straight.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from agents.astar import astar
from agents.depth_readings import column_median, depth_edges, floor_scale, masked_median
from agents.gap_follower import GapFollower, GapFollowerConfig
from agents.planner_config import (
    NETWORK,
    NETWORK_STREET,
    NOT_EXACT,
    PlannerConfig,
    network_settings,
)  # fmt: skip

__all__ = [
    "FINE", "NETWORK", "NETWORK_STREET", "NOT_EXACT", "MappingPlanner", "PlannerConfig", "astar",
    "column_median", "floor_scale", "masked_median", "network_settings",
]  # fmt: skip

#: The step check measures clearance to obstacle points on a grid this many times finer than
#: the map (a map cell stands for a surface anywhere in it; a fine cell to a quarter of that).
FINE = 4


class MappingPlanner:
    """The mapping planner as an episode policy: ``reset(env)`` reads the calibration,
    ``policy(obs)`` maps ``depth`` (uint8) and ``pointgoal`` to a continuous action."""

    def __init__(
        self, config: PlannerConfig | None = None, sensing: GapFollowerConfig | None = None
    ) -> None:
        self.config = config or PlannerConfig()
        # The gap follower's camera model and obstacle filter do the sensing; by default with
        # the heights the environment's collisions count (geoms between 0.05 and 2 m).
        self._sensor = GapFollower(
            sensing or GapFollowerConfig(stride=1, min_height=0.06, max_height=2.0)
        )

    def reset(self, env) -> None:
        from envs.nav_world import ROBOT_RADIUS

        self._sensor.reset(env)
        self.inflate = ROBOT_RADIUS + self.config.clearance
        self.success_distance = self._sensor.success_distance
        self._yaw = 0.0
        self._goal_w: np.ndarray | None = None
        self._hits: np.ndarray | None = None
        self._last_action: np.ndarray | None = None
        self.path_w: np.ndarray = np.empty((0, 2))
        self._since_plan = 0
        self._no_path = False
        self._held = 0  # steps in a row the obstacle check refused to drive
        self._escape_heading: float | None = None  # a heading turned to, to drive next step
        turns = math.ceil(2 * math.pi / self._sensor.step_turn) if self.config.scan else 0
        self._scan_left = turns
        self.mapped_depth: np.ndarray | None = None  # the last depth mapped (m, 0: none)
        self._log_scale = 0.0  # running floor-scale estimate of the depth, log
        self._scale_seen = False
        s = self._sensor
        # Planar depth at which each ray meets the floor (0 where it never does): the camera's
        # height over the downward part of the ray's height change per metre of depth.
        down = -(s._rays @ s.T_robot_cam[:3, :3][2])
        floor = np.where(down > 1e-3, s.T_robot_cam[2, 3] / np.maximum(down, 1e-3), 0.0)
        self._floor_depth = np.where(floor < s.max_depth, floor, 0.0).reshape(
            self._sensor_shape(env)
        )

    def _column_median(self, depth: np.ndarray) -> np.ndarray:
        """``depth`` with each obstacle pixel's reading replaced by the median of the obstacle
        readings within ``column_filter`` rows of it in its column (:func:`column_median`)."""
        s = self._sensor
        k = s.config.stride
        d = depth[::k, ::k]
        pts, tol = s.points_and_tolerance(d, self.config.depth_error)
        keep = ((d > 0) & (d < 0.999 * s.max_depth)).reshape(-1)
        above = np.zeros(d.size, bool)
        above[keep] = (pts[:, 2] > s.config.min_height + tol) & (pts[:, 2] < s.config.max_height)
        out = depth.copy()
        out[::k, ::k] = column_median(d, above.reshape(d.shape), self.config.column_filter)
        return out

    def _sensor_shape(self, env) -> tuple[int, int]:
        base = env.unwrapped
        k = self._sensor.config.stride
        return (len(range(0, base.height, k)), len(range(0, base.width, k)))

    def depth_scale(self) -> float:
        """The running floor-scale estimate: how many times too far the depth reads (1 until
        a frame shows enough floor, and always without ``floor_scale``)."""
        return math.exp(self._log_scale)

    def _rescale(self, depth: np.ndarray) -> np.ndarray:
        """``depth`` divided by the running floor scale, updated with this frame's."""
        k = self._sensor.config.stride
        scale = floor_scale(depth[::k, ::k], self._floor_depth)
        if scale is not None:  # the first frame with floor sets it, the next ones move it
            w = self.config.floor_memory if self._scale_seen else 1.0
            self._log_scale += w * (math.log(scale) - self._log_scale)
            self._scale_seen = True
        return depth / math.exp(self._log_scale) if self._log_scale else depth

    # -- map frame: the episode's start pose, x forward, y left; cell (i, j) <-> (x, y)
    def _cell(self, p: np.ndarray) -> tuple[int, int]:
        return (int(math.floor((p[1] - self._y0) / self.config.map_resolution)),
                int(math.floor((p[0] - self._x0) / self.config.map_resolution)))  # fmt: skip

    def _world(self, i: int, j: int) -> np.ndarray:
        r = self.config.map_resolution
        return np.array([self._x0 + (j + 0.5) * r, self._y0 + (i + 0.5) * r])

    def _start_map(self, goal: np.ndarray) -> None:
        reach = float(np.linalg.norm(goal)) + self.config.map_margin
        n = int(math.ceil(2 * reach / self.config.map_resolution))
        self._x0 = self._y0 = -reach
        self._hits = np.zeros((n, n), np.int16)  # evidence: frames that saw an obstacle
        self._floor = np.zeros((n, n), bool)  # cells whose floor a depth ray reached
        self._occupied = np.zeros((n, n), bool)  # the obstacle cells (evidence, hysteresis)
        self._points = np.zeros((n * FINE, n * FINE), bool)  # fine cells an obstacle point hit
        self._clearance_here: float | None = None  # the robot's clearance, once per step
        self._goal_w = goal

    def flat_cells(self, pts: np.ndarray, fine: int = 1) -> np.ndarray:
        """The flat map-cell index of each robot-frame point ``(N, 2)`` (on the grid ``fine``
        times finer), -1 for a point outside the map."""
        c, s = math.cos(self._yaw), math.sin(self._yaw)
        world = pts @ np.array([[c, s], [-s, c]]) + self._pos
        r = self.config.map_resolution / fine
        ij = np.floor((world[:, ::-1] - [self._y0, self._x0]) / r).astype(int)
        h, w = self._hits.shape[0] * fine, self._hits.shape[1] * fine
        ok = (ij[:, 0] >= 0) & (ij[:, 0] < h) & (ij[:, 1] >= 0) & (ij[:, 1] < w)
        return np.where(ok, ij[:, 0] * w + ij[:, 1], -1)

    def _flat(self, pts: np.ndarray, fine: int = 1) -> np.ndarray:
        """:meth:`flat_cells` of the points inside the map only."""
        flat = self.flat_cells(pts, fine)
        return flat[flat >= 0]

    def _cells(self, pts: np.ndarray) -> np.ndarray:
        """The distinct map cells ``(K, 2)`` of robot-frame points ``(N, 2)`` inside the map."""
        w = self._hits.shape[1]
        flat = np.unique(self._flat(pts))  # faster than unique rows
        return np.stack([flat // w, flat % w], 1)

    def point_classes(
        self, pts: np.ndarray, tolerance: np.ndarray | float = 0.0
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(on_floor, band)`` of robot-frame points ``(N, 3)``: the floor's (within
        ``min_height`` plus their ``tolerance`` of it, not ``below_floor`` under it) and those in
        the obstacle band of heights above it (the map keeps those within ``mapped_range``)."""
        low = self._sensor.config.min_height + tolerance
        high = self._sensor.config.max_height
        on_floor, band = pts[:, 2] <= low, (pts[:, 2] > low) & (pts[:, 2] < high)
        if self.config.below_floor > 0:
            # Read beyond where its ray meets the floor: the depth is wrong, not the floor.
            on_floor &= pts[:, 2] >= -self.config.below_floor * tolerance
        return on_floor, band

    def _update_map(self, pts: np.ndarray, tolerance: np.ndarray | float = 0.0) -> None:
        """Add one frame's points (robot frame, m) to the floor and evidence maps
        (:meth:`point_classes`; ``tolerance``: the depth encoding's rounding and the depth's
        error allowance)."""
        on_floor, above = self.point_classes(pts, tolerance)
        reach = self.config.mapped_range
        if reach < math.inf:
            above &= np.hypot(pts[:, 0], pts[:, 1]) <= reach
        self._points.ravel()[self._flat(pts[above, :2], FINE)] = True
        self._clearance_here = None  # the map changed: measured anew
        if not self.config.votes:
            floor = self._cells(pts[on_floor, :2])
            self._floor[floor[:, 0], floor[:, 1]] = True
            hit = self._cells(pts[above, :2])  # one hit per cell and frame
            self._hits[hit[:, 0], hit[:, 1]] += 1
            self._classify()
            return
        n = self._hits.size
        floor_n = np.bincount(self._flat(pts[on_floor, :2]), minlength=n).reshape(self._hits.shape)
        above_n = np.bincount(self._flat(pts[above, :2]), minlength=n).reshape(self._hits.shape)
        self._floor |= floor_n > 0
        occupied = (above_n > 0) & (above_n >= self.config.vote_share * (above_n + floor_n))
        vote = occupied.astype(np.int16) - (~occupied & (floor_n > 0))
        bound = self.config.max_evidence
        np.clip(self._hits + vote, -bound, bound, out=self._hits)
        self._classify()

    def _classify(self) -> None:
        """Obstacle cells from the evidence: a cell becomes one at ``min_hits`` and, with
        ``hysteresis``, stays one until its evidence falls below ``min_hits - 1`` (the foot of
        an obstacle that one view sees as floor and the next as obstacle would otherwise come
        and go as the robot turns between them, and its plan with it)."""
        occupied = self._hits >= self.config.min_hits
        if self.config.hysteresis:
            occupied |= self._occupied & (self._hits >= self.config.min_hits - 1)
        self._occupied = occupied

    def pose(self) -> tuple[np.ndarray, float]:
        """The estimated position (start frame, m) and heading (rad) after the last ``__call__``."""
        return self._pos.copy(), self._yaw

    def blocked(self, inflate: float | None = None) -> np.ndarray:
        """The cells the robot's centre must avoid: obstacle cells grown by ``inflate``."""
        k = int(
            math.ceil((self.inflate if inflate is None else inflate) / self.config.map_resolution)
        )
        if k not in self._grown:  # each growth once per step: the map changes once per step
            occupied = self._occupied.astype(np.uint8)
            disk = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * k + 1, 2 * k + 1))
            self._grown[k] = cv2.dilate(occupied, disk).astype(bool)
        return self._grown[k]

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        self.observe(obs)
        if self._scan_left > 0:
            self._scan_left -= 1
            action = np.array([0.0, 1.0], np.float32)
        else:
            action = self._drive(float(obs["pointgoal"][0]))
        self._last_action = action
        return action

    def observe(self, obs: dict[str, np.ndarray], last_action: np.ndarray | None = None) -> None:
        """Dead-reckon the heading through the last action (``last_action``, when someone
        else drove: :class:`agents.waypoint.PlannerWaypoint`; else the planner's own) and add
        ``obs``'s depth to the map."""
        from envs.depth_encoding import decode_depth

        if last_action is not None:
            self._last_action = np.asarray(last_action, np.float32)
        dist, bearing = float(obs["pointgoal"][0]), float(obs["pointgoal"][1])
        if self._goal_w is None:
            self._start_map(dist * np.array([math.cos(bearing), math.sin(bearing)]))
        elif self._last_action is not None:
            self._yaw += self._sensor._motion(self._last_action)[1]
        # Position from the heading and the goal vector: goal = pos + R(yaw) (d cos b, d sin b).
        ang = self._yaw + bearing
        self._pos = self._goal_w - dist * np.array([math.cos(ang), math.sin(ang)])

        levels = obs["depth"][..., 0]
        if self.config.depth_filter > 1:
            levels = masked_median(levels, self.config.depth_filter)
        depth = decode_depth(levels[..., None], "uint8", self._sensor.max_depth)
        depth[levels == 0] = 0.0  # level 0: a dropped reading
        if self.config.floor_scale:
            depth = self._rescale(depth)
        if self.config.bottom_rows > 0:
            depth[-self.config.bottom_rows :] = 0.0
        if self.config.edge_filter > 0:
            k = self._sensor.config.stride
            seen = depth[::k, ::k]  # a view: what the map reads
            floor = self._floor_depth if self.config.edge_rows else None
            # "Not floor" down a column: nearer than its floor depth by the error allowance
            # (5 % at least, the jump an exact floor never makes from row to row).
            edges = depth_edges(
                seen, self.config.edge_filter, self.config.edge_reach, floor,
                max(self.config.depth_error, 0.05),
            )  # fmt: skip
            seen[edges] = 0.0
        if self.config.column_filter > 1:
            depth = self._column_median(depth)
        self.mapped_depth = depth
        self._update_map(*self._sensor.points_and_tolerance(depth, self.config.depth_error))
        self._grown: dict[int, np.ndarray] = {}

    def waypoint(self) -> np.ndarray:
        """The point the planner would steer at now, as the distance (m) and bearing (rad,
        left positive) from the robot: float32 ``(2,)``. Call after :meth:`observe`."""
        d, bearing = self._steer()
        return np.array([np.linalg.norm(d), bearing], np.float32)

    def _steer(self) -> tuple[np.ndarray, float]:
        """Replan as needed; the offset (m) to the path point to steer at, and its bearing
        from the heading (rad, in (-pi, pi])."""
        from envs.nav_world import ROBOT_RADIUS

        self.path_w = self._current_path()
        d = self._target(self.blocked(ROBOT_RADIUS + self.config.map_resolution)) - self._pos
        error = math.atan2(d[1], d[0]) - self._yaw
        return d, math.atan2(math.sin(error), math.cos(error))

    def _plan(self) -> np.ndarray:
        start, goal = self._cell(self._pos), self._cell(self._goal_w)
        costs = np.where(self._floor, 1.0, self.config.unknown_cost)
        if self.config.proximity_cost > 0:
            # Cells near obstacles cost more, falling off to nothing at `proximity_range`:
            # paths keep to the middle of a gap, where the collision margin is largest.
            free = (~self._occupied).astype(np.uint8)
            d = cv2.distanceTransform(free, cv2.DIST_L2, 5) * self.config.map_resolution
            near = np.clip(1.0 - d / self.config.proximity_range, 0.0, 1.0)
            costs = costs + self.config.proximity_cost * near
        for inflate in self.inflations():
            grid = self.blocked(inflate)
            if self.config.goal_free and grid[goal]:
                grid = self._goal_cleared(grid, inflate)
            path = astar(grid, start, goal, costs)
            if path is not None:
                self._no_path = False
                return np.array([self._world(i, j) for i, j in path[1:]] + [self._goal_w])
        self._no_path = True
        return self._goal_w[None].copy()  # no path on the map: head for the goal

    def _goal_cleared(self, grid: np.ndarray, inflate: float) -> np.ndarray:
        """``grid`` with the cells within ``inflate`` of the goal unblocked (``goal_free``)."""
        r = self.config.map_resolution
        gi, gj = self._cell(self._goal_w)
        k = int(math.ceil(inflate / r))
        ii, jj = np.mgrid[-k : k + 1, -k : k + 1]
        near = np.hypot(ii, jj) * r <= inflate
        i, j = (ii[near] + gi), (jj[near] + gj)
        inside = (i >= 0) & (i < grid.shape[0]) & (j >= 0) & (j < grid.shape[1])
        grid = grid.copy()
        grid[i[inside], j[inside]] = False
        return grid

    def inflations(self) -> tuple[float, float, float]:
        """The obstacle growths a plan is tried with, in turn: the robot's radius plus
        ``clearance``, the radius alone, half of the first."""
        return (self.inflate, self.inflate - self.config.clearance, 0.5 * self.inflate)

    def _current_path(self) -> np.ndarray:
        """The path still ahead: the last plan from the point nearest the robot on, replanned
        when the map now blocks it, when the robot strayed from it, and every ``replan_every``
        steps (A* over the whole map each step cost more than rendering)."""
        path = self.path_w
        self._since_plan += 1
        if self._no_path and self._since_plan < self.config.replan_every:
            return path  # the goal itself, until the next replan: no full search every step
        if len(path) and self._since_plan < self.config.replan_every:
            near = int(np.argmin(np.linalg.norm(path - self._pos, axis=1)))
            rest = path[near:]
            if np.linalg.norm(rest[0] - self._pos) < 2 * self.config.map_resolution:
                cells = np.array([self._cell(p) for p in rest[:-1]], int).reshape(-1, 2)
                if not self.blocked()[cells[:, 0], cells[:, 1]].any():
                    return rest
        self._since_plan = 0
        return self._plan()

    def _clearance(self, p: np.ndarray, reach: float = 1.0) -> float:
        """Distance from ``p`` (m) to the nearest obstacle point of the map, up to ``reach``:
        to the centre of the nearest fine cell that an obstacle point hit in an obstacle cell
        (so it is as far from the surface as a quarter cell's diagonal at most)."""
        r = self.config.map_resolution
        i, j = self._cell(p)
        k = int(math.ceil(reach / r))
        i0, j0 = max(i - k, 0), max(j - k, 0)
        occupied = self._occupied[i0 : i + k + 1, j0 : j + k + 1]
        if not occupied.any():
            return reach
        gate = np.repeat(np.repeat(occupied, FINE, 0), FINE, 1)
        window = self._points[i0 * FINE : (i + k + 1) * FINE, j0 * FINE : (j + k + 1) * FINE]
        cells = np.argwhere(window[: gate.shape[0], : gate.shape[1]] & gate)
        if len(cells) == 0:
            return reach
        f = r / FINE
        x = self._x0 + (cells[:, 1] + j0 * FINE + 0.5) * f
        y = self._y0 + (cells[:, 0] + i0 * FINE + 0.5) * f
        return float(min(reach, np.hypot(x - p[0], y - p[1]).min()))

    def _segment_free(self, a: np.ndarray, b: np.ndarray, hard: np.ndarray) -> bool:
        """Whether the straight segment ``a``-``b`` (m) stays off the ``hard`` cells."""
        n = max(2, int(np.linalg.norm(b - a) / (0.5 * self.config.map_resolution)) + 1)
        for t in np.linspace(0.0, 1.0, n)[1:]:
            i, j = self._cell(a + t * (b - a))
            h, w = hard.shape
            if 0 <= i < h and 0 <= j < w and hard[i, j]:
                return False
        return True

    def _target(self, hard: np.ndarray) -> np.ndarray:
        """The path point to steer at: the farthest within ``path_lookahead`` that a straight
        line from the robot reaches off the ``hard`` cells, else the first at least
        ``min_target`` away (a nearer one gives no heading to steer by: the estimated position
        moves by rounding as the robot turns, and the nearest point with it)."""
        cfg = self.config
        gaps = np.linalg.norm(self.path_w - self._pos, axis=1)
        far = np.flatnonzero(gaps >= cfg.min_target)
        first = int(far[0]) if len(far) else len(self.path_w) - 1
        target = self.path_w[first]
        for k in range(first, len(self.path_w)):
            if gaps[k] > max(cfg.path_lookahead, gaps[first]):
                break
            if self._segment_free(self._pos, self.path_w[k], hard):
                target = self.path_w[k]
        return target

    def refuses(self, speed: float, heading: float | None = None) -> bool:
        """Whether the step check refuses a forward step of ``speed`` (times the step length)
        from the pose of the last :meth:`observe`, straight ahead or toward ``heading`` (rad,
        map frame): along the straight step the robot would come nearer to a mapped obstacle
        point (:meth:`_clearance`) than its radius plus ``step_margin``, and nearer than it
        is now."""
        from envs.nav_world import ROBOT_RADIUS

        if speed <= 0:
            return False
        yaw = self._yaw if heading is None else heading
        heading = np.array([math.cos(yaw), math.sin(yaw)])
        step = speed * self._sensor.step_forward
        # After `held_steps` refusals in a row (a gap that is narrow for the margin), half of it.
        margin = self.config.step_margin
        need = ROBOT_RADIUS + (0.5 * margin if self._held >= self.config.held_steps else margin)
        if self._clearance_here is None:  # once per step, not once per heading tried
            self._clearance_here = self._clearance(self._pos)
        now = self._clearance_here
        r = self.config.map_resolution
        for t in np.linspace(0.0, step, max(2, int(math.ceil(step / (0.5 * r))) + 1))[1:]:
            c = self._clearance(self._pos + t * heading)
            if c < need and c < now:
                return True
        return False

    def waypoint_and_action(self, dist: float) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`waypoint` and the action the planner would take now, ``dist`` metres from
        the goal, from one steering step (one replan count, as the planner driving itself):
        the residual waypoint's observation and base action."""
        d, error = self._steer()
        waypoint = np.array([np.linalg.norm(d), error], np.float32)
        return waypoint, self._drive(dist, (d, error))

    def _drive(self, dist: float, steer: tuple[np.ndarray, float] | None = None) -> np.ndarray:
        cfg = self.config
        d, error = self._steer() if steer is None else steer
        turn = float(np.clip(error / self._sensor.step_turn, -1.0, 1.0))
        # Success needs the centre within success_distance: no need to go all the way.
        need = max(dist - 0.5 * self.success_distance, 0.0)
        speed = min(
            1.0, need / self._sensor.step_forward, np.linalg.norm(d) / self._sensor.step_forward
        )
        escape, self._escape_heading = self._escape_heading, None
        if escape is not None:  # turned to an escape heading last step: drive it now
            delta = math.remainder(escape - self._yaw, 2 * math.pi)
            if abs(delta) <= 0.5 * self._sensor.step_turn and not self.refuses(speed, escape):
                return self._arc(speed, delta)
        if abs(error) > cfg.turn_in_place:
            return np.array([0.0, turn], np.float32)
        # Never drive nearer to a mapped obstacle than the step check allows: steer around it.
        forward = speed * math.cos(error) ** 2
        if self.refuses(forward):
            self._held += 1
            return self._escape(speed, error, turn)
        if forward > 0:
            self._held = 0
        return np.array([forward, turn], np.float32)

    def shield(self, action, steer: bool = True) -> np.ndarray:
        """``action`` (forward, turn) as the step check lets it be driven from the pose of the
        last :meth:`observe`: backwards (blind: the camera looks ahead) becomes a turn on the
        spot; a forward step that :meth:`refuses` is steered, with ``steer``, to the allowed
        heading nearest the one ``action`` asks for (the chord of its arc) as :meth:`_escape`
        steers the planner's own refused steps — an arc, or a turn on the spot toward it, a
        full one where no heading within a quarter turn is allowed — and without it is driven
        as a turn on the spot with the action's own turn (where that turn is small, the robot
        stands at the wall until the episode's time runs out)."""
        forward, turn = (float(a) for a in np.clip(np.asarray(action, np.float32), -1, 1))
        if forward < 0:
            return np.array([0.0, turn], np.float32)
        if not self.refuses(forward):
            if steer and forward > 0:
                self._held = 0
            return np.array([forward, turn], np.float32)
        if not steer:  # as the first shield did (no relaxed margin either)
            return np.array([0.0, turn], np.float32)
        self._held += 1  # `held_steps` refusals in a row: the margin halves, as the planner's
        step = self._escape(forward, 0.5 * turn * self._sensor.step_turn, turn)
        self._escape_heading = None  # the policy, not the planner, drives the next step
        return step

    def _arc(self, speed: float, delta: float) -> np.ndarray:
        """A step of ``speed`` whose chord points ``delta`` (rad) off the heading: an arc that
        turns by twice that (``|delta|`` at most half a turn step)."""
        return np.array([speed, 2.0 * delta / self._sensor.step_turn], np.float32)

    def _escape(self, speed: float, error: float, turn: float) -> np.ndarray:
        """The step where the one toward the target (``error`` off the heading) is refused:
        toward the heading nearest the target's, within a quarter turn either side, whose step
        the check allows: along an arc when it is within half a turn step, else turned to on
        the spot and driven the next step (the target would turn the robot back before it
        drove, and the two would take turns for ever); with none, a turn toward the target."""
        step_turn = self._sensor.step_turn
        for delta in sorted(
            np.linspace(-0.5 * math.pi, 0.5 * math.pi, 33), key=lambda a: abs(a - error)
        ):
            if self.refuses(speed, self._yaw + delta):
                continue
            if abs(delta) <= 0.5 * step_turn:
                return self._arc(speed, float(delta))
            self._escape_heading = self._yaw + float(delta)
            return np.array([0.0, float(np.clip(delta / step_turn, -1.0, 1.0))], np.float32)
        return np.array([0.0, turn if abs(turn) > 0.1 else math.copysign(1.0, turn)], np.float32)
