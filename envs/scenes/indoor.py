"""The NYUv2-like ``indoor`` scene: a grid of rooms with textured walls, floor and ceiling,
doorways between neighbouring rooms, and furniture (boxes, tables, shelves, cylinders)."""

from __future__ import annotations

import numpy as np

from envs.scenes.builder import SceneBuilder

WALL_T = 0.15  # wall thickness, metres
#: Each room's ceiling light and the ambient light: bright enough that a wall's texture has
#: contrast in the rendered image (at 0.35 and 0.35 the frames averaged 0.23 of full scale).
ROOM_LIGHT = 0.8
AMBIENT = 0.5


def _wall_kind(drawn: str) -> str:
    """The texture for a wall drawn as ``noise``, ``bricks`` or ``tiles`` (the draw keeps the
    layout stream as it was): painted walls get ``plaster``, whose fine grain gives the
    photometric loss something to match on a plain wall."""
    return "plaster" if drawn == "noise" else drawn


DOOR_HEIGHT = 2.1


def _wall_with_door(
    b: SceneBuilder,
    a: float,
    b_: float,
    fixed: float,
    axis: int,
    height: float,
    door: tuple[float, float] | None,
    mat: str,
) -> None:
    """A wall from ``a`` to ``b_`` along ``axis`` (0: x, 1: y) at ``fixed`` on the other axis,
    with an optional doorway ``(centre, width)`` along the wall."""
    pieces = (
        [(a, b_)] if door is None else [(a, door[0] - door[1] / 2), (door[0] + door[1] / 2, b_)]
    )
    for lo, hi in pieces:
        if hi - lo < 1e-3:
            continue
        c, half = (lo + hi) / 2, (hi - lo) / 2
        pos = [c, fixed, height / 2] if axis == 0 else [fixed, c, height / 2]
        size = [half, WALL_T / 2, height / 2] if axis == 0 else [WALL_T / 2, half, height / 2]
        b.box(pos, size, 0.0, mat)
    if door is not None:  # lintel above the doorway
        c, half = door[0], door[1] / 2
        zc, zh = (DOOR_HEIGHT + height) / 2, (height - DOOR_HEIGHT) / 2
        pos = [c, fixed, zc] if axis == 0 else [fixed, c, zc]
        size = [half, WALL_T / 2, zh] if axis == 0 else [WALL_T / 2, half, zh]
        b.box(pos, size, 0.0, mat)


def _furniture(b: SceneBuilder, x: float, y: float, yaw: float, kind: str, mats: dict) -> float:
    """Place one item at ``(x, y)``; returns its footprint radius."""
    rng = b.rng
    c, s = np.cos(yaw), np.sin(yaw)

    def at(dx, dy, z):
        return [x + c * dx - s * dy, y + s * dx + c * dy, z]

    if kind == "box":
        sx, sy, sz = rng.uniform(0.3, 0.7), rng.uniform(0.3, 0.6), rng.uniform(0.25, 0.6)
        b.box([x, y, sz], [sx, sy, sz], yaw, mats["box"])
        return float(np.hypot(sx, sy))
    if kind == "table":
        sx, sy, h = rng.uniform(0.4, 0.9), rng.uniform(0.35, 0.6), rng.uniform(0.7, 0.8)
        b.box([x, y, h - 0.025], [sx, sy, 0.025], yaw, mats["wood"])
        for dx in (-sx + 0.05, sx - 0.05):
            for dy in (-sy + 0.05, sy - 0.05):
                b.box(at(dx, dy, (h - 0.05) / 2), [0.03, 0.03, (h - 0.05) / 2], yaw, mats["wood"])
        return float(np.hypot(sx, sy))
    if kind == "shelf":
        sx, sy, h = rng.uniform(0.4, 0.8), rng.uniform(0.15, 0.25), rng.uniform(1.2, 2.0)
        for side in (-1, 1):
            b.box(at(side * sx, 0, h / 2), [0.02, sy, h / 2], yaw, mats["wood"])
        n = int(rng.integers(3, 6))
        for k in range(n + 1):
            b.box(at(0, 0, 0.02 + k * (h - 0.04) / n), [sx, sy, 0.02], yaw, mats["wood"])
        for k in range(n):  # books: a coloured block on some shelves
            if rng.random() < 0.7:
                w = rng.uniform(0.2, sx)
                b.box(
                    at(rng.uniform(-sx + w, sx - w), 0, 0.04 + k * (h - 0.04) / n + 0.1),
                    [w, sy * 0.8, 0.1],
                    yaw,
                    mats["books"],
                )
        b.box(at(0, -sy + 0.01, h / 2), [sx, 0.01, h / 2], yaw, mats["wood"])  # back panel
        return float(np.hypot(sx, sy))
    # cylinder: a bin, a stool or a column
    r, h = rng.uniform(0.15, 0.35), rng.uniform(0.4, 1.2)
    b.cylinder([x, y, h / 2], r, h / 2, mats["cyl"])
    return float(r)


