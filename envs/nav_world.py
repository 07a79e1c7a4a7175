"""The navigation world behind the PointNav environment: a procedural scene with the
differential-drive robot in place of the dataset camera rig, its free space for the robot on an
occupancy grid, kinematic motion with collision checks, and shortest-path distances to a goal.

The robot is moved kinematically: each step sets its free joint to the integrated unicycle
pose, in sub-steps of at most ``MAX_SUBSTEP_M`` / ``MAX_SUBSTEP_RAD``, and stops at the last
sub-step whose centre keeps the robot's disc clear of the scene's geometry (a clearance field on
a fine grid, ``collision_resolution``). That is deterministic, costs one ``mj_kinematics`` per
step, and cannot tunnel or tip over; the test is conservative by at most two fine cells, so a
pose it calls free has no contact between the robot and the scene
(``tests/envs/test_pointnav.py`` checks this against MuJoCo's collision detection).

The coarser occupancy grid (``grid_resolution``, obstacles grown by the radius plus half a cell:
:attr:`NavWorld.free_space`) is where starts and goals are drawn and shortest paths measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from envs.occupancy import OccupancyGrid, distance_field, occupancy_from_model
from envs.robot import MAX_WHEEL_SPEED, PREFIX, WHEEL_RADIUS, WHEEL_SEPARATION, add_robot
from envs.scenes import Scene, SceneConfig, build_scene
from envs.scenes.builder import SceneBuilder

#: Radius of a disc that holds the robot's footprint (chassis corners at 0.20 x 0.14 m,
#: wheels out to 0.19 m), metres.
ROBOT_RADIUS = 0.25
#: Longest straight sub-step between collision checks, metres (half a default grid cell).
MAX_SUBSTEP_M = 0.05
#: Largest rotation per sub-step, radians.
MAX_SUBSTEP_RAD = 0.1
#: Fastest body speed the wheels allow, m/s.
MAX_BODY_SPEED = MAX_WHEEL_SPEED * WHEEL_RADIUS
#: Geoms lower than this (floor, road, lane paint) are ground, not obstacles, metres.
GROUND_TOP = 0.05


@dataclass(frozen=True)
class Pose2D:
    """The robot's ground pose: position ``(x, y)`` in metres, heading ``yaw`` in radians
    (counter-clockwise from world +x)."""

    x: float
    y: float
    yaw: float

    @property
    def xy(self) -> np.ndarray:
        return np.array([self.x, self.y])


def wrap_angle(a: float) -> float:
    """``a`` wrapped to ``[-pi, pi)``."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def body_velocity(forward: float, turn: float) -> tuple[float, float]:
    """The body speed (m/s) and turn rate (rad/s) the wheels deliver for a commanded
    ``forward`` and ``turn``, after clipping each wheel to its actuator range."""
    wl = (forward - turn * WHEEL_SEPARATION / 2) / WHEEL_RADIUS
    wr = (forward + turn * WHEEL_SEPARATION / 2) / WHEEL_RADIUS
    wl, wr = np.clip([wl, wr], -MAX_WHEEL_SPEED, MAX_WHEEL_SPEED)
    return float(WHEEL_RADIUS * (wl + wr) / 2), float(WHEEL_RADIUS * (wr - wl) / WHEEL_SEPARATION)


#: The street props' colours and, with ``textured_props``, the texture painted in that colour
#: (``envs.textures``) and its repeats per metre: traffic cones and barrels are worn
#: paint, crates wood, the barriers plaster.
PROP_LOOKS = {
    "cone": ((0.95, 0.45, 0.08), "plaster", 3.0),
    "barrel": ((0.85, 0.2, 0.15), "plaster", 3.0),
    "crate": ((0.55, 0.42, 0.25), "wood", 2.0),
    "barrier": ((0.9, 0.9, 0.9), "plaster", 2.0),
}


