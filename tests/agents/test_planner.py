"""The mapping planner: A* on hand-made grids, the map it builds against the scene's exact
occupancy, and reaching goals with exact depth."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.env_factory import make_eval_env
from agents.observations import ObsConfig
from agents.planner import MappingPlanner, PlannerConfig, astar, floor_scale
from simdepth.errors import UserError


def _length(path) -> float:
    steps = np.diff(np.array(path), axis=0)
    return float(np.hypot(*steps.T).sum())


def test_astar_goes_around_a_wall_by_the_shortest_way():
    blocked = np.zeros((7, 9), bool)
    blocked[1:7, 4] = True  # a wall with a gap at the top row
    path = astar(blocked, (6, 0), (6, 8))
    assert path[0] == (6, 0) and path[-1] == (6, 8)
    assert not any(blocked[c] for c in path)
    # Through the gap at (0, 4), entered and left straight (no corner cutting past the wall's
    # top cell): 3 diagonal + 3 straight to (0, 3), 2 straight to (0, 5), then the mirror.
    assert _length(path) == pytest.approx(8 + 6 * math.sqrt(2))
    blocked[0, 4] = True  # closed
    assert astar(blocked, (6, 0), (6, 8)) is None


def test_astar_prefers_cheap_cells_and_is_optimal_on_an_open_grid():
    free = np.zeros((5, 5), bool)
    assert _length(astar(free, (0, 0), (4, 4))) == pytest.approx(4 * math.sqrt(2))
    costs = np.ones((5, 5))
    costs[1:4, 1:4] = 10.0  # an expensive middle: the path keeps to the edge
    path = astar(free, (0, 0), (4, 4), costs)
    assert not any(1 <= i <= 3 and 1 <= j <= 3 for i, j in path)


def _dijkstra_cost(blocked, start, goal, costs) -> float:
    """The cheapest path's cost by plain Dijkstra over the same moves (no heuristic)."""
    import heapq

    h, w = blocked.shape
    best, heap = {start: 0.0}, [(0.0, start)]
    while heap:
        g, (i, j) = heapq.heappop(heap)
        if (i, j) == goal:
            return g
        if g > best[(i, j)]:
            continue
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di, dj) == (0, 0) or not (0 <= a < h and 0 <= b < w) or blocked[a, b]:
                    continue
                if di and dj and (blocked[i, b] or blocked[a, j]):
                    continue
                ng = g + math.hypot(di, dj) * costs[a, b]
                if ng < best.get((a, b), math.inf):
                    best[(a, b)] = ng
                    heapq.heappush(heap, (ng, (a, b)))
    return math.inf


def test_astar_finds_the_cheapest_path_on_random_grids():
    rng = np.random.default_rng(0)
    found = 0
    for _ in range(30):
        h, w = (int(v) for v in rng.integers(5, 40, 2))
        blocked = rng.random((h, w)) < 0.3
        costs = 1.0 + 3.0 * rng.random((h, w))
        start = (int(rng.integers(h)), int(rng.integers(w)))
        goal = (int(rng.integers(h)), int(rng.integers(w)))
        path = astar(blocked, start, goal, costs)
        want = _dijkstra_cost(blocked, start, goal, costs) if not blocked[goal] else math.inf
        if path is None:
            assert want == math.inf
            continue
        found += 1
        assert path[0] == start and path[-1] == goal
        steps = np.diff(np.array(path), axis=0)
        assert np.abs(steps).max() == 1 and not any(blocked[c] for c in path[1:])
        got = sum(math.hypot(*d) * costs[c] for d, c in zip(steps, path[1:], strict=True))
        assert got == pytest.approx(want, rel=1e-9)
    assert found > 10


