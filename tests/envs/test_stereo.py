"""The stereo yardstick: SGBM depth (``depth.stereo``) on a hand-made pair of known disparity
and on the robot rig's rendered frames against the exact depth, the ``StereoDepth`` wrapper
(encodings, fills, errors), the ``stereo-depth`` and ``fused-depth`` observation kinds, and a
short run of the mapping planner on ``stereo-depth``."""

from __future__ import annotations

import json

import cv2
import gymnasium as gym
import numpy as np
import pytest
import torch

import envs  # noqa: F401  (registers the ids)
from agents.observations import ObsConfig
from depth.metrics import MIN_DEPTH, valid_mask
from depth.stereo import StereoConfig, disparity_to_depth, sgbm_depth, sgbm_disparity
from envs.camera import camera_intrinsics
from envs.depth_encoding import NAV_MAX_DEPTH, encode_depth
from envs.pointnav import PointNavEnv
from envs.wrappers import StereoDepth
from envs.wrappers.stereo import encode_stereo
from simdepth.errors import UserError

STEREO_KEYS = ("rgb", "stereo_rgb", "depth", "pointgoal")
SMALL = dict(height=48, width=160, scene_seeds=(100,), rooms=(2, 1), texture_size=64)

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _textured(h: int, w: int, seed: int = 0) -> np.ndarray:
    """A random texture (uint8 (H, W, 3)) with structure at several scales, as SGBM needs."""
    rng = np.random.default_rng(seed)
    img = np.zeros((h, w), np.float32)
    for s in (1, 2, 4, 8):
        noise = rng.random((h // s + 1, w // s + 1)).astype(np.float32)
        img += cv2.resize(noise, (w, h), interpolation=cv2.INTER_LINEAR)[:h, :w]
    img = (255 * (img - img.min()) / np.ptp(img)).astype(np.uint8)
    return np.repeat(img[..., None], 3, axis=2)


@pytest.mark.parametrize("pad_left", [True, False])
@pytest.mark.parametrize("shift", [7, 20])
def test_fronto_parallel_plane_of_known_disparity(shift, pad_left):
    """A plane at depth ``fx * b / d`` seen by a rectified pair: the right image is the left
    shifted by ``d`` pixels to the left (``x_right = x_left - d``)."""
    h, w, fx, baseline = 96, 320, 100.0, 0.2
    wide = _textured(h, w + shift)
    left, right = wide[:, :w], wide[:, shift:]  # left[x] = right[x - shift]
    assert np.array_equal(left[:, shift:], right[:, : w - shift])
    config = StereoConfig(pad_left=pad_left)
    depth = sgbm_depth(left, right, fx, baseline, config=config)
    assert depth.shape == (h, w) and depth.dtype == np.float32
    known = fx * baseline / shift
    inner = depth[8:-8, config.num_disparities + 8 : -8]  # away from borders and the band
    assert (inner > 0).mean() > 0.95
    np.testing.assert_allclose(np.median(inner[inner > 0]), known, rtol=0.01)
    assert np.mean(np.abs(inner[inner > 0] - known) / known) < 0.02
    band = depth[8:-8, : config.num_disparities]  # the left band OpenCV leaves unmatched
    if pad_left:  # searched over the disparities inside the right image: x >= d
        reachable = band[:, shift + 8 :]
        assert (reachable > 0).mean() > 0.9
        np.testing.assert_allclose(np.median(reachable[reachable > 0]), known, rtol=0.01)
        # No match lands left of the right image: a reading at column x has d <= x.
        x = np.broadcast_to(np.arange(band.shape[1], dtype=np.float32), band.shape)
        assert (band[band > 0] >= fx * baseline / np.maximum(x[band > 0], 1e-6) - 1e-4).all()
    else:
        assert not band.any()
    assert (depth >= 0).all()


def test_no_match_reads_zero():
    flat = np.full((48, 160, 3), 128, np.uint8)
    assert not sgbm_depth(flat, flat, 100.0, 0.2).any()
    disp = sgbm_disparity(_textured(48, 160), flat)  # nothing of the left image on the right
    assert (disp >= 0).all() and disp.dtype == np.float32
    np.testing.assert_array_equal(
        disparity_to_depth(np.array([[-1.0, 0.0, 2.0]]), 10.0, 0.5), [[0.0, 0.0, 2.5]]
    )


def test_config_and_input_errors():
    for bad in (dict(num_disparities=50), dict(num_disparities=0), dict(block_size=4),
                dict(uniqueness_ratio=101), dict(mode="fast"), dict(p1_factor=40),
                dict(speckle_window=50, speckle_range=0)):  # fmt: skip
        with pytest.raises(ValueError, match="StereoConfig"):
            StereoConfig(**bad)
    c = StereoConfig(block_size=5, p1_factor=8, p2_factor=32)
    assert (c.p1(3), c.p2(3), c.p1(1)) == (600, 2400, 200)
    assert c.min_depth(100.0, 0.2) == pytest.approx(20.0 / (c.num_disparities - 1))
    img = _textured(32, 96)
    with pytest.raises(ValueError, match="differs in shape"):
        sgbm_depth(img, img[:, :64], 100.0, 0.2)
    with pytest.raises(ValueError, match="uint8"):
        sgbm_depth(img.astype(np.float32), img, 100.0, 0.2)
    with pytest.raises(ValueError, match="positive"):
        sgbm_depth(img, img, 100.0, 0.0)


def test_robot_rig_frames_against_exact_depth():
    """SGBM on the indoor robot rig's rendered pairs (an evaluation scene): AbsRel < 0.1 on
    the matched pixels, more than 40 % of the valid pixels matched."""
    env = PointNavEnv(scene="indoor", obs_keys=STEREO_KEYS, depth_encoding="float",
                      info_depth_true=True, scene_seeds=(101,))  # fmt: skip
    err = matched = valid = 0.0
    for i in range(4):
        obs, info = env.reset(seed=i)
        fx = float(camera_intrinsics(env.world.model, "robot/cam2", 96, 320)[0, 0])
        depth = sgbm_depth(obs["rgb"], obs["stereo_rgb"], fx, env.world.scene.rig.baseline)
        truth = info["depth_true"]
        v = valid_mask(truth, MIN_DEPTH, NAV_MAX_DEPTH["indoor"])
        m = v & (depth > 0)
        err += float(np.sum(np.abs(depth[m] - truth[m]) / truth[m]))
        matched, valid = matched + m.sum(), valid + v.sum()
    env.close()
    assert err / matched < 0.1
    assert matched / valid > 0.4


def test_wrapper_encodings_fill_and_errors():
    env = StereoDepth(gym.make("SimDepth/PointNav-Indoor-v0", obs_keys=STEREO_KEYS, **SMALL))
    space = env.observation_space
    assert space["depth"] == gym.spaces.Box(0, 255, (48, 160, 1), np.uint8)
    obs, info = env.reset(seed=0)
    assert space.contains(obs)
    fx, baseline = env.rig()
    assert baseline == pytest.approx(0.2) and 50 < fx < 54  # (24 px) / tan(~25 deg)
    metres = sgbm_depth(obs["rgb"], obs["stereo_rgb"], fx, baseline)
    np.testing.assert_array_equal(obs["depth"], encode_stereo(metres, "uint8", 10.0))
    levels = obs["depth"][..., 0]
    assert ((levels == 0) == (metres == 0)).all()  # level 0 exactly where nothing matched
    assert 0 < info["stereo_matched"] == pytest.approx((metres > 0).mean())
    obs, *_, info = env.step(env.action_space.sample())
    assert space.contains(obs) and "stereo_matched" in info
    env.close()

    # float encoding: metres, 0 = no match
    env = StereoDepth(gym.make("SimDepth/PointNav-Indoor-v0", obs_keys=STEREO_KEYS,
                               depth_encoding="float", **SMALL))  # fmt: skip
    obs, _ = env.reset(seed=0)
    assert obs["depth"].dtype == np.float32
    np.testing.assert_allclose(obs["depth"][..., 0], np.minimum(metres, 100.0), rtol=1e-6)
    env.close()

    # fill="incoming": the env's own depth where SGBM has no match; mode="add" beside it
    base = gym.make("SimDepth/PointNav-Indoor-v0", obs_keys=STEREO_KEYS, info_depth_true=True,
                    **SMALL)  # fmt: skip
    env = StereoDepth(StereoDepth(base, mode="add"), fill="incoming")
    obs, info = env.reset(seed=0)
    stereo, fused = obs["depth_stereo"][..., 0], obs["depth"][..., 0]
    true = encode_depth(info["depth_true"], "uint8", 10.0)[..., 0]
    np.testing.assert_array_equal(fused, np.where(stereo > 0, stereo, true))
    assert (fused > 0).all()  # the exact depth has a reading everywhere
    env.close()

    # no stereo pair, bad arguments
    with pytest.raises(ValueError, match="'stereo_rgb'.*obs_keys"):
        StereoDepth(gym.make("SimDepth/PointNav-Indoor-v0", **SMALL))
    no_depth = gym.make("SimDepth/PointNav-Indoor-v0", obs_keys=("rgb", "stereo_rgb"), **SMALL)
    with pytest.raises(ValueError, match="fill='incoming'"):
        StereoDepth(no_depth, fill="incoming")
    assert "depth" in StereoDepth(no_depth).observation_space.spaces  # added, uint8
    with pytest.raises(ValueError, match="unknown fill"):
        StereoDepth(no_depth, fill="nearest")
    no_depth.close()


def test_wrapper_passes_env_checker():
    from gymnasium.utils.env_checker import check_env

    env = StereoDepth(gym.make("SimDepth/PointNav-Indoor-v0", obs_keys=STEREO_KEYS, **SMALL))
    check_env(env, skip_render_check=True)
    env.close()


def test_obs_kinds_and_environments():
    from agents.env_factory import make_eval_env, make_train_env

    size = dict(height=48, width=160, texture_size=64, rooms="2x1", max_episode_steps=20)
    cfg = ObsConfig(obs="stereo-depth", scene_seeds="100", **size)
    assert cfg.stereo and not cfg.predicted and cfg.policy_keys == ("depth", "pointgoal")
    env = make_eval_env(cfg)
    assert {"rgb", "stereo_rgb", "depth", "pointgoal"} <= set(env.observation_space.spaces)
    obs, info = env.reset(seed=0)
    assert (obs["depth"] == 0).any() and "depth_true" in info  # unmatched pixels: level 0
    env.close()
    venv = make_train_env(ObsConfig(obs="stereo-depth", waypoint=True, **size), 1, 0, False)
    assert set(venv.observation_space.spaces) == {"depth", "pointgoal", "waypoint"}
    obs = venv.reset()
    assert obs["depth"].shape == (1, 48, 160, 1) and (obs["depth"] == 0).any()
    venv.close()
    with pytest.raises(UserError, match="fused-depth needs --depth-checkpoint"):
        ObsConfig(obs="fused-depth")
    with pytest.raises(UserError, match="--obs must be one of .*stereo-depth"):
        ObsConfig(obs="stereo")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    from depth.checkpoint import save_checkpoint
    from depth.networks import build_depth_net

    torch.manual_seed(0)
    net = build_depth_net("resnet18", decoder="unet", full_scale=False)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pth"
    return save_checkpoint(path, net, height=64, width=192, use_stereo=True, max_depth=10.0)


def test_fused_depth_is_stereo_where_matched_else_prediction(checkpoint):
    from agents.env_factory import make_eval_env, make_train_env
    from depth.estimator import DepthEstimator

    size = dict(height=64, width=192, texture_size=64, rooms="2x1", max_episode_steps=20)
    cfg = ObsConfig(obs="fused-depth", depth_checkpoint=str(checkpoint), scene_seeds="100",
                    depth_fast=False, **size)  # fmt: skip
    env = make_eval_env(cfg)
    obs, _ = env.reset(seed=0)
    stereo = env.stereo_metres(obs)
    est = DepthEstimator.from_checkpoint(checkpoint, fast=False)
    pred = np.round(np.minimum(est.predict(obs["rgb"])[0], 10.0) * 25.5)
    got = obs["depth"][..., 0].astype(int)
    m = stereo > 0
    assert 0 < m.mean() < 1
    np.testing.assert_array_equal(got[m], encode_stereo(stereo, "uint8", 10.0)[..., 0][m])
    assert np.abs(got[~m] - pred[~m]).max() <= 1  # the network's depth (to a uint8 level)
    env.close()
    # training: StereoDepth(mode="add") per env, the batched prediction, then the fusion
    venv = make_train_env(cfg, 1, 0, False)
    assert set(venv.observation_space.spaces) == {"depth", "pointgoal"}
    obs = venv.reset()
    assert obs["depth"].shape == (1, 64, 192, 1) and (obs["depth"] > 0).all()
    venv.step(np.zeros((1, 2), np.float32))
    venv.close()


def test_baseline_planner_on_stereo_depth(tmp_path):
    """``simdepth baseline --policy planner --obs stereo-depth`` for one short episode (in
    process: the command line builds the same configurations)."""
    from agents.baseline import EvalConfig, GapFollowerConfig, evaluate_baseline

    obs = ObsConfig(obs="stereo-depth", height=48, width=160, texture_size=64,
                    max_episode_steps=10)  # fmt: skip
    cfg = EvalConfig(episodes=1, seed=1000, eval_scene_seeds="100", out=str(tmp_path),
                     video_episodes=0, progress=False)  # fmt: skip
    summary = evaluate_baseline(obs, cfg, GapFollowerConfig(), policy="planner")["summary"]
    assert summary["episodes"] == 1 and summary["steps"] <= 10
    assert 0 < summary["depth_coverage"] < 1 and summary["depth_abs_rel"] < 0.5
    assert json.loads((tmp_path / "results.json").read_text())["summary"]["episodes"] == 1
    assert "on stereo-depth" in (tmp_path / "results.md").read_text()
