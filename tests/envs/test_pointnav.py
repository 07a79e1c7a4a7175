"""PointNav environment: registration, both checkers, determinism, reward bookkeeping, motion
and collisions against MuJoCo's own collision detection, a scripted shortest-path policy, a
wall-driving policy, rendering and bad input."""

from __future__ import annotations

import math
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs  # noqa: F401  (registers the ids)
from envs.depth_encoding import decode_depth, encode_depth
from envs.nav_world import wrap_angle
from envs.occupancy import OccupancyGrid
from envs.pointnav import (
    FORWARD_STEP_M,
    MOVE_FORWARD,
    STOP,
    TURN_LEFT,
    TURN_STEP_RAD,
    PointNavEnv,
)
from envs.registration import ENV_IDS

# Small and quick: one scene, tiny textures, a two-room flat.
FAST = dict(height=48, width=160, scene_seeds=(3,), texture_size=16)
INDOOR = dict(FAST, rooms=(2, 1))


def _make(env_id: str = ENV_IDS[0], **kwargs) -> gym.Env:
    extra = INDOOR if "Indoor" in env_id else dict(FAST, street_length=20.0)
    return gym.make(env_id, **{**extra, **kwargs})


@pytest.mark.parametrize("discrete", [False, True], ids=["box", "discrete"])
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_checkers_pass_without_warnings(env_id, discrete):
    env = _make(env_id, discrete_actions=discrete, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gym_check_env(env.unwrapped, skip_render_check=False)
        sb3_check_env(env)
    env.close()


def test_registered_ids_and_spaces():
    env = _make()
    assert env.spec.max_episode_steps == 500 and env.spec.id == "SimDepth/PointNav-Indoor-v0"
    space = env.observation_space
    assert set(space.spaces) == {"rgb", "depth", "pointgoal"}
    assert space["rgb"].shape == (48, 160, 3) and space["rgb"].dtype == np.uint8
    assert space["depth"].shape == (48, 160, 1) and space["depth"].dtype == np.uint8
    assert env.action_space == gym.spaces.Box(-1, 1, (2,), np.float32)
    with pytest.raises(gym.error.Error):
        gym.make("SimDepth/PointNav-Nowhere-v0")
    env.close()


def test_determinism_for_a_seed():
    runs = []
    for _ in range(2):
        env = _make(info_depth_true=True)
        env.action_space.seed(5)
        obs, info = env.reset(seed=11)
        trace = [(obs, 0.0, info)]
        for _ in range(6):
            obs, r, _, _, info = env.step(env.action_space.sample())
            trace.append((obs, r, info))
        runs.append(trace)
        env.close()
    for (o1, r1, i1), (o2, r2, i2) in zip(*runs, strict=True):
        for k in o1:
            np.testing.assert_array_equal(o1[k], o2[k])
        assert r1 == r2
        np.testing.assert_array_equal(i1["depth_true"], i2["depth_true"])
        assert {k: v for k, v in i1.items() if k != "depth_true"} == {
            k: v for k, v in i2.items() if k != "depth_true"
        }


def test_reward_terms_add_up_and_info_keys():
    env = _make(collision_penalty=0.3, time_penalty=0.02, progress_weight=2.0)
    env.reset(seed=2)
    env.action_space.seed(0)
    for _ in range(15):
        _, r, term, _, info = env.step(env.action_space.sample())
        terms = [
            info[k]
            for k in ("reward_progress", "reward_time", "reward_collision", "reward_success")
        ]
        assert r == pytest.approx(sum(terms), abs=1e-12)
        assert info["reward_time"] == -0.02
        assert info["reward_collision"] == (-0.3 if info["collided"] else 0.0)
        for key in ("is_success", "distance_to_goal", "spl", "collisions", "path_length"):
            assert key in info
        if term:
            break
    env.close()


def test_depth_observation_encodes_true_depth():
    env = _make(info_depth_true=True, max_depth=8.0)
    obs, info = env.reset(seed=0)
    true = info["depth_true"]
    assert true.dtype == np.float32 and true.shape == (48, 160)
    np.testing.assert_array_equal(obs["depth"], encode_depth(true, "uint8", 8.0))
    back = decode_depth(obs["depth"], "uint8", 8.0)
    near = (true > 0) & (true < 8.0)
    assert np.abs(back - true)[near].max() <= 8.0 / 255 / 2 + 1e-6
    env.close()
    env = _make(depth_encoding="float", info_depth_true=True)
    obs, info = env.reset(seed=0)
    assert obs["depth"].dtype == np.float32
    np.testing.assert_array_equal(obs["depth"][..., 0], info["depth_true"])
    env.close()


def test_pointgoal_is_distance_and_bearing_in_robot_frame():
    env = _make(obs_keys=("pointgoal", "stereo_rgb"))
    obs, _ = env.reset(seed=4)
    assert set(obs) == {"pointgoal", "stereo_rgb"}
    u = env.unwrapped
    pose, (gx, gy) = u.robot_pose, u.goal
    dist, bearing = obs["pointgoal"]
    assert dist == pytest.approx(math.hypot(gx - pose.x, gy - pose.y), rel=1e-6)
    # Rotating the goal vector into the robot frame: x forward, y left.
    c, s = math.cos(pose.yaw), math.sin(pose.yaw)
    fx, fy = c * (gx - pose.x) + s * (gy - pose.y), -s * (gx - pose.x) + c * (gy - pose.y)
    assert bearing == pytest.approx(math.atan2(fy, fx), abs=1e-5)
    env.close()


def test_discrete_actions_move_and_turn_exactly():
    env = _make(discrete_actions=True)
    env.reset(seed=1)
    u = env.unwrapped
    p0 = u.robot_pose
    env.step(TURN_LEFT)
    assert wrap_angle(u.robot_pose.yaw - p0.yaw) == pytest.approx(TURN_STEP_RAD)
    _, _, _, _, info = env.step(MOVE_FORWARD)
    if not info["collided"]:
        assert info["path_length"] == pytest.approx(FORWARD_STEP_M)
        moved = math.hypot(u.robot_pose.x - p0.x, u.robot_pose.y - p0.y)
        assert moved == pytest.approx(FORWARD_STEP_M, abs=1e-9)
    _, _, term, _, info = env.step(STOP)
    assert term and not info["is_success"]  # stop far from the goal: over, no success
    env.close()


def _clear(world, a: np.ndarray, b: np.ndarray) -> bool:
    n = max(2, int(np.hypot(*(b - a)) / 0.03))
    return all(world.is_free(*(a + t * (b - a))) for t in np.linspace(0, 1, n))


def _follow_path(env: gym.Env, discrete: bool, max_steps: int = 400) -> dict:
    """A scripted policy: steer towards the farthest point of the shortest path, up to 1 m
    ahead, that the robot can reach in a straight line."""
    u = env.unwrapped
    path = u.shortest_path()
    info: dict = {}
    k = 0
    for _ in range(max_steps):
        pose = u.robot_pose
        window = path[k : k + 12]
        k += int(np.argmin(np.hypot(*(window - pose.xy).T)))
        ahead = k
        for m in range(k + 1, min(k + 11, len(path))):
            if _clear(u.world, pose.xy, path[m]):
                ahead = m
        tx, ty = path[ahead]
        bearing = wrap_angle(math.atan2(ty - pose.y, tx - pose.x) - pose.yaw)
        if discrete:
            if info and info["distance_to_goal"] <= u.success_distance:
                action = STOP
            elif abs(bearing) > TURN_STEP_RAD / 2:
                action = TURN_LEFT if bearing > 0 else 3
            else:
                action = MOVE_FORWARD
        else:
            turn = np.clip(bearing / (u.max_turn * u.control_dt), -1, 1)
            forward = max(0.0, math.cos(bearing)) ** 4 * 0.6
            action = np.array([forward, turn], np.float32)
        _, _, term, trunc, info = env.step(action)
        if term or trunc:
            break
    return info


@pytest.mark.parametrize("discrete", [False, True], ids=["box", "discrete"])
def test_shortest_path_policy_reaches_goal_with_spl_near_one(discrete):
    env = _make(discrete_actions=discrete)
    env.reset(seed=7)
    info = _follow_path(env, discrete)
    assert info["is_success"] and info["collisions"] == 0
    assert info["spl"] > 0.9
    env.close()


def test_street_shortest_path_policy_succeeds():
    env = _make(ENV_IDS[1])
    env.reset(seed=3)
    info = _follow_path(env, discrete=False)
    assert info["is_success"] and info["spl"] > 0.9
    env.close()


def test_segments_blocked_against_a_hand_grid():
    occ = np.zeros((10, 10), bool)
    occ[4:6, 5] = True  # x in [0.5, 0.6), y in [0.4, 0.6)
    grid = OccupancyGrid(occ, 0.0, 0.0, 0.1)
    starts = np.array([[0.05, 0.45], [0.05, 0.85], [0.05, 0.05], [-0.3, 0.45], [0.95, 0.95]])
    blocked = grid.segments_blocked(starts, (0.95, 0.45))
    # through the wall; passing above it; passing below it; starting outside; ending beside it
    assert blocked.tolist() == [True, False, False, True, False]
    alone = [grid.segments_blocked(s, (0.95, 0.45))[0] for s in starts]
    assert alone == blocked.tolist()


def _drive_at_goal(env: gym.Env, max_steps: int = 300) -> dict:
    """The blind control: turn towards the goal, then drive straight at it."""
    u = env.unwrapped
    info: dict = {}
    for _ in range(max_steps):
        pose = u.robot_pose
        bearing = wrap_angle(math.atan2(u.goal[1] - pose.y, u.goal[0] - pose.x) - pose.yaw)
        turn = np.clip(bearing / (u.max_turn * u.control_dt), -1, 1)
        forward = 0.8 if abs(bearing) < 0.1 else 0.0
        _, _, term, trunc, info = env.step(np.array([forward, turn], np.float32))
        if term or trunc:
            break
    return info


def test_street_episodes_put_an_obstacle_on_the_straight_line():
    env = _make(ENV_IDS[1], terminate_on_collision=True, obs_keys=("pointgoal",))
    u = env.unwrapped
    assert u.blocked_straight_line and not _make().unwrapped.blocked_straight_line
    for seed in range(3):
        env.reset(seed=seed)
        start = u.robot_pose
        assert u.world.free_space.segments_blocked(start.xy, u.goal)[0]
        assert len(u.shortest_path()) > 1  # and still reachable round the obstacle
        info = _drive_at_goal(env)
        assert info["collision_ended"] and not info["is_success"], seed
    # Off, the same seed can draw a clear straight line (the previous episodes).
    free = _make(ENV_IDS[1], blocked_straight_line=False).unwrapped
    clear = 0
    for seed in range(6):
        free.reset(seed=seed)
        clear += not free.world.free_space.segments_blocked(free.robot_pose.xy, free.goal)[0]
    assert clear > 0
    env.close()


def test_textured_props_change_the_look_of_the_street_props_only():
    """``textured_props``: every cone, barrel, crate and barrier gets a texture of its colour
    with real contrast (the flat colours have none), and the world's geometry, free space and
    every other material are those of the flat-coloured world of the same seed."""
    import mujoco

    from envs.nav_world import NavWorld

    flat, textured = NavWorld("street", 101), NavWorld("street", 101, textured_props=True)
    a, b = flat.model, textured.model
    for field in ("geom_type", "geom_size", "geom_pos", "geom_quat"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    np.testing.assert_array_equal(flat.free_space.occupied, textured.free_space.occupied)
    rgb = mujoco.mjtTextureRole.mjTEXROLE_RGB
    props = [
        g for g in range(a.ngeom)
        if a.geom_matid[g] >= 0 and a.mat(a.geom_matid[g]).name.startswith("nav_")
    ]  # fmt: skip
    assert len(props) == 8 + 2  # street_obstacles and the two barriers
    for g in props:
        assert a.mat_texid[a.geom_matid[g], rgb] == -1  # flat: no texture
        tex = b.mat_texid[b.geom_matid[g], rgb]
        assert tex >= 0 and b.mat(b.geom_matid[g]).name.startswith("nav_")
        n = b.tex_height[tex] * b.tex_width[tex] * b.tex_nchannel[tex]
        pixels = b.tex_data[b.tex_adr[tex] : b.tex_adr[tex] + n].astype(float)
        assert pixels.std() > 10, b.mat(b.geom_matid[g]).name

    def texture(m, g):  # by name: the robot's textures come after the props' in the model
        tex = m.mat_texid[m.geom_matid[g], rgb] if m.geom_matid[g] >= 0 else -1
        return m.tex(tex).name if tex >= 0 else None

    others = [g for g in range(a.ngeom) if g not in props]
    assert [texture(a, g) for g in others] == [texture(b, g) for g in others]


def test_start_clearance_keeps_drawn_starts_away_from_obstacles():
    env = _make(start_clearance=0.8, obs_keys=("pointgoal",))
    u = env.unwrapped
    for seed in range(4):
        env.reset(seed=seed)
        p = u.robot_pose
        occupied = np.argwhere(u.world.occupancy.occupied)
        centres = np.stack(u.world.occupancy.to_world(occupied[:, 0], occupied[:, 1]), 1)
        assert np.hypot(*(centres - p.xy).T).min() >= 0.8 - 0.05  # to the cells' centres
    with pytest.raises(ValueError, match="start_clearance"):
        _make(start_clearance=-1.0)
    env.close()


def test_driving_into_a_wall_collides_without_success():
    env = _make()
    env.reset(seed=0)
    infos = [env.step(np.array([1.0, 0.0], np.float32))[4] for _ in range(120)]
    last = infos[-1]
    assert last["collisions"] > 0 and not last["is_success"]
    assert all(i["reward_collision"] < 0 for i in infos if i["collided"])
    # Stuck against the wall, the robot no longer moves forward.
    assert infos[-1]["path_length"] == infos[-2]["path_length"]
    assert not any(i["collision_ended"] for i in infos)  # collisions end nothing by default
    env.close()


def test_a_collision_ends_the_episode_as_a_failure_when_asked():
    env = _make(terminate_on_collision=True)
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated) and steps < 120:
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        steps += 1
    assert terminated and not truncated and steps < 120
    assert info["collided"] and info["collision_ended"] and info["collisions"] == 1
    assert not info["is_success"] and info["spl"] == 0.0 and info["reward_collision"] < 0
    env.close()


def test_free_poses_have_no_contacts_and_blocked_moves_stop_short():
    env = _make()
    env.reset(seed=0)
    world = env.unwrapped.world
    rng = np.random.default_rng(0)
    free = np.argwhere(~world.free_space.occupied)
    from envs.nav_world import Pose2D

    for i, j in free[rng.choice(len(free), 40, replace=False)]:
        x, y = world.free_space.to_world(i, j)
        world.set_pose(Pose2D(x, y, rng.uniform(-np.pi, np.pi)))
        assert world.robot_contacts() == 0, (x, y)
    # Deep inside an obstacle the robot's geoms do touch the scene.
    occ = np.argwhere(world.occupancy.occupied)
    i, j = occ[len(occ) // 2]
    world.set_pose(Pose2D(*world.occupancy.to_world(i, j), 0.0))
    assert world.robot_contacts() > 0
    env.close()


def test_poses_on_the_edge_of_free_space_have_no_contacts():
    """Collisions are tested on the geometry's clearance field: the poses it calls free nearest
    to the obstacles still have no contact, and those well inside the robot's radius have."""
    from envs.nav_world import ROBOT_RADIUS, Pose2D

    env = _make()
    env.reset(seed=0)
    world = env.unwrapped.world
    grid, clearance = world._collision
    rng = np.random.default_rng(0)
    edge = np.argwhere((clearance >= ROBOT_RADIUS + 1.5 * grid.res)
                       & (clearance < ROBOT_RADIUS + 2.5 * grid.res))  # fmt: skip
    for i, j in edge[rng.choice(len(edge), 60, replace=False)]:
        x, y = grid.to_world(i, j)
        assert world.is_free(x, y)
        world.set_pose(Pose2D(x, y, rng.uniform(-np.pi, np.pi)))
        assert world.robot_contacts() == 0, (x, y)
    inside = np.argwhere((clearance > 0) & (clearance < 0.1))
    for i, j in inside[rng.choice(len(inside), 20, replace=False)]:
        x, y = grid.to_world(i, j)
        assert not world.is_free(x, y)
        world.set_pose(Pose2D(x, y, rng.uniform(-np.pi, np.pi)))
        assert world.robot_contacts() > 0, (x, y)
    env.close()


def test_collisions_keep_the_robot_a_radius_from_a_wall_not_a_grid_cell_more():
    """Beside the room's outer wall (inner face at x = WALL_T / 2), the robot's centre may come
    to its radius and a few centimetres; the old occupancy-grid test kept it 0.1 m further."""
    from envs.nav_world import ROBOT_RADIUS, NavWorld
    from envs.scenes.indoor import WALL_T

    exact = NavWorld("indoor", 100, texture_size=16, rooms=(1, 1))
    grid = NavWorld("indoor", 100, texture_size=16, rooms=(1, 1), collision_resolution=0)
    face = WALL_T / 2
    occ = exact.occupancy
    x0, y1 = exact.scene.layout["bounds"][0], exact.scene.layout["bounds"][3]
    # A stretch of the wall with nothing else within a metre of it.
    ys = [y for y in np.arange(1.0, y1 - 1.0, 0.1)
          if not any(not occ.is_free(x, y + dy) for x in np.arange(0.2, 1.2, 0.05)
                     for dy in np.arange(-1.0, 1.01, 0.1))]  # fmt: skip
    assert ys, "no clear stretch of wall in the test scene"
    y = ys[len(ys) // 2]
    assert exact.is_free(x0 + face + ROBOT_RADIUS + 0.06, y)
    assert not exact.is_free(x0 + face + ROBOT_RADIUS - 0.01, y)
    assert not grid.is_free(x0 + face + ROBOT_RADIUS + 0.06, y)
    assert grid.is_free(x0 + face + ROBOT_RADIUS + 0.2, y)
    with pytest.raises(ValueError, match="collision_resolution"):
        NavWorld("indoor", 100, texture_size=16, rooms=(1, 1), collision_resolution=-1)


def test_options_fix_start_and_goal_and_bad_ones_raise():
    env = _make()
    env.reset(seed=0)
    u = env.unwrapped
    start = (*u.robot_pose.xy, 0.3)
    goal = u.goal
    obs, info = env.reset(options={"start": start, "goal": goal, "scene_seed": 3})
    assert u.robot_pose.x == pytest.approx(start[0]) and u.goal == pytest.approx(goal)
    occupied = np.argwhere(u.world.occupancy.occupied)[0]
    wall = u.world.occupancy.to_world(*occupied)
    with pytest.raises(ValueError, match="free space"):
        env.reset(options={"start": (*wall, 0.0)})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"goal_xy": goal})
    env.close()


def test_refused_resets_leave_the_env_usable_and_uncounted():
    env = _make(episodes_per_scene=2, obs_keys=("pointgoal",))
    u = env.unwrapped
    env.reset(seed=0)
    scene, count = u._world_seed, u._episodes_in_scene
    for bad in (-1, 2.5, "3", True):
        with pytest.raises(ValueError, match="scene_seed"):
            env.reset(options={"scene_seed": bad})
    occupied = np.argwhere(u.world.occupancy.occupied)[0]
    with pytest.raises(ValueError, match="free space"):
        env.reset(options={"start": (*u.world.occupancy.to_world(*occupied), 0.0)})
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, np.float32))  # no episode after a refused reset
    assert (u._world_seed, u._episodes_in_scene) == (scene, count)
    env.reset()  # the scene's second episode: still the same scene
    assert u._world_seed == scene and u._episodes_in_scene == 2
    env.step(np.zeros(2, np.float32))
    env.reset(options={"scene_seed": np.int64(5)})
    assert u._world_seed == 5
    env.close()