def test_the_map_marks_only_true_obstacles_and_the_pose_is_exact():
    env = make_eval_env(ObsConfig(obs="true-depth", scene_seeds="100", texture_size=16))
    planner = MappingPlanner()
    obs, _ = env.reset(seed=1002)
    planner.reset(env)
    base = env.unwrapped
    p0 = base.robot_pose
    c, s = math.cos(p0.yaw), math.sin(p0.yaw)
    for _ in range(20):
        action = planner(obs)
        truth = base.robot_pose
        pos, yaw = planner.pose()
        d = np.array([truth.x - p0.x, truth.y - p0.y])
        assert np.allclose(pos, [c * d[0] + s * d[1], -s * d[0] + c * d[1]], atol=1e-4)
        assert math.remainder(truth.yaw - p0.yaw - yaw, 2 * math.pi) == pytest.approx(0, abs=1e-6)
        obs, *_ = env.step(action)
    cells = np.argwhere(planner._hits > 0)
    assert len(cells) > 100
    grown = base.world.free_space  # the scene's obstacles grown by the robot's radius
    for i, j in cells:
        x, y = planner._world(i, j)
        assert not grown.is_free(p0.x + c * x - s * y, p0.y + s * x + c * y)
    env.close()


def test_votes_outweigh_noise_and_keep_what_was_seen():
    planner = MappingPlanner()
    planner._start_map(np.array([3.0, 0.0]))
    planner._pos, planner._yaw = np.zeros(2), 0.0

    def frame(*cells):  # (x, y, points on the floor, points above it) per 0.1 m cell
        pts = [
            (x + 0.05, y + 0.05, z)
            for x, y, n_floor, n_above in cells
            for z in [0.0] * n_floor + [0.5] * n_above
        ]
        planner._update_map(np.array(pts, float).reshape(-1, 3))

    def occupied(x, y):
        return bool(planner._occupied[planner._cell(np.array([x + 0.05, y + 0.05]))])

    frame((1.0, 0.0, 10, 1), (2.0, 0.0, 0, 10))  # one lifted floor point; a box face
    assert not occupied(1.0, 0.0) and occupied(2.0, 0.0)
    frame()  # the box out of view (below the camera's lowest ray): it stays on the map
    assert occupied(2.0, 0.0)
    # Noise wins one frame's vote in the floor cell, which the earlier floor vote cancels. The
    # box cell seen as floor once stays an obstacle (hysteresis: the foot of an obstacle that
    # one view sees as floor and the next as obstacle does not come and go); seen as floor
    # twice it is cleared, and sights of the box put it back.
    frame((1.0, 0.0, 2, 3), (2.0, 0.0, 8, 0))
    assert not occupied(1.0, 0.0) and occupied(2.0, 0.0)
    frame((2.0, 0.0, 8, 0))
    assert not occupied(2.0, 0.0)
    frame((1.0, 0.0, 2, 3), (2.0, 0.0, 0, 9))
    assert occupied(1.0, 0.0) and not occupied(2.0, 0.0)
    frame((2.0, 0.0, 0, 9))
    assert occupied(2.0, 0.0)
    for _ in range(5):
        frame((2.0, 0.0, 0, 9))
    assert planner._hits[planner._cell(np.array([2.05, 0.05]))] == planner.config.max_evidence
    assert planner._hits.max() <= planner.config.max_evidence
    assert planner._floor[planner._cell(np.array([1.05, 0.05]))]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_planner_reaches_goals_in_an_open_room_with_exact_depth(seed):
    # Episode seed 1 of this room starts beside a low stool that the dataset rig (1.25 m up,
    # looking 5 degrees down, floor visible from 2.2 m) could not see from the start; the
    # robot's own camera (1.0 m, 15 degrees down) sees it.
    from agents.evaluation import run_episodes

    cfg = ObsConfig(obs="true-depth", rooms="1x1", texture_size=16, max_episode_steps=150)
    res = run_episodes(cfg, MappingPlanner(PlannerConfig()), 1, seed=seed, scene_seeds="100",
                       progress=False)  # fmt: skip
    (episode,) = res["episodes"]
    assert episode["success"] and episode["collisions"] == 0, episode
    assert episode["spl"] > 0.8


def _corridor(y_low: float, y_high: float) -> MappingPlanner:
    """A planner at the origin heading along +x, between two walls of obstacle points (their
    surfaces at ``y_low`` and ``y_high``) from x = -2 to 3 m."""
    planner = MappingPlanner()
    planner._start_map(np.array([3.0, 0.0]))
    planner._pos, planner._yaw = np.zeros(2), 0.0
    planner._held, planner._escape_heading = 0, None
    # The environment's default step: 1 m/s and pi/2 rad/s for 0.25 s.
    planner._sensor.step_forward, planner._sensor.step_turn = 0.25, math.pi / 8
    x = np.arange(-2.0, 3.0, 0.01)
    walls = [np.stack([x, np.full_like(x, y), np.full_like(x, 0.5)], 1) for y in (y_low, y_high)]
    planner._update_map(np.concatenate(walls))
    planner._grown = {}
    return planner


