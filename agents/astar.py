"""A* on an occupancy grid: the mapping planner's shortest path (8-connected, no corner
cutting, a cost per cell entered)."""

from __future__ import annotations

import heapq
import math

import numpy as np

_MOVES = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0),
          (-1, -1, math.sqrt(2)), (-1, 1, math.sqrt(2)), (1, -1, math.sqrt(2)),
          (1, 1, math.sqrt(2))]  # fmt: skip


def astar(
    blocked: np.ndarray,
    start: tuple[int, int],
    goal: tuple[int, int],
    cost_map: np.ndarray | None = None,
) -> list | None:
    """Cells of a cheapest 8-connected path from ``start`` to ``goal`` over the cells that are
    not ``blocked`` (diagonals only between two free side cells), or None. A move costs its
    length in cells times ``cost_map`` of the cell entered (>= 1; default 1 everywhere).
    ``start`` may be blocked (the robot stands where the grown map says it cannot), not
    outside the grid."""
    h, w = blocked.shape
    if not (0 <= goal[0] < h and 0 <= goal[1] < w) or blocked[goal]:
        return None
    if not (0 <= start[0] < h and 0 <= start[1] < w):
        return None
    # Flat indices into the grid framed by blocked cells (no bounds checks in the loop); they
    # order as the (i, j) pairs do, so ties break as they would on pairs.
    W = w + 2
    wall = np.ones((h + 2, W), bool)
    wall[1:-1, 1:-1] = blocked
    wall = wall.ravel().tolist()
    if cost_map is None:
        enter = None
    else:
        framed = np.ones((h + 2, W))
        framed[1:-1, 1:-1] = cost_map
        enter = framed.ravel().tolist()
    moves = [(di * W + dj, di * W, dj, c) for di, dj, c in _MOVES]
    gi, gj = goal[0] + 1, goal[1] + 1
    target = gi * W + gj
    diag = math.sqrt(2) - 1
    first = (start[0] + 1) * W + start[1] + 1
    cost = [math.inf] * len(wall)
    parent = [-1] * len(wall)
    cost[first] = 0.0
    di, dj = abs(start[0] + 1 - gi), abs(start[1] + 1 - gj)
    heap = [(max(di, dj) + diag * min(di, dj), 0.0, first)]  # octile distance: consistent
    pop, push = heapq.heappop, heapq.heappush
    while heap:
        _, g, k = pop(heap)
        if k == target:
            path = []
            while k != -1:
                path.append((k // W - 1, k % W - 1))
                k = parent[k]
            return path[::-1]
        if g > cost[k]:
            continue
        for step, side_i, side_j, c in moves:
            n = k + step
            if wall[n] or (side_i and side_j and (wall[k + side_j] or wall[k + side_i])):
                continue
            ng = g + c * (1.0 if enter is None else enter[n])
            if ng < cost[n]:
                cost[n] = ng
                parent[n] = k
                a, b = divmod(n, W)
                di, dj = abs(a - gi), abs(b - gj)
                push(heap, (ng + (max(di, dj) + diag * min(di, dj)), ng, n))
    return None