def test_discrete_actions_in_every_accepted_form():
    env = _make(discrete_actions=True, obs_keys=("pointgoal",))
    for action in (MOVE_FORWARD, np.int64(MOVE_FORWARD), np.array(MOVE_FORWARD),
                   np.array([MOVE_FORWARD]), np.array([MOVE_FORWARD], np.int32)):  # fmt: skip
        env.reset(seed=1)
        x0 = env.unwrapped.robot_pose.xy
        env.step(action)
        assert np.linalg.norm(env.unwrapped.robot_pose.xy - x0) == pytest.approx(FORWARD_STEP_M)
    for bad, message in ((np.array([1, 2]), "one integer"), (1.0, "one integer"),
                         (np.array([True]), "one integer"), (7, "0..3")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            env.step(bad)
    env.close()


def test_bad_actions_and_arguments():
    env = _make()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="NaN"):
        env.step(np.array([np.nan, 0.0], np.float32))
    with pytest.raises(ValueError, match="2 values"):
        env.step(np.zeros(3, np.float32))
    env.close()
    # Out of range is clipped: the same motion as full speed.
    a, b = _make(), _make()
    a.reset(seed=5)
    b.reset(seed=5)
    a.step(np.array([7.0, -3.0], np.float32))
    b.step(np.array([1.0, -1.0], np.float32))
    assert a.unwrapped.robot_pose == b.unwrapped.robot_pose
    a.close()
    b.close()
    d = _make(discrete_actions=True)
    d.reset(seed=0)
    with pytest.raises(ValueError, match="0..3"):
        d.step(4)
    d.close()
    with pytest.raises(ValueError, match="unknown observation keys"):
        PointNavEnv(obs_keys=("rgb", "lidar"))
    with pytest.raises(ValueError, match="unknown scene"):
        PointNavEnv(scene="forest")
    with pytest.raises(ValueError, match="depth encoding"):
        PointNavEnv(depth_encoding="png")


