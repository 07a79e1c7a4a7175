"""The KITTI-like ``street`` scene: a gently curving road with lane markings, kerbs and
sidewalks, façades of varied height, width and setback, parked cars, poles, trees and sky."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from envs.scenes.builder import GEOM, SceneBuilder, yaw_quat

ROAD_HALF_WIDTH = 6.0  # two 3.5 m lanes plus a parking strip each side
SIDEWALK_WIDTH = 3.5
KERB_HEIGHT = 0.15
LANE_OFFSET = 1.75  # lane centres at +-1.75 m from the centreline
SEGMENT = 4.0  # road segment length, metres


class Centreline:
    """A smooth planar curve, parameterised by arc length ``s`` (metres), starting at the
    origin heading along +x. Heading is a sum of two slow sinusoids (gentle curves)."""

    def __init__(self, rng: np.random.Generator, start: float, end: float, step: float = 0.5):
        amp = rng.uniform(0.0, 0.10, 2)
        period = rng.uniform(150.0, 400.0, 2)
        phase = rng.uniform(0, 2 * math.pi, 2)
        self.s = np.arange(start, end + step, step)
        heading = sum(
            a * (np.sin(2 * math.pi * self.s / p + f) - math.sin(f))
            for a, p, f in zip(amp, period, phase, strict=True)
        )
        self.heading = np.asarray(heading, dtype=np.float64)
        # Integrate the heading from s = 0 (trapezoidal), both directions.
        ds = np.diff(self.s)
        c = np.cos(self.heading)
        sn = np.sin(self.heading)
        x = np.concatenate([[0.0], np.cumsum(0.5 * (c[1:] + c[:-1]) * ds)])
        y = np.concatenate([[0.0], np.cumsum(0.5 * (sn[1:] + sn[:-1]) * ds)])
        i0 = int(np.argmin(np.abs(self.s)))
        self.x, self.y = x - x[i0], y - y[i0]

    def at(self, s, lateral=0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x, y, heading)`` at arc length ``s``, offset ``lateral`` metres to the left."""
        x = np.interp(s, self.s, self.x)
        y = np.interp(s, self.s, self.y)
        h = np.interp(s, self.s, self.heading)
        return x - np.sin(h) * lateral, y + np.cos(h) * lateral, h


def _car(
    b: SceneBuilder, x: float, y: float, yaw: float, paint: str, glass: str, tyre: str
) -> None:
    """A parked car of about 4.3 x 1.8 x 1.5 m: body, cabin with dark glass, four wheels."""
    c, s = math.cos(yaw), math.sin(yaw)

    def at(dx, dy, z):
        return [x + c * dx - s * dy, y + s * dx + c * dy, z]

    length, width = b.rng.uniform(3.9, 4.7), b.rng.uniform(1.7, 1.9)
    b.box(at(0, 0, 0.65), [length / 2, width / 2, 0.35], yaw, paint)
    b.box(at(-0.2, 0, 1.22), [length * 0.3, width / 2 - 0.08, 0.25], yaw, glass)
    wheel_quat = yaw_quat(yaw)
    # A cylinder's axis is its local z: roll it onto the car's lateral axis.
    q = np.zeros(4)
    mujoco.mju_mulQuat(
        q, np.asarray(wheel_quat), np.array([math.cos(math.pi / 4), math.sin(math.pi / 4), 0, 0])
    )
    for dx in (-length * 0.32, length * 0.32):
        for dy in (-width / 2 + 0.05, width / 2 - 0.05):
            b.geom(
                GEOM.mjGEOM_CYLINDER, at(dx, dy, 0.33), [0.33, 0.11], material=tyre, quat=q.tolist()
            )