def test_the_step_check_measures_clearance_to_the_surface_not_to_cell_centres():
    # The wall's surface 1 mm into a map cell: the cell's centre lies 5 cm behind it.
    planner = _corridor(-3.0, 0.501)
    assert planner._occupied[planner._cell(np.array([0.0, 0.55]))]
    assert planner._clearance(np.zeros(2)) == pytest.approx(0.501, abs=0.015)


def test_a_refused_step_is_steered_around_not_turned_back_and_forth():
    from envs.nav_world import ROBOT_RADIUS

    # 0.31 m from the lower wall, heading 0.2 rad toward it: that step would come within the
    # radius and the margin (0.30 m), one along the wall keeps its distance.
    planner = _corridor(-0.31, 0.45)
    yaw = -0.2
    planner._yaw = yaw
    assert planner.refuses(1.0)
    action = planner._escape(1.0, error=0.0, turn=0.0)
    speed, turn = float(action[0]), float(action[1])
    chord = yaw + 0.5 * turn * planner._sensor.step_turn
    assert speed == 1.0 and 0.0 < chord - yaw <= 0.5 * planner._sensor.step_turn + 1e-6
    assert not planner.refuses(1.0, chord)
    ahead = planner._pos + planner._sensor.step_forward * np.array(
        [math.cos(chord), math.sin(chord)]
    )
    assert planner._clearance(ahead) >= min(ROBOT_RADIUS + 0.05, planner._clearance(planner._pos))
    # Facing the wall square on, the nearest step allowed is more than half a turn step away:
    # the robot turns to it on the spot and drives it on the next step.
    planner._yaw = -0.5 * math.pi
    action = planner._escape(1.0, error=0.1, turn=0.0)
    assert action[0] == 0.0 and action[1] == 1.0
    assert planner._escape_heading is not None
    assert not planner.refuses(1.0, planner._escape_heading)


def test_the_planner_passes_a_doorway_it_used_to_stop_in():
    # Episode 1004 on the evaluation scenes: the way leads through two 0.9-1.3 m doorways and
    # past furniture 0.7 m from a wall, where the step check refused every step and the robot
    # turned left and right until the time ran out.
    from agents.evaluation import run_episodes

    cfg = ObsConfig(obs="true-depth", max_episode_steps=300, terminate_on_collision=True)
    res = run_episodes(cfg, MappingPlanner(PlannerConfig()), 1, seed=1004,
                       scene_seeds="100-107", progress=False)  # fmt: skip
    (episode,) = res["episodes"]
    assert episode["success"] and episode["collisions"] == 0, episode


def test_an_unknown_policy_is_refused_with_the_known_ones():
    from agents.baseline import EvalConfig, GapFollowerConfig, evaluate_baseline
    from simdepth.errors import UserError

    with pytest.raises(UserError, match=r"unknown --policy 'astar'.*gap, planner"):
        evaluate_baseline(ObsConfig(), EvalConfig(), GapFollowerConfig(), policy="astar")


@pytest.mark.parametrize("proximity_cost", [0.0, 3.0])
def test_the_proximity_cost_keeps_paths_off_obstacles(proximity_cost):
    from envs.nav_world import ROBOT_RADIUS

    cfg = PlannerConfig(proximity_cost=proximity_cost)
    planner = MappingPlanner(cfg)
    planner._start_map(np.array([5.0, 0.0]))
    planner._pos, planner._yaw = np.zeros(2), 0.0
    planner.inflate = ROBOT_RADIUS + cfg.clearance
    planner._grown = {}
    planner._floor[:] = True
    for x in np.arange(2.0, 3.0, 0.1):  # a pillar beside the straight line, 2 m out
        for y in np.arange(-0.05, 0.3, 0.1):
            planner._hits[planner._cell(np.array([x + 0.05, y]))] = 3
    planner._classify()
    path = planner._plan()
    assert np.linalg.norm(path[-1] - [5.0, 0.0]) < 1e-9
    pillar = np.argwhere(planner._occupied)
    pillar_xy = np.array([planner._world(i, j) for i, j in pillar])
    gap = min(np.linalg.norm(pillar_xy - p, axis=1).min() for p in path)
    # Without the cost the path skirts the grown pillar (its edge: 0.3 m from a cell centre);
    # with it, it keeps further off where the room allows.
    if proximity_cost == 0:
        assert gap < 0.55
    else:
        assert gap > 0.65