def _add_street_props(
    spec: mujoco.MjSpec,
    layout: dict,
    length: float,
    count: int,
    seed: int,
    textured: bool = False,
    texture_size: int = 128,
) -> None:
    """Obstacles on the road of a street scene: cones, barrels and crates in the lanes, and a
    barrier across the road at each end of the segment ``s = 0 .. length``; in flat colours,
    or with ``textured`` painted with procedural textures of those colours (the same geometry:
    the textures come from their own random stream)."""
    rng = np.random.default_rng([seed, 6])
    line, half = layout["centreline"], layout["road_half_width"]
    builder = SceneBuilder(
        rng=rng, tex_rng=np.random.default_rng([seed, 7]), name=spec.modelname,
        texture_size=texture_size, spec=spec, prefix="nav_",
    )  # fmt: skip
    mats = {
        name: builder.material(kind, repeat=(per_metre, per_metre), color=color, specular=0.2)
        if textured
        else builder.flat_material([*color, 1.0], specular=0.2)
        for name, (color, kind, per_metre) in PROP_LOOKS.items()
    }
    box, cylinder = mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_CYLINDER
    for s_end in (0.0, length):
        x, y, h = line.at(s_end)
        builder.geom(box, [float(x), float(y), 0.5], [0.15, half + 0.3, 0.5], h, mats["barrier"])
    for _ in range(count):
        s = rng.uniform(2.0, length - 2.0)
        lateral = rng.uniform(-half + 2.5, half - 2.5)  # clear of the parking strips
        x, y, h = line.at(s, lateral)
        kind = rng.choice(["cone", "barrel", "crate"])
        if kind == "crate":
            a, b, c = rng.uniform(0.25, 0.5, 3)
            builder.geom(box, [float(x), float(y), c], [a, b, c], h, mats["crate"])
        else:
            r, hh = (0.18, 0.35) if kind == "cone" else (0.3, 0.45)
            builder.geom(cylinder, [float(x), float(y), hh], [r, hh], 0.0, mats[str(kind)])
    spec.assets = {**spec.assets, **builder.assets}


def _street_bounds(layout: dict, length: float, margin: float) -> tuple[float, float, float, float]:
    line = layout["centreline"]
    s = np.linspace(-1.0, length + 1.0, 64)
    pts = np.concatenate([np.stack(line.at(s, side * margin)[:2], 1) for side in (-1, 1)])
    (x0, y0), (x1, y1) = pts.min(0), pts.max(0)
    return float(x0), float(y0), float(x1), float(y1)


