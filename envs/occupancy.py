"""2-D occupancy grids of a scene and shortest paths on them.

Used to plan collision-free camera walks (dataset generator) and, by the navigation
environment, to check that a goal is reachable and to measure shortest-path distances.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

_SQRT2 = math.sqrt(2.0)


@dataclass
class OccupancyGrid:
    """``occupied[i, j]`` covers world ``x = x0 + (j + 0.5) * res``, ``y = y0 + (i + 0.5) * res``."""

    occupied: np.ndarray
    x0: float
    y0: float
    res: float

    def to_cell(self, x: float, y: float) -> tuple[int, int]:
        return int((y - self.y0) // self.res), int((x - self.x0) // self.res)

    def to_world(self, i: int, j: int) -> tuple[float, float]:
        return self.x0 + (j + 0.5) * self.res, self.y0 + (i + 0.5) * self.res

    def inside(self, i: int, j: int) -> bool:
        return 0 <= i < self.occupied.shape[0] and 0 <= j < self.occupied.shape[1]

    def is_free(self, x: float, y: float) -> bool:
        i, j = self.to_cell(x, y)
        return self.inside(i, j) and not self.occupied[i, j]

    def segments_blocked(self, starts: np.ndarray, end: tuple[float, float]) -> np.ndarray:
        """For each start ``(N, 2)`` (m), whether the straight segment from it to ``end`` meets
        an occupied cell or leaves the grid, sampled every quarter cell along its length (the
        same answer for a segment alone as in a batch)."""
        starts = np.asarray(starts, np.float64).reshape(-1, 2)
        delta = np.asarray(end, np.float64) - starts
        length = np.linalg.norm(delta, axis=1)
        step = 0.25 * self.res
        s = np.arange(int(np.ceil(np.max(length, initial=0.0) / step)) + 1) * step
        t = np.minimum(s[None, :] / np.maximum(length, 1e-12)[:, None], 1.0)  # the end repeats
        pts = starts[:, None, :] + t[..., None] * delta[:, None, :]
        i = np.floor((pts[..., 1] - self.y0) / self.res).astype(np.int64)
        j = np.floor((pts[..., 0] - self.x0) / self.res).astype(np.int64)
        h, w = self.occupied.shape
        inside = (i >= 0) & (i < h) & (j >= 0) & (j < w)
        hit = ~inside
        hit[inside] = self.occupied[i[inside], j[inside]]
        return hit.any(axis=1)

    def inflate(self, radius: float) -> OccupancyGrid:
        """The grid with obstacles grown by ``radius`` metres (free space for a disc robot)."""
        r = int(math.ceil(radius / self.res))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        grown = cv2.dilate(self.occupied.astype(np.uint8), kernel) > 0
        return OccupancyGrid(grown, self.x0, self.y0, self.res)


def occupancy_from_model(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    bounds: tuple[float, float, float, float],
    res: float = 0.05,
    z_range: tuple[float, float] = (0.05, 2.0),
    exclude_bodies: tuple[str, ...] = (),
) -> OccupancyGrid:
    """Rasterise every box, cylinder, sphere and capsule whose vertical extent meets
    ``z_range`` into a grid over ``bounds = (xmin, ymin, xmax, ymax)``."""
    xmin, ymin, xmax, ymax = bounds
    shape = (int(math.ceil((ymax - ymin) / res)), int(math.ceil((xmax - xmin) / res)))
    grid = np.zeros(shape, np.uint8)
    skip = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in exclude_bodies}
    G = mujoco.mjtGeom
    for g in range(model.ngeom):
        if model.geom_bodyid[g] in skip or model.geom_rgba[g, 3] == 0:
            continue
        # As an enum: ``np.int32 in (enum, enum)`` is False even when ``==`` holds.
        kind, size = G(int(model.geom_type[g])), model.geom_size[g]
        pos, R = data.geom_xpos[g], data.geom_xmat[g].reshape(3, 3)
        if kind == G.mjGEOM_BOX:
            half_z = np.abs(R[2]) @ size
        elif kind in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE):
            half_z = (
                abs(R[2, 2]) * size[1]
                + size[0] * math.sqrt(max(0.0, 1 - R[2, 2] ** 2))
                + (size[0] if kind == G.mjGEOM_CAPSULE else 0.0)
            )
        elif kind == G.mjGEOM_SPHERE:
            half_z = size[0]
        else:
            continue
        if pos[2] + half_z < z_range[0] or pos[2] - half_z > z_range[1]:
            continue

        def px(p):
            return [(p[0] - xmin) / res - 0.5, (p[1] - ymin) / res - 0.5]

        if kind == G.mjGEOM_BOX:
            corners = (
                np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
                * size
            )
            pts = np.array([px(pos + R @ c) for c in corners], np.float32)
            hull = cv2.convexHull(pts)
            cv2.fillConvexPoly(grid, np.round(hull * 16).astype(np.int32), 1, shift=4)
        else:
            # Footprint radius of a (possibly tilted) cylinder or a sphere, conservatively.
            radius = (
                size[0]
                if kind == G.mjGEOM_SPHERE
                else size[0] + size[1] * math.sqrt(max(0.0, 1 - R[2, 2] ** 2))
            )
            c = px(pos)
            cv2.circle(
                grid, (round(c[0] * 16), round(c[1] * 16)), round(radius / res * 16), 1, -1, shift=4
            )
    return OccupancyGrid(grid > 0, xmin, ymin, res)


_MOVES = [
    (-1, 0, 1.0),
    (1, 0, 1.0),
    (0, -1, 1.0),
    (0, 1, 1.0),
    (-1, -1, _SQRT2),
    (-1, 1, _SQRT2),
    (1, -1, _SQRT2),
    (1, 1, _SQRT2),
]


def distance_field(grid: OccupancyGrid, goal: tuple[float, float]) -> np.ndarray:
    """Shortest 8-connected path length (metres) from every free cell to ``goal``; ``inf``
    where unreachable or occupied (Dijkstra)."""
    occ = grid.occupied
    dist = np.full(occ.shape, np.inf)
    gi, gj = grid.to_cell(*goal)
    if not grid.inside(gi, gj) or occ[gi, gj]:
        return dist
    dist[gi, gj] = 0.0
    heap = [(0.0, gi, gj)]
    h, w = occ.shape
    while heap:
        d, i, j = heapq.heappop(heap)
        if d > dist[i, j]:
            continue
        for di, dj, c in _MOVES:
            a, b = i + di, j + dj
            if 0 <= a < h and 0 <= b < w and not occ[a, b]:
                # No corner cutting: diagonal moves need both side cells free.
                if di and dj and (occ[i, b] or occ[a, j]):
                    continue
                nd = d + c * grid.res
                if nd < dist[a, b]:
                    dist[a, b] = nd
                    heapq.heappush(heap, (nd, a, b))
    return dist


def shortest_path(
    grid: OccupancyGrid, start: tuple[float, float], goal: tuple[float, float]
) -> np.ndarray | None:
    """World-coordinate waypoints ``(N, 2)`` of a shortest free path, or None if unreachable."""
    dist = distance_field(grid, goal)
    i, j = grid.to_cell(*start)
    if not grid.inside(i, j) or not np.isfinite(dist[i, j]):
        return None
    path = [(i, j)]
    h, w = dist.shape
    while dist[i, j] > 0:
        best = None
        for di, dj, c in _MOVES:
            a, b = i + di, j + dj
            if 0 <= a < h and 0 <= b < w and np.isfinite(dist[a, b]):
                if di and dj and (grid.occupied[i, b] or grid.occupied[a, j]):
                    continue
                score = dist[a, b] + c * grid.res
                if best is None or score < best[0] - 1e-12:
                    best = (score, a, b)
        if best is None or dist[best[1], best[2]] >= dist[i, j]:
            break
        i, j = best[1], best[2]
        path.append((i, j))
    return np.array([grid.to_world(a, b) for a, b in path])