def _room_view():
    """The open test room and its first view (episode 0)."""
    env = make_eval_env(ObsConfig(obs="true-depth", rooms="1x1", scene_seeds="100",
                                  texture_size=16))  # fmt: skip
    obs, _ = env.reset(seed=0)
    return env, obs


def _occupied_after(env, obs, **config) -> int:
    """Obstacle cells of a planner's map (``config``) after the one frame ``obs``."""
    mapper = MappingPlanner(PlannerConfig(**config))
    mapper.reset(env)
    mapper(obs)
    return int(mapper._occupied.sum())


def test_depth_error_keeps_a_shrunk_floor_on_the_floor():
    from envs.depth_encoding import decode_depth, encode_depth

    env, obs = _room_view()
    planner = MappingPlanner()
    planner.reset(env)
    sensor = planner._sensor
    depth = decode_depth(obs["depth"], "uint8", sensor.max_depth)
    low = sensor.config.min_height
    pts, tol = sensor.points_and_tolerance(depth)
    floor = pts[:, 2] <= low + tol
    assert floor.sum() > 1000  # the camera looks down at the room's floor
    # Depth 10 % short: a floor point on a ray that dips below the horizon comes up.
    short, tol_exact = sensor.points_and_tolerance(0.9 * depth)
    assert (short[floor, 2] > low + tol_exact[floor]).mean() > 0.2
    _, tol_allowed = sensor.points_and_tolerance(0.9 * depth, relative_error=0.12)
    assert (short[floor, 2] <= low + tol_allowed[floor]).all()

    # The planner maps with it: without the floor's scale the shrunk floor paves its map
    # unless --depth-error allows it; with it the frame is put back to the floor's height.
    shrunk = dict(obs, depth=encode_depth(0.9 * depth, "uint8", sensor.max_depth))
    occupied = {e: _occupied_after(env, shrunk, depth_error=e, floor_scale=False)
                for e in (0.0, 0.12)}  # fmt: skip
    truth = _occupied_after(env, obs)
    rescaled = _occupied_after(env, shrunk)
    env.close()
    assert occupied[0.0] > 2 * truth, occupied
    # (the obstacles' own points come nearer too: a few cells more than on exact depth)
    assert occupied[0.12] < 1.2 * truth
    # (the rescaled uint8 levels are 11 % coarser than the encoding's: a few cells more)
    assert rescaled < 1.3 * truth, (rescaled, truth)


@pytest.mark.parametrize("scale", [0.8, 0.9, 1.0, 1.1, 1.25])
def test_the_floor_gives_the_depths_scale(scale):
    from envs.depth_encoding import decode_depth

    env, obs = _room_view()
    planner = MappingPlanner()
    planner.reset(env)
    depth = decode_depth(obs["depth"], "uint8", planner._sensor.max_depth)
    depth[depth >= planner._sensor.max_depth] = 0.0
    env.close()
    assert floor_scale(scale * depth, planner._floor_depth) == pytest.approx(scale, rel=0.01)
    # A view without floor (a wall fills it) gives no scale, not a wrong one.
    wall = np.full_like(depth, 0.6)
    assert floor_scale(wall, planner._floor_depth) is None


def _wall_view(planner, wall_x: float) -> np.ndarray:
    """Exact planar depth (H, W) of a hand-made scene through the planner's camera: a flat
    floor and a 2.5 m wall across the view ``wall_x`` metres ahead (inf: nothing)."""
    s = planner._sensor
    R, c = s.T_robot_cam[:3, :3], s.T_robot_cam[:3, 3]
    dirs = s._rays @ R.T
    t_floor = np.where(dirs[:, 2] < -1e-6, -c[2] / np.minimum(dirs[:, 2], -1e-6), np.inf)
    t_wall = np.where(dirs[:, 0] > 1e-6, (wall_x - c[0]) / np.maximum(dirs[:, 0], 1e-6), np.inf)
    t = np.minimum(t_floor, t_wall)
    t[c[2] + t * dirs[:, 2] > 2.5] = np.inf  # above the wall
    return t.reshape(planner._floor_depth.shape)