class NavWorld:
    """One scene with the robot in it, ready for navigation.

    Args:
        scene: ``"indoor"`` or ``"street"``.
        seed: the scene seed (layout, textures, lights, props).
        texture_size: side of the generated textures, pixels.
        grid_resolution: cell size of the occupancy grid, metres.
        street_length: length of the street segment the robot may use, metres.
        street_obstacles: cones, barrels and crates placed in the street's lanes.
        textured_props: paint the street's props with textures instead of flat colours.
        rooms: indoor room grid ``(nx, ny)``; None draws it from the seed.
        collision_resolution: cell of the clearance field that collisions are tested on,
            metres; 0 tests them on :attr:`free_space` instead, which takes up to about
            0.15 m more room than the geometry (the behaviour before the field existed).
    """

    def __init__(
        self,
        scene: str,
        seed: int,
        *,
        texture_size: int = 128,
        grid_resolution: float = 0.1,
        street_length: float = 30.0,
        street_obstacles: int = 8,
        textured_props: bool = False,
        rooms: tuple[int, int] | None = None,
        collision_resolution: float = 0.02,
    ) -> None:
        if collision_resolution < 0:
            raise ValueError(f"collision_resolution must be >= 0, got {collision_resolution}")
        kwargs = {"length": street_length} if scene == "street" else {"rooms": rooms}
        config = SceneConfig(
            scene=scene,
            seed=seed,
            stereo=False,
            camera="robot",
            texture_size=texture_size,
            **kwargs,
        )
        self.scene: Scene = build_scene(config)
        spec = self.scene.spec
        # The dataset camera rig is not needed: the robot carries the cameras.
        spec.delete(spec.body("rig"))
        if scene == "street":
            _add_street_props(
                spec, self.scene.layout, street_length, street_obstacles, seed,
                textured=textured_props, texture_size=texture_size,
            )  # fmt: skip
        add_robot(spec, (0.0, 0.0, 0.0), 0.0, self.scene.rig)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)

        joint = self.model.joint(PREFIX + "root")
        self._qpos = int(joint.qposadr[0])
        self._wheels = [
            int(self.model.joint(PREFIX + w).qposadr[0]) for w in ("wheel_left", "wheel_right")
        ]
        self.robot_geoms = frozenset(
            g
            for g in range(self.model.ngeom)
            if self.model.body(self.model.geom_bodyid[g]).name.startswith(PREFIX)
        )
        robot_bodies = tuple(
            self.model.body(b).name
            for b in range(self.model.nbody)
            if self.model.body(b).name.startswith(PREFIX)
        )
        if scene == "street":
            bounds = _street_bounds(
                self.scene.layout, street_length, self.scene.layout["road_half_width"] + 2.0
            )
        else:
            x0, y0, x1, y1 = self.scene.layout["bounds"]
            bounds = (x0 - 0.3, y0 - 0.3, x1 + 0.3, y1 + 0.3)

        def draw(res: float) -> OccupancyGrid:  # everything between the ground and 2 m
            return occupancy_from_model(self.model, self.data, bounds, res=res,
                                        z_range=(GROUND_TOP, 2.0), exclude_bodies=robot_bodies)  # fmt: skip

        self.occupancy: OccupancyGrid = draw(grid_resolution)
        # Free space for the robot's centre: obstacles grown by the robot's radius plus half a
        # cell (a centre anywhere inside a free cell keeps the disc clear of what was drawn).
        self.free_space = self.occupancy.inflate(ROBOT_RADIUS + 0.5 * grid_resolution)
        self._collision: tuple[OccupancyGrid, np.ndarray] | None = None
        if collision_resolution > 0:
            fine = draw(collision_resolution)
            free = (~fine.occupied).astype(np.uint8)
            clearance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            self._collision = (fine, clearance.astype(np.float32) * collision_resolution)
        self.episode_area = self._episode_area(scene, street_length)
        self.pose = Pose2D(0.0, 0.0, 0.0)
        self._wheel_angles = np.zeros(2)

    def _episode_area(self, scene: str, street_length: float) -> np.ndarray:
        """Cells where starts and goals may lie: free cells, and on the street only the road
        between the barriers (not the yards behind the pavements)."""
        area = ~self.free_space.occupied
        if scene == "street":
            line, half = self.scene.layout["centreline"], self.scene.layout["road_half_width"]
            s = np.linspace(0.0, street_length, 128)
            left = np.stack(line.at(s, half)[:2], 1)
            right = np.stack(line.at(s, -half)[:2], 1)
            poly = np.concatenate([left, right[::-1]])
            g = self.free_space
            px = (poly - [g.x0, g.y0]) / g.res - 0.5
            road = np.zeros(area.shape, np.uint8)
            cv2.fillPoly(road, [np.round(px * 16).astype(np.int32)], 1, shift=4)
            area &= road > 0
        return area

    def obstacle_distance(self) -> np.ndarray:
        """Distance (m) from each cell centre of :attr:`free_space` to the nearest obstacle
        cell of :attr:`occupancy` (computed once per scene)."""
        if getattr(self, "_obstacle_distance", None) is None:
            free = (~self.occupancy.occupied).astype(np.uint8)
            d = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
            self._obstacle_distance = d * self.occupancy.res
        return self._obstacle_distance

    # ------------------------------------------------------------------------------------
    # Robot pose and motion

    def is_free(self, x: float, y: float) -> bool:
        """Whether the robot's centre may be at ``(x, y)`` without touching an obstacle: its
        fine cell's distance to the nearest drawn obstacle cell is at least the robot's radius
        plus one and a half cells (the most that the rounding of both to cell centres can hide;
        with ``collision_resolution=0``: whether the cell of :attr:`free_space` is free)."""
        if self._collision is None:
            return self.free_space.is_free(x, y)
        grid, clearance = self._collision
        i, j = grid.to_cell(x, y)
        return grid.inside(i, j) and clearance[i, j] >= ROBOT_RADIUS + 1.5 * grid.res

    def set_pose(self, pose: Pose2D) -> None:
        """Place the robot at ``pose`` and update the kinematics (camera poses included)."""
        self.pose = pose
        q = self.data.qpos
        a = self._qpos
        q[a : a + 3] = [pose.x, pose.y, 0.0]
        q[a + 3 : a + 7] = [math.cos(pose.yaw / 2), 0.0, 0.0, math.sin(pose.yaw / 2)]
        for adr, angle in zip(self._wheels, self._wheel_angles, strict=True):
            q[adr] = angle
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)  # camera poses are not part of kinematics

    def move(self, forward: float, turn: float) -> tuple[float, bool]:
        """Drive ``forward`` metres along an arc that turns by ``turn`` radians, stopping at the
        last collision-free sub-step. Returns ``(distance travelled, collided)``."""
        n = max(1, math.ceil(abs(forward) / MAX_SUBSTEP_M), math.ceil(abs(turn) / MAX_SUBSTEP_RAD))
        ds, dyaw = forward / n, turn / n
        x, y, yaw = self.pose.x, self.pose.y, self.pose.yaw
        travelled, collided = 0.0, False
        for _ in range(n):
            mid = yaw + dyaw / 2  # midpoint rule: exact for arcs to second order
            nx, ny = x + ds * math.cos(mid), y + ds * math.sin(mid)
            if ds != 0.0 and not self.is_free(nx, ny):
                collided = True
                break
            x, y, yaw = nx, ny, yaw + dyaw
            travelled += abs(ds)
        # Wheels roll with the motion: left = (s - turn * sep / 2) / r, right likewise.
        turned = yaw - self.pose.yaw
        signed = math.copysign(travelled, forward)
        self._wheel_angles += (
            np.array(
                [signed - turned * WHEEL_SEPARATION / 2, signed + turned * WHEEL_SEPARATION / 2]
            )
            / WHEEL_RADIUS
        )
        self.set_pose(Pose2D(x, y, wrap_angle(yaw)))
        return travelled, collided

    def robot_contacts(self) -> int:
        """Contacts between the robot and anything above the ground, by MuJoCo's collision
        detection at the current pose (a check on the grid, not used to drive)."""
        mujoco.mj_forward(self.model, self.data)
        n = 0
        for c in self.data.contact[: self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            if (g1 in self.robot_geoms) == (g2 in self.robot_geoms):
                continue
            other = g2 if g1 in self.robot_geoms else g1
            top = self.data.geom_xpos[other][2] + self._half_height(other)
            if top > GROUND_TOP and c.dist < 0:
                n += 1
        return n

    def _half_height(self, g: int) -> float:
        kind, size = self.model.geom_type[g], self.model.geom_size[g]
        R = self.data.geom_xmat[g].reshape(3, 3)
        if kind == mujoco.mjtGeom.mjGEOM_BOX:
            return float(np.abs(R[2]) @ size)
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            return 0.0
        return float(self.model.geom_rbound[g])


class GoalField:
    """Shortest-path distances to one goal over the robot's free space.

    ``distance(x, y)`` is continuous in the position: the smallest ``d(cell) + |p - centre|``
    over the 3 x 3 cells around ``p``, where ``d`` is the 8-connected grid distance, so that it
    decreases smoothly as the robot drives and equals the straight-line distance next to the
    goal (the goal lies on a cell centre)."""

    def __init__(self, free_space: OccupancyGrid, goal: tuple[float, float]) -> None:
        self.grid = free_space
        self.goal = (float(goal[0]), float(goal[1]))
        self.field = distance_field(free_space, self.goal)

    def distance(self, x: float, y: float) -> float:
        g = self.grid
        i, j = g.to_cell(x, y)
        best = math.inf
        h, w = self.field.shape
        for a in range(max(i - 1, 0), min(i + 2, h)):
            for b in range(max(j - 1, 0), min(j + 2, w)):
                d = self.field[a, b]
                if np.isfinite(d):
                    cx, cy = g.to_world(a, b)
                    best = min(best, d + math.hypot(x - cx, y - cy))
        if not np.isfinite(best):  # off the grid's reachable cells: fall back to a straight line
            best = math.hypot(x - self.goal[0], y - self.goal[1])
        return best