def _road(b: SceneBuilder, line: Centreline, length: float) -> None:
    """The road along ``line``: ground, asphalt, sidewalks and kerbs, lane markings."""
    rng = b.rng
    asphalt = b.material("asphalt", repeat=(0.25, 0.25), color=(0.3, 0.3, 0.32))
    paving = b.material(
        str(rng.choice(["tiles", "noise"])), repeat=(0.5, 0.5), color=(0.62, 0.6, 0.57)
    )
    kerb = b.material("noise", repeat=(1.0, 1.0), color=(0.7, 0.7, 0.68))
    grass = b.material("foliage", repeat=(0.2, 0.2), color=(0.3, 0.42, 0.2))
    paint = b.flat_material([0.92, 0.92, 0.88, 1.0])
    # Ground everywhere, a little below the road.
    b.geom(GEOM.mjGEOM_PLANE, [0, 0, -0.02], [length + 200, length + 200, 0.1], material=grass)

    s_values = np.arange(-40.0, length + 40.0, SEGMENT)
    side_off = ROAD_HALF_WIDTH + SIDEWALK_WIDTH / 2
    for s0 in s_values:
        x, y, h = line.at(s0 + SEGMENT / 2)
        # Segments overlap by 0.3 m so that curves leave no gaps.
        b.box([x, y, -0.05], [SEGMENT / 2 + 0.3, ROAD_HALF_WIDTH, 0.05], h, asphalt)
        for side in (-1, 1):
            xs, ys, _ = line.at(s0 + SEGMENT / 2, side * side_off)
            b.box(
                [xs, ys, KERB_HEIGHT / 2],
                [SEGMENT / 2 + 0.3, SIDEWALK_WIDTH / 2, KERB_HEIGHT / 2],
                h,
                paving,
            )
            xk, yk, _ = line.at(s0 + SEGMENT / 2, side * (ROAD_HALF_WIDTH + 0.1))
            b.box(
                [xk, yk, KERB_HEIGHT / 2 + 0.005],
                [SEGMENT / 2 + 0.3, 0.1, KERB_HEIGHT / 2 + 0.005],
                h,
                kerb,
            )
        # Dashed centre line: a 3 m dash every 12 m; solid edge lines near the parking strip.
        if (s0 // SEGMENT) % 3 == 0:
            xd, yd, _ = line.at(s0 + 1.5)
            b.box([xd, yd, 0.004], [1.5, 0.07, 0.004], h, paint)
        for side in (-1, 1):
            xe, ye, _ = line.at(s0 + SEGMENT / 2, side * (LANE_OFFSET * 2 + 0.1))
            b.box([xe, ye, 0.004], [SEGMENT / 2 + 0.05, 0.06, 0.004], h, paint)


def _buildings(b: SceneBuilder, line: Centreline, length: float) -> None:
    """A row of buildings, with windows facing the road, behind each sidewalk."""
    rng = b.rng
    facade_kinds = ["bricks", "noise", "tiles", "bricks"]
    facade_colors = [
        (0.62, 0.3, 0.22),
        (0.8, 0.75, 0.65),
        (0.7, 0.7, 0.72),
        (0.55, 0.45, 0.35),
        (0.85, 0.82, 0.7),
    ]
    window = b.flat_material([0.12, 0.14, 0.18, 1.0], specular=0.6)
    for side in (-1, 1):
        s = -40.0 + rng.uniform(0, 8)
        while s < length + 40:
            width = rng.uniform(8.0, 20.0)
            depth_ = rng.uniform(8.0, 15.0)
            height = rng.uniform(5.0, 20.0)
            setback = rng.uniform(0.0, 4.0)
            off = ROAD_HALF_WIDTH + SIDEWALK_WIDTH + setback + depth_ / 2
            x, y, h = line.at(s + width / 2, side * off)
            kind = str(rng.choice(facade_kinds))
            color = facade_colors[int(rng.integers(len(facade_colors)))]
            mat = b.material(kind, repeat=(0.3, 0.3), color=color)
            b.box([x, y, height / 2], [width / 2, depth_ / 2, height / 2], h, mat)
            # A row of windows per storey on the façade facing the road (a few geoms each).
            storeys = int(height // 3.2)
            if storeys >= 1 and rng.random() < 0.8:
                n_win = max(1, int(width // 3.0))
                for k in range(min(storeys, 5)):
                    xw, yw, _ = line.at(s + width / 2, side * (off - depth_ / 2 - 0.02))
                    b.box(
                        [xw, yw, 1.6 + 3.2 * k],
                        [width / 2 - 0.8, 0.05, 0.55],
                        h,
                        window if n_win > 1 else mat,
                    )
            s += width + rng.uniform(0.0, 5.0)


def _parked_cars(b: SceneBuilder, line: Centreline, length: float) -> None:
    """Parked cars in the parking strips, with gaps."""
    rng = b.rng
    glass = b.flat_material([0.08, 0.1, 0.12, 1.0], specular=0.7)
    tyre = b.flat_material([0.05, 0.05, 0.05, 1.0], specular=0.05)
    for side in (-1, 1):
        s = -30.0 + rng.uniform(0, 10)
        while s < length + 30:
            if rng.random() < 0.6:
                x, y, h = line.at(s, side * (ROAD_HALF_WIDTH - 1.2))
                paint_mat = b.material("car_paint", repeat=(1, 1), uniform=False)
                _car(b, x, y, h + (math.pi if rng.random() < 0.2 else 0.0), paint_mat, glass, tyre)
            s += rng.uniform(5.5, 12.0)


def _poles_and_trees(b: SceneBuilder, line: Centreline, length: float) -> None:
    """Poles and trees on the sidewalks."""
    rng = b.rng
    pole = b.material("noise", repeat=(2, 2), color=(0.45, 0.45, 0.47))
    bark = b.material("wood", repeat=(1, 1), color=(0.35, 0.25, 0.18))
    leaves = [b.material("foliage", repeat=(0.5, 0.5)) for _ in range(2)]
    for side in (-1, 1):
        s = -30.0 + rng.uniform(0, 10)
        while s < length + 30:
            x, y, _ = line.at(s, side * (ROAD_HALF_WIDTH + 0.6))
            if rng.random() < 0.5:
                ph = rng.uniform(4.0, 7.0)
                b.cylinder([x, y, KERB_HEIGHT + ph / 2], rng.uniform(0.06, 0.12), ph / 2, pole)
            else:
                th = rng.uniform(1.5, 3.0)
                b.cylinder([x, y, KERB_HEIGHT + th / 2], rng.uniform(0.12, 0.25), th / 2, bark)
                r = rng.uniform(1.0, 2.2)
                b.sphere([x, y, KERB_HEIGHT + th + r * 0.8], r, leaves[int(rng.integers(2))])
            s += rng.uniform(8.0, 25.0)


def build_street(b: SceneBuilder, length: float, color_jitter: float) -> dict:
    """Populate ``b`` with a street of ``length`` metres. Returns the layout
    (the centreline, for trajectories and navigation)."""
    rng = b.rng
    line = Centreline(rng, -40.0, length + 40.0)
    _road(b, line, length)
    _buildings(b, line, length)
    _parked_cars(b, line, length)
    _poles_and_trees(b, line, length)
    return {"centreline": line, "road_half_width": ROAD_HALF_WIDTH, "lane_offset": LANE_OFFSET}
