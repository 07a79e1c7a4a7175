"""The planner's waypoint as an observation: a controller that only steers at it reaches the
goal, without depth it is the goal's straight line, and PPO trains and evaluates with it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agents.env_factory import _waypoint, make_eval_env, make_train_env
from agents.observations import ObsConfig
from agents.planner import MappingPlanner, PlannerConfig, network_settings
from agents.waypoint import PlannerWaypoint
from envs.nav_world import ROBOT_RADIUS
from simdepth.errors import UserError

pytestmark = pytest.mark.usefixtures("one_torch_thread")
ROOM = dict(rooms="1x1", texture_size=16, max_episode_steps=150, scene_seeds="100")


def _steer(waypoint: np.ndarray) -> np.ndarray:
    """Turn towards the waypoint; drive when facing it."""
    bearing = float(waypoint[1])
    turn = float(np.clip(bearing / math.radians(22.5), -1, 1))
    return np.array([max(0.0, math.cos(bearing)) ** 4, turn], np.float32)


@pytest.mark.parametrize("seed", [2, 3])
def test_steering_at_the_waypoint_reaches_the_goal(seed):
    # Multi-room episodes whose goal lies behind walls: the same controller steering at the
    # goal's own bearing collides, steering at the waypoint gets there.
    cfg = ObsConfig(obs="true-depth", waypoint=True, texture_size=16, max_episode_steps=200,
                    scene_seeds="100")  # fmt: skip
    env = make_eval_env(cfg)
    assert isinstance(env, PlannerWaypoint)
    outcome = {}
    for key in ("pointgoal", "waypoint"):
        obs, info = env.reset(seed=seed)
        done = False
        while not done:
            obs, _, terminated, truncated, info = env.step(_steer(obs[key]))
            done = terminated or truncated
        outcome[key] = (info["is_success"], info["collisions"])
    env.close()
    assert outcome["waypoint"] == (True, 0), outcome
    assert outcome["pointgoal"][0] is False, outcome


def test_the_waypoint_is_the_planners_own_steering_point():
    # The wrapper's planner, fed the same observations and actions, steers where it points.
    env = make_eval_env(ObsConfig(obs="true-depth", waypoint=True, **ROOM))
    obs, _ = env.reset(seed=1)
    twin = MappingPlanner(PlannerConfig(scan=False))
    twin.reset(env)
    for _ in range(12):
        action = twin(obs)  # the twin's own update and drive, from the same depth
        pos, yaw = twin.pose()
        d = twin._target(twin.blocked(ROBOT_RADIUS + twin.config.map_resolution)) - pos
        bearing = math.atan2(d[1], d[0]) - yaw
        got = obs["waypoint"]
        assert got[0] == pytest.approx(np.linalg.norm(d), abs=1e-5)
        assert math.cos(got[1] - bearing) == pytest.approx(1.0, abs=1e-9)
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            break
    env.close()


def test_without_depth_the_waypoint_is_the_goal_line():
    cfg = ObsConfig(obs="noisy-depth", noise_missing=1.0, waypoint=True, **ROOM)
    env = make_eval_env(cfg)
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        dist, bearing = obs["pointgoal"]
        # An empty map: the path runs straight at the goal (to within a map cell's angle).
        cell = env.planner.config.map_resolution
        assert abs(math.sin(obs["waypoint"][1] - bearing)) <= 2 * cell / min(1.0, dist) + 1e-6
        obs, *_ = env.step(np.array([0.0, 0.5], np.float32))
    env.close()


@pytest.mark.parametrize("residual", [False, True])
def test_ppo_trains_and_evaluates_on_the_waypoint(tmp_path, residual):
    from agents.baseline import EvalConfig
    from agents.eval_agent import evaluate_agent, load_agent
    from agents.train_agent import AgentConfig, train_agent

    obs = ObsConfig(obs="true-depth", waypoint=True, residual=residual, height=48, width=64,
                    **ROOM)  # fmt: skip
    cfg = AgentConfig(out=str(tmp_path / "run"), steps=128, eval_every=0, progress=False,
                      envs=2, vec="dummy", n_steps=64, batch_size=64, n_epochs=1, cnn_dim=32,
                      log_std_init=-1.0, image_pool=2)  # fmt: skip
    train_agent(obs, cfg)
    model, loaded = load_agent(tmp_path / "run")
    keys = {"depth", "pointgoal", "waypoint", *(("planner_action",) if residual else ())}
    assert set(model.observation_space.spaces) == keys
    assert loaded.waypoint and loaded.residual == residual
    # The Gaussian's log std starts where asked (two minibatch steps move it a little).
    assert model.policy.log_std.detach().mean().item() == pytest.approx(-1.0, abs=0.05)
    assert model.policy.features_extractor.pool == 2
    ev = EvalConfig(episodes=1, seed=0, eval_scene_seeds="100", out=str(tmp_path / "ev"),
                    video_episodes=0, progress=False)  # fmt: skip
    result = evaluate_agent(tmp_path / "run", ev)
    assert result["summary"]["episodes"] == 1


def test_waypoint_training_on_predicted_depth_maps_the_prediction():
    from envs.wrappers import PredictedDepth

    cfg = ObsConfig(obs="pred-depth", depth_checkpoint="indoor", waypoint=True, **ROOM)
    venv = make_train_env(cfg, 1, 0, subprocess=False)
    obs = venv.reset()
    assert set(obs) == {"depth", "pointgoal", "waypoint"}
    env = venv.envs[0]
    wrapper = env.get_wrapper_attr("planner")  # the waypoint's planner...
    # ... with the filters measured for each world's network (the street's bottom rows too)
    assert wrapper.config.depth_filter == 5 and wrapper.config.depth_error == 0.1
    assert wrapper.config.edge_filter == 0.12 and wrapper.config.edge_rows
    assert wrapper.config.bottom_rows == 0
    # On the street's network the waypoint leaves the bottom rows off the map as well.
    street = ObsConfig(obs="pred-depth", depth_checkpoint="street", waypoint=True,
                       env_id="SimDepth/PointNav-Street-v0", texture_size=16, scene_seeds="100")  # fmt: skip
    street_env = _waypoint(make_eval_env(ObsConfig(obs="true-depth", **ROOM)), street)
    config = street_env.planner.config
    street_env.close()
    assert config.bottom_rows == 4 and config.edge_filter == 0.12
    assert network_settings(street.env_id)["bottom_rows"] == 4
    chain, e = [], env
    while hasattr(e, "env"):
        chain.append(type(e).__name__)
        e = e.env
    # ... maps what the depth network predicts: it wraps the prediction, in the environment
    assert chain.index("PlannerWaypoint") < chain.index("PredictedDepth")
    pred = next(w for w in _wrappers(env) if isinstance(w, PredictedDepth))
    rgb = pred.env.unwrapped._get_obs()["rgb"]
    want = pred.prediction.apply({"rgb": rgb[None]}, None)[0]["depth"][0]
    assert np.array_equal(obs["depth"][0], want)
    venv.close()
    with pytest.raises(UserError, match="not rgb"):
        ObsConfig(obs="rgb", waypoint=True)


def _wrappers(env):
    while hasattr(env, "env"):
        yield env
        env = env.env


def test_the_policy_reads_depth_pooled_to_its_nearest_readings():
    import torch
    from gymnasium import spaces

    from agents.extractor import DepthGoalExtractor

    space = spaces.Dict({"depth": spaces.Box(0, 255, (1, 64, 96), np.uint8),
                         "pointgoal": spaces.Box(-1e3, 1e3, (2,), np.float32)})  # fmt: skip
    ext = DepthGoalExtractor(space, cnn_dim=8, pool=4)
    seen = []
    ext.cnn.register_forward_hook(lambda m, i, o: seen.append(i[0]))
    depth = torch.full((1, 1, 64, 96), 0.8)
    depth[..., 10] = 0.2  # a one-pixel pole
    depth[..., 40:44, 40:44] = 0.0  # a block with no reading at all
    depth[..., 0, 0] = 0.0  # one missing pixel among readings
    ext({"depth": depth, "pointgoal": torch.tensor([[2.0, 0.3]])})
    (pooled,) = seen
    assert pooled.shape == (1, 1, 16, 24)
    assert torch.all(pooled[..., 2] == 0.2)  # the pole's column keeps its depth
    assert pooled[0, 0, 10, 10] == 1.0  # no reading: far, not near
    assert pooled[0, 0, 0, 0] == 0.8
    with pytest.raises(ValueError, match="smaller than 16x16"):
        DepthGoalExtractor(space, pool=8)


def test_a_path_down_to_its_last_point_is_kept():
    # Only the goal left, beside the robot: the check of the path ahead has no cells to check
    # (an empty index array once raised IndexError here).
    env = make_eval_env(ObsConfig(obs="true-depth", waypoint=True, **ROOM))
    env.reset(seed=0)
    planner = env.planner
    pos, _ = planner.pose()
    planner.path_w = pos[None] + np.array([[0.05, 0.0]])
    planner._since_plan, planner._no_path = 0, False
    assert planner.waypoint()[0] == pytest.approx(0.05, abs=1e-6)
    env.close()


@pytest.mark.parametrize("shield", [False, True])
def test_the_shield_keeps_a_robot_driving_at_a_wall_off_it(shield):
    cfg = ObsConfig(obs="true-depth", waypoint=True, shield=shield, terminate_on_collision=False,
                    **ROOM)  # fmt: skip
    env = make_eval_env(cfg)
    env.reset(seed=0)
    collisions = 0
    for _ in range(60):  # full speed ahead, whatever is there
        _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
        collisions = info["collisions"]
        if terminated or truncated:
            break
    env.close()
    assert (collisions == 0) if shield else (collisions > 0)
    if shield:  # nor does it reverse, blind, into what is behind
        env = make_eval_env(cfg)
        env.reset(seed=0)
        _, _, _, _, info = env.step(np.array([-1.0, 0.3], np.float32))
        assert info["path_length"] == 0.0
        env.close()
    with pytest.raises(UserError, match="add --waypoint"):
        ObsConfig(shield=True)


def test_the_steering_shield_drives_a_straight_ahead_policy_round_walls():
    """A policy that only ever asks for full speed straight ahead: the shield that turns on the
    spot with the policy's own (zero) turn leaves it standing at the first wall; the steering
    one drives it on along the walls, without a collision."""
    travelled = {}
    for steer in (False, True):
        cfg = ObsConfig(obs="true-depth", waypoint=True, shield=True, shield_steer=steer,
                        terminate_on_collision=False, **ROOM)  # fmt: skip
        env = make_eval_env(cfg)
        env.reset(seed=0)
        lengths = []
        for _ in range(80):
            _, _, terminated, truncated, info = env.step(np.array([1.0, 0.0], np.float32))
            lengths.append(info["path_length"])
            assert info["collisions"] == 0
            if terminated or truncated:
                break
        env.close()
        travelled[steer] = (lengths[-1], lengths[-1] - lengths[len(lengths) // 2])
    assert travelled[False][1] == pytest.approx(0.0, abs=1e-6), travelled  # stood still
    assert travelled[True][1] > 0.5 and travelled[True][0] > travelled[False][0] + 1.0, travelled


@pytest.mark.slow  # 81 s of the default suite on an AVX2-only CPU; make test-slow runs it
def test_ppo_pointnav_experiment_runs_end_to_end(tmp_path):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "ppo"
    argv = [sys.executable, "-m", "experiments.ppo_pointnav", "--quick", "--no-progress",
            "--out", str(out)]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    r = subprocess.run(argv, cwd=root, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    runs = json.loads((out / "ppo_pointnav.json").read_text())["runs"]
    assert [x["condition"] for x in runs] == ["exact", "no depth"]
    for x in runs:
        assert x["steps"] >= 128 and x["eval"]["episodes"] == 1
        assert x["curves"]["success_rate"]  # read back from the run's TensorBoard log
    blind = json.loads((out / "no_depth__seed0" / "config.json").read_text())["obs"]
    assert blind["obs"] == "noisy-depth" and blind["noise_missing"] == 1.0 and blind["waypoint"]
    assert (out / "ppo_pointnav.png").is_file()
    assert "| exact | 0 |" in (out / "ppo_pointnav.md").read_text()
    # Run again, it trains and evaluates nothing anew.
    kept = {p: p.stat().st_mtime_ns for p in out.rglob("*.zip")}
    r = subprocess.run(argv, cwd=root, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "train-agent" not in r.stderr and "eval-agent" not in r.stderr
    assert kept == {p: p.stat().st_mtime_ns for p in out.rglob("*.zip")}
    # A larger budget trains the same agents on and evaluates them again.
    more = [*argv, "--conditions", "exact", "--steps", "256"]
    r = subprocess.run(more, cwd=root, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "--resume" in r.stderr
    (run,) = json.loads((out / "ppo_pointnav.json").read_text())["runs"]
    assert run["steps"] >= 256 and (out / "exact__seed0" / "eval1_step256").is_dir()
    # --report trains nothing: a seed never trained is left out, the others are reported.
    report = [sys.executable, "-m", "experiments.ppo_pointnav", "--no-progress", "--out", str(out),
              "--report", "--seeds", "0", "1", "--episodes", "1"]  # fmt: skip
    r = subprocess.run(report, cwd=root, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "train-agent" not in r.stderr and "seed1: not trained, left out" in r.stderr
    runs = json.loads((out / "ppo_pointnav.json").read_text())["runs"]
    assert [(x["condition"], x["seed"]) for x in runs] == [("exact", 0), ("no depth", 0)]


def test_a_residual_policy_of_zeros_drives_as_the_planner_does():
    # The residual waypoint adds the agent's action to the planner's own next action: zeros
    # drive the robot exactly where the planner driving itself takes it, and the observation
    # holds that action.
    # A multi-room episode (as the steering test's): paths long enough that the planner keeps
    # a plan between its replans.
    world = dict(texture_size=16, max_episode_steps=200, scene_seeds="100")
    cfg = ObsConfig(obs="true-depth", waypoint=True, residual=True, **world)
    env = make_eval_env(cfg)
    assert env.residual and "planner_action" in env.observation_space.spaces
    assert cfg.policy_keys == ("depth", "pointgoal", "waypoint", "planner_action")
    obs, _ = env.reset(seed=2)
    twin = make_eval_env(ObsConfig(obs="true-depth", **world))
    tobs, _ = twin.reset(seed=2)
    planner = MappingPlanner(PlannerConfig(scan=False))
    planner.reset(twin)
    moved = 0.0
    kept = 0
    for _ in range(60):
        want = planner(tobs)
        np.testing.assert_array_equal(obs["planner_action"], want)
        # the same planner state: one steering (and replanning) step per environment step
        assert env.planner._since_plan == planner._since_plan
        kept += planner._since_plan > 0
        np.testing.assert_array_equal(env.planner.path_w, planner.path_w)
        obs, _, term, trunc, info = env.step(np.zeros(2, np.float32))
        tobs, _, tterm, ttrunc, tinfo = twin.step(want)
        np.testing.assert_array_equal(obs["depth"], tobs["depth"])
        np.testing.assert_array_equal(obs["pointgoal"], tobs["pointgoal"])
        moved += float(want[0])
        if term or trunc:
            assert tterm or ttrunc
            break
    assert moved > 2.0 and kept > 5  # it drove, and on a kept plan between replans
    # A non-zero residual changes what is driven: a full left turn on top of the planner's.
    before = obs["pointgoal"].copy()
    obs, *_ = env.step(np.array([-1.0, 1.0], np.float32))
    assert not np.array_equal(obs["pointgoal"], before)
    env.close()
    twin.close()
    with pytest.raises(UserError, match="--residual"):
        ObsConfig(obs="true-depth", residual=True)