def test_render_top_down_shows_robot_path_and_goal():
    env = _make(render_mode="rgb_array")
    env.reset(seed=7)
    for _ in range(5):
        env.step(np.array([0.5, 0.2], np.float32))
    img = env.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3
    colours = {tuple(c) for c in img.reshape(-1, 3)[::7]}
    assert (40, 170, 60) in colours  # goal
    assert (30, 60, 200) in colours  # robot
    env.close()


def test_an_env_left_open_at_exit_prints_nothing():
    import os
    import subprocess
    import sys

    code = (
        "from envs.pointnav import PointNavEnv\n"
        "env = PointNavEnv(height=16, width=32, texture_size=16, rooms=(1, 1))\n"
        "env.reset(seed=0)\n"  # never closed: the renderer goes at interpreter exit
    )
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       timeout=300)  # fmt: skip
    assert r.returncode == 0 and r.stderr == "", r.stderr


@pytest.mark.parametrize(
    "env_id, nearest_floor", [(ENV_IDS[0], 1.5), (ENV_IDS[1], 2.0)], ids=["indoor", "street"]
)
def test_robot_camera_sees_the_floor_just_ahead(env_id, nearest_floor):
    """The robot rig, not the dataset rig: with free floor ahead, the bottom image row is the
    ray-floor intersection of the rig's height, pitch and field of view, and it lies within
    ``nearest_floor`` metres of the base (the KITTI-like rig sees the road only from 6.4 m)."""
    from depth.geometry import intrinsics_from_fovy
    from envs.scenes.config import ROBOT_RIGS

    env = _make(env_id, obs_keys=("depth",), depth_encoding="float")
    u = env.unwrapped
    env.reset(seed=0)
    rig, grid = u.world.scene.rig, u.world.occupancy
    default = ROBOT_RIGS["street" if "Street" in env_id else "indoor"]
    assert abs(rig.height - default.height) <= 0.05 and abs(rig.pitch_deg - default.pitch_deg) <= 2
    # A start facing 3 m of free floor, 0.6 m to either side.
    ahead = np.stack(np.meshgrid(np.linspace(0.3, 3.0, 28), np.linspace(-0.6, 0.6, 13)), -1)
    found = None
    free = u.world.free_space  # cells the robot's centre may take
    for i, j in np.argwhere(~free.occupied)[::7]:
        x, y = free.to_world(i, j)
        for yaw in np.linspace(-math.pi, math.pi, 8, endpoint=False):
            c, s = math.cos(yaw), math.sin(yaw)
            px = x + c * ahead[..., 0] - s * ahead[..., 1]
            py = y + s * ahead[..., 0] + c * ahead[..., 1]
            if all(grid.is_free(a, b) for a, b in zip(px.ravel(), py.ravel(), strict=True)):
                found = (x, y, yaw)
                break
        if found:
            break
    assert found is not None
    obs, _ = env.reset(seed=0, options={"start": found})
    depth = obs["depth"][..., 0]
    H, W = depth.shape
    K = intrinsics_from_fovy(rig.fovy_deg, H, W)
    p = math.radians(rig.pitch_deg)
    ray_down = (H - 1 - K[1, 2]) / K[1, 1]
    floor_z = rig.height / (math.sin(p) + ray_down * math.cos(p))  # planar depth of the floor
    centre = depth[H - 1, W // 4 : 3 * W // 4]
    # Painted road markings stand a few millimetres proud of the road: most pixels, not all.
    assert np.mean(np.abs(centre / floor_z - 1) < 1e-3) >= 0.9
    forward = 0.155 + floor_z * (math.cos(p) - ray_down * math.sin(p))  # from the base centre
    assert forward < nearest_floor
    env.close()