def _wall_cells(config: PlannerConfig, wall_x: float, noise: float) -> tuple[int, int]:
    """(phantom cells more than 0.3 m in front of the wall, cells within 0.3 m of it) after
    eight frames of the wall scene with independent noise of ``noise`` times the depth."""
    from envs.depth_encoding import encode_depth

    env, _ = _room_view()  # for the camera's calibration only
    planner = MappingPlanner(config)
    planner.reset(env)
    far = env.unwrapped.max_depth
    env.close()
    depth = _wall_view(planner, wall_x)
    rng = np.random.default_rng(0)
    goal = np.array([12.0, 0.0], np.float32)
    for _ in range(8):
        noisy = np.maximum(depth * (1 + noise * rng.standard_normal(depth.shape)), 1e-3)
        d = np.where(np.isfinite(depth), noisy, far).astype(np.float32)
        planner.observe({"depth": encode_depth(d, "uint8", far), "pointgoal": goal})
    x = planner._x0 + (np.nonzero(planner._occupied)[1] + 0.5) * planner.config.map_resolution
    return int((x < wall_x - 0.3).sum()), int((np.abs(x - wall_x) <= 0.3).sum())


def test_a_far_wall_under_ten_percent_noise_leaves_the_floor_before_it_free():
    noisy = dict(depth_filter=5, depth_error=0.1)
    # The map before the floor's scale and the error-dependent range: a wall 7 m ahead, its
    # readings 10 % noisy (AbsRel 0.1 before the median filter), smears into some 400 false
    # obstacle cells over the floor in front of it (measured: 445).
    old, _ = _wall_cells(PlannerConfig(**noisy, floor_scale=False, obstacle_range=0), 7.0, 0.125)
    assert old > 200, old
    phantom, wall = _wall_cells(PlannerConfig(), 7.0, 0.0)  # exact depth: the wall alone
    assert phantom == 0 and wall > 300, (phantom, wall)
    # Today's: obstacles are mapped to range_error / depth_error = 3 m, where the smear is a
    # few centimetres; the floor before the far wall stays free, and the wall maps once near.
    new, _ = _wall_cells(PlannerConfig(**noisy), 7.0, 0.125)
    assert new <= 10, new
    phantom, wall = _wall_cells(PlannerConfig(**noisy), 2.5, 0.125)
    assert phantom <= 10 and wall > 100, (phantom, wall)
    # The column median keeps the far wall on the map, with a fraction of the smear.
    far_wall = PlannerConfig(**noisy, obstacle_range=0, column_filter=15)
    phantom, wall = _wall_cells(far_wall, 7.0, 0.125)
    assert phantom < 0.25 * old and wall > 400, (phantom, wall, old)


def test_a_median_filter_keeps_noisy_depth_off_the_floor():
    from envs.depth_encoding import decode_depth, encode_depth

    env, obs = _room_view()
    truth = _occupied_after(env, obs)
    # Noise of 5 % of the depth, independent per pixel (the noisy-depth sensor's kind).
    far = env.unwrapped.max_depth
    depth = decode_depth(obs["depth"], "uint8", far)
    rng = np.random.default_rng(0)
    noisy = depth * (1 + 0.05 * rng.standard_normal(depth.shape)).astype(np.float32)
    noisy_obs = dict(obs, depth=encode_depth(noisy, "uint8", far))
    occupied = {f: _occupied_after(env, noisy_obs, depth_filter=f, depth_error=0.1)
                for f in (0, 5)}  # fmt: skip
    env.close()
    # Without the filter lifted floor points pave the room (4x the true cells in one frame);
    # the filter takes away most of the false cells (measured: 384 and 145 against 89).
    assert occupied[0] > 3 * truth, (occupied, truth)
    assert occupied[5] - truth < 0.25 * (occupied[0] - truth), (occupied, truth)
    with pytest.raises(UserError, match="odd number"):
        PlannerConfig(depth_filter=4)