def build_indoor(b: SceneBuilder, config, light_jitter: float) -> dict:
    """Populate ``b`` with a grid of rooms. Returns the layout: room rectangles, doorways and
    the floor bounds, for trajectories and navigation."""
    rng = b.rng
    nx, ny = config.rooms if config.rooms is not None else (int(rng.integers(2, 4)), 2)
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(3.5, 6.0, nx))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(3.5, 6.0, ny))])
    height = rng.uniform(2.5, 3.0)
    floor = b.material(str(rng.choice(["wood", "tiles"])), repeat=(0.6, 0.6))
    ceiling = b.material("plaster", repeat=(0.5, 0.5), color=(0.9, 0.9, 0.88))
    wall_mats = [
        b.material(
            _wall_kind(str(rng.choice(["noise", "bricks", "tiles"]))),
            repeat=(0.5, 0.5),
            color=tuple(rng.uniform(0.5, 0.95, 3)),
        )
        for _ in range(nx * ny)
    ]
    mats = {
        "wood": b.material("wood", repeat=(2, 2)),
        "box": b.material("plaster", repeat=(2, 2), color=tuple(rng.uniform(0.3, 0.9, 3))),
        "cyl": b.material("plaster", repeat=(3, 3), color=tuple(rng.uniform(0.3, 0.9, 3))),
        "books": b.material("tiles", repeat=(4, 4), color=tuple(rng.uniform(0.3, 0.9, 3))),
    }
    W, H = xs[-1], ys[-1]
    b.box([W / 2, H / 2, -0.05], [W / 2 + WALL_T, H / 2 + WALL_T, 0.05], 0.0, floor)
    b.box([W / 2, H / 2, height + 0.05], [W / 2 + WALL_T, H / 2 + WALL_T, 0.05], 0.0, ceiling)

    doors: list[tuple[float, float, int, float]] = []  # (x, y, axis, width)
    # Walls along x (constant y), then along y (constant x); inner ones get a doorway per room.
    for j, yw in enumerate(ys):
        for i in range(nx):
            door = None
            if 0 < j < ny:
                w = rng.uniform(0.9, 1.3)
                door = (rng.uniform(xs[i] + 0.4 + w / 2, xs[i + 1] - 0.4 - w / 2), w)
                doors.append((door[0], yw, 0, w))
            _wall_with_door(
                b,
                xs[i] - WALL_T / 2,
                xs[i + 1] + WALL_T / 2,
                yw,
                0,
                height,
                door,
                wall_mats[min(j, ny - 1) * nx + i],
            )
    for i, xw in enumerate(xs):
        for j in range(ny):
            door = None
            if 0 < i < nx:
                w = rng.uniform(0.9, 1.3)
                door = (rng.uniform(ys[j] + 0.4 + w / 2, ys[j + 1] - 0.4 - w / 2), w)
                doors.append((xw, door[0], 1, w))
            _wall_with_door(
                b,
                ys[j] - WALL_T / 2,
                ys[j + 1] + WALL_T / 2,
                xw,
                1,
                height,
                door,
                wall_mats[j * nx + min(i, nx - 1)],
            )

    rooms = [(xs[i], ys[j], xs[i + 1], ys[j + 1]) for j in range(ny) for i in range(nx)]
    for x0, y0, x1, y1 in rooms:
        # Ceiling light per room.
        b.point_light(
            [(x0 + x1) / 2, (y0 + y1) / 2, height - 0.3],
            diffuse=ROOM_LIGHT * (1 + light_jitter * rng.uniform(-1, 1)),
            shadows=config.shadows,
        )
        placed: list[tuple[float, float, float]] = []
        for _ in range(int(rng.integers(2, 6))):
            kind = str(rng.choice(["box", "table", "shelf", "cylinder"]))
            for _attempt in range(20):
                x, y = rng.uniform(x0 + 0.7, x1 - 0.7), rng.uniform(y0 + 0.7, y1 - 0.7)
                near_door = any(np.hypot(x - dx, y - dy) < 1.3 for dx, dy, _, _ in doors)
                clash = any(np.hypot(x - px, y - py) < pr + 1.3 for px, py, pr in placed)
                if not (near_door or clash):
                    break
            else:
                continue
            r = _furniture(b, x, y, rng.uniform(0, np.pi), kind, mats)
            placed.append((x, y, r))
    b.headlight(ambient=AMBIENT * (1 + light_jitter * rng.uniform(-1, 1)), diffuse=0.0)
    return {
        "rooms": rooms,
        "doors": doors,
        "bounds": (0.0, 0.0, float(W), float(H)),
        "height": float(height),
    }