@pytest.mark.parametrize("min_target", [0.0, 0.25])
def test_the_robot_steers_at_a_point_that_gives_a_heading(min_target):
    planner = MappingPlanner(PlannerConfig(min_target=min_target))
    planner._start_map(np.array([1.0, 0.0]))
    planner._pos = np.zeros(2)
    # The path's first point sits 7 cm ahead and to the right (the cell the robot is in, as
    # its estimated position rounds); the path then turns left. No straight line is free (the
    # robot stands inside the grown obstacles), so the first usable point is steered at.
    planner.path_w = np.array([[0.05, -0.05], [0.0, 0.3], [0.0, 0.6]])
    target = planner._target(np.ones_like(planner._occupied))
    expected = planner.path_w[0] if min_target == 0 else planner.path_w[1]
    assert np.array_equal(target, expected)


def test_the_masked_median_ignores_dropped_readings():
    import cv2

    from agents.planner import masked_median

    rng = np.random.default_rng(0)
    levels = rng.integers(1, 256, (24, 40)).astype(np.uint8)
    assert np.array_equal(masked_median(levels, 5), cv2.medianBlur(levels, 5))
    flat = np.full((24, 40), 100, np.uint8)
    dropped = rng.random(flat.shape) < 0.6  # most readings gone
    flat[dropped] = 0
    out = masked_median(flat, 5)
    # The readings' median is 100 wherever there is one; OpenCV's would pull it to 0.
    assert (out[~dropped] == 100).all() and (out[dropped] == 0).all()
    assert (cv2.medianBlur(flat, 5)[~dropped] == 0).any()
    assert not masked_median(np.zeros((8, 8), np.uint8), 3).any()
    # Sparse readings are kept as they are; a dense window takes its readings' median.
    sparse = np.zeros((9, 9), np.uint8)
    sparse[4, 4], sparse[4, 5] = 50, 200
    assert masked_median(sparse, 5)[4, 4] == 50 and masked_median(sparse, 5)[4, 5] == 200
    dense = np.full((9, 9), 100, np.uint8)
    dense[4, 4], dense[0, :] = 250, 0
    assert masked_median(dense, 5)[4, 4] == 100


def _pillar_view(planner, pillar_x: float, half_width: float, wall_x: float) -> np.ndarray:
    """Exact planar depth (H, W) through the planner's camera of a flat floor, a 2.5 m wall
    across the view ``wall_x`` ahead and a 1 m tall pillar, ``2 * half_width`` wide, whose
    face stands ``pillar_x`` ahead on the camera's axis."""
    s = planner._sensor
    R, c = s.T_robot_cam[:3, :3], s.T_robot_cam[:3, 3]
    dirs = s._rays @ R.T
    depth = _wall_view(planner, wall_x).reshape(-1)
    t = np.where(dirs[:, 0] > 1e-6, (pillar_x - c[0]) / np.maximum(dirs[:, 0], 1e-6), np.inf)
    y, z = c[1] + t * dirs[:, 1], c[2] + t * dirs[:, 2]
    face = (np.abs(y) <= half_width) & (z >= 0) & (z <= 1.0)
    depth[face] = np.minimum(depth[face], t[face])
    return depth.reshape(planner._floor_depth.shape)


def _pillar_planner(
    config: PlannerConfig, pillar_x: float, wall_x: float
) -> tuple[MappingPlanner, np.ndarray, float]:
    """A planner of ``config`` reset on the test room's camera, the exact depth of the pillar
    scene (a 0.3 m wide pillar ``pillar_x`` ahead, a wall at ``wall_x``; the sky at the
    range's end) through it, and that range, m."""
    env, _ = _room_view()  # for the camera's calibration only
    planner = MappingPlanner(config)
    planner.reset(env)
    far = env.unwrapped.max_depth
    env.close()
    depth = _pillar_view(planner, pillar_x, 0.15, wall_x)
    return planner, np.where(np.isfinite(depth), depth, far).astype(np.float32), far


def _phantom_cells_beside_a_pillar(
    config: PlannerConfig, blur: int, vertical: bool = False
) -> tuple[int, int]:
    """(obstacle cells farther than 0.2 m from the pillar's and the wall's surfaces, cells on
    the pillar) after one view of the pillar scene whose depth is blurred along the rows (or
    with ``vertical`` down the columns) over ``blur`` pixels, as a depth network blurs a
    silhouette."""
    import cv2

    from envs.depth_encoding import encode_depth

    planner, depth, far = _pillar_planner(config, 1.5, 3.5)
    if blur > 1:
        depth = cv2.blur(depth, (1, blur) if vertical else (blur, 1))
    goal = np.array([12.0, 0.0], np.float32)
    planner.observe({"depth": encode_depth(depth, "uint8", far), "pointgoal": goal})
    i, j = np.nonzero(planner._occupied)
    r = planner.config.map_resolution
    x, y = planner._x0 + (j + 0.5) * r, planner._y0 + (i + 0.5) * r
    # Distance to the pillar's face (a box 1.5-1.8 m ahead, |y| <= 0.15) and to the wall.
    dx = np.maximum(np.maximum(1.5 - x, x - 1.8), 0.0)
    dy = np.maximum(np.abs(y) - 0.15, 0.0)
    to_pillar = np.hypot(dx, dy)
    phantom = (to_pillar > 0.2) & (np.abs(x - 3.5) > 0.2)
    return int(phantom.sum()), int((to_pillar <= 0.1).sum())


def test_the_edge_filter_drops_a_blurred_silhouette_and_keeps_the_pillar():
    from agents.depth_readings import depth_edges

    noisy = dict(depth_filter=5, depth_error=0.1)
    exact, pillar = _phantom_cells_beside_a_pillar(PlannerConfig(), blur=1)
    assert exact == 0 and pillar >= 6, (exact, pillar)
    # Blurred over 9 pixels, the silhouette's depths lie between the pillar and the wall:
    # points in the free space beside the pillar, which the map takes for obstacles.
    blurred, _ = _phantom_cells_beside_a_pillar(PlannerConfig(**noisy), blur=9)
    assert blurred >= 4, blurred
    kept, pillar = _phantom_cells_beside_a_pillar(PlannerConfig(**noisy, edge_filter=0.12), blur=9)
    assert kept <= blurred // 4 and pillar >= 6, (kept, blurred, pillar)

    # The pillar's top blurred into the wall behind it: a fan of points behind the pillar,
    # which only the look down the columns takes away.
    top, _ = _phantom_cells_beside_a_pillar(PlannerConfig(**noisy), 9, vertical=True)
    rows_off, _ = _phantom_cells_beside_a_pillar(
        PlannerConfig(**noisy, edge_filter=0.12), 9, vertical=True
    )
    rows_on, pillar = _phantom_cells_beside_a_pillar(
        PlannerConfig(**noisy, edge_filter=0.12, edge_rows=True), 9, vertical=True
    )
    assert top >= 4 and rows_off >= top // 2 and rows_on <= top // 4 and pillar >= 6, (
        top, rows_off, rows_on, pillar,
    )  # fmt: skip
    # Down the columns the floor is never an edge: a view of floor alone keeps every reading.
    env, _ = _room_view()
    planner = MappingPlanner()
    planner.reset(env)
    far = env.unwrapped.max_depth
    env.close()
    floor = np.minimum(_wall_view(planner, math.inf), far)  # the sky reads the range's end
    assert not depth_edges(floor, 0.12, 4, planner._floor_depth).any()

    # The floor (constant along a row) and a wall at a slant have no edges.
    rows = np.linspace(1.0, 6.0, 40)[:, None] * np.ones((40, 64))
    slant = 2.0 / (0.5 + np.linspace(0.0, 1.0, 64))[None, :] * np.ones((40, 1))
    assert not depth_edges(rows, 0.12, 4).any() and not depth_edges(slant, 0.12, 4).any()
    # Only the far side of a jump goes: the near surface, a pole as thin as the reach, stays.
    step = np.where(np.arange(64) < 30, 1.5, 3.0)[None, :] * np.ones((4, 1))
    edge = depth_edges(step, 0.12, 4)
    assert edge[:, 30:34].all() and not edge[:, :30].any() and not edge[:, 34:].any()
    pole = np.full((4, 64), 3.0)
    pole[:, 30:32] = 1.5
    edge = depth_edges(pole, 0.12, 4)
    assert not edge[:, 30:32].any() and edge[:, 26:30].all() and edge[:, 32:36].all()
    no_reading = step.copy()
    no_reading[:, 30:] = 0.0  # a dropped reading is no depth to jump to
    assert not depth_edges(no_reading, 0.12, 4).any()
    with pytest.raises(UserError, match="edge-filter"):
        PlannerConfig(edge_filter=-1)


def _pillar_cells_after_near_misreadings(config: PlannerConfig, factor: float) -> tuple[int, int]:
    """(pillar cells on the map after an exact view of a pillar 2.2 m ahead, the same after
    three more views in which everything nearer than 2.5 m, the pillar and the floor before
    it (this camera sees the floor from 1.46 m on), reads ``factor`` times too far, as the
    shipped models read what is near and without texture)."""
    from envs.depth_encoding import encode_depth

    planner, depth, far = _pillar_planner(config, 2.2, 4.5)
    misread = np.where(depth < 2.5, np.minimum(factor * depth, far), depth).astype(np.float32)
    goal = np.array([12.0, 0.0], np.float32)
    r = planner.config.map_resolution

    def pillar() -> int:
        i, j = np.nonzero(planner._occupied)
        x, y = planner._x0 + (j + 0.5) * r, planner._y0 + (i + 0.5) * r
        return int(((x > 2.1) & (x < 2.4) & (np.abs(y) < 0.25)).sum())

    planner.observe({"depth": encode_depth(depth, "uint8", far), "pointgoal": goal})
    seen = pillar()
    for _ in range(3):
        planner.observe({"depth": encode_depth(misread, "uint8", far), "pointgoal": goal})
    return seen, pillar()


def test_readings_below_the_floor_do_not_clear_what_was_seen():
    # The floor's scale off: the misreading is of the near range only, not a scale.
    noisy = dict(depth_filter=5, depth_error=0.1, floor_scale=False)
    seen, after = _pillar_cells_after_near_misreadings(PlannerConfig(**noisy), 1.5)
    # The floor before the pillar read 1.5 times as far lands on the pillar's cells, below the
    # floor, and votes them floor: the pillar is gone from the map.
    assert seen >= 4 and after == 0, (seen, after)
    seen, after = _pillar_cells_after_near_misreadings(PlannerConfig(**noisy, below_floor=2.0), 1.5)
    assert seen >= 4 and after == seen, (seen, after)
    with pytest.raises(UserError, match="below-floor"):
        PlannerConfig(below_floor=-1)


def test_the_bottom_rows_read_too_near_stay_off_the_map():
    from envs.depth_encoding import encode_depth

    noisy = dict(depth_filter=5, depth_error=0.1)

    def false_cells(**config) -> int:
        """Obstacle cells after one view of bare floor whose bottom 4 rows read 20 % near."""
        planner, _, far = _pillar_planner(PlannerConfig(**noisy, **config), 1.5, 3.5)
        floor = np.minimum(_wall_view(planner, math.inf), far).astype(np.float32)
        floor[-4:] *= 0.8  # as the street model reads the floor nearest the camera
        goal = np.array([12.0, 0.0], np.float32)
        planner.observe({"depth": encode_depth(floor, "uint8", far), "pointgoal": goal})
        return int(planner._occupied.sum())

    # The lifted rows are obstacles on the map, a band across the view; left off, none.
    assert false_cells() >= 5
    assert false_cells(bottom_rows=4) == 0
    with pytest.raises(UserError, match="bottom-rows"):
        PlannerConfig(bottom_rows=-1)


@pytest.mark.parametrize("goal_free", [False, True])
def test_a_goal_the_map_grows_over_is_still_planned_to(goal_free):
    # The goal just behind a pillar, nearer to its mapped face than the robot's grown radius:
    # the grown map covers the goal, and only with goal_free is there a path to it.
    from envs.depth_encoding import encode_depth

    planner, depth, far = _pillar_planner(PlannerConfig(scan=False, goal_free=goal_free), 1.5, 3.5)
    goal = np.array([1.5 + 0.5 * planner.inflate, 0.0], np.float32)
    planner.observe({"depth": encode_depth(depth, "uint8", far), "pointgoal": goal})
    assert planner.blocked()[planner._cell(planner._goal_w)]
    planner.waypoint()
    assert planner._no_path is not goal_free
    if goal_free:  # around the pillar, not through it
        assert np.abs(planner.path_w[:-1, 1]).max() > 0.15 + 0.5 * planner.inflate
