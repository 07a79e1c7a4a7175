"""Depth wrappers: spaces and dtypes, scale options against the exact depth, per-environment
and batched predictions (Gymnasium vector and SB3 VecEnv) equal, noise statistics, video,
bad input, and a short SB3 PPO run on each id with predicted depth."""

from __future__ import annotations

import math

import cv2
import gymnasium as gym
import numpy as np
import pytest
import torch
from stable_baselines3.common.vec_env import DummyVecEnv

import envs  # noqa: F401  (registers the ids)
from agents.vec_depth import VecPredictedDepth
from depth.checkpoint import save_checkpoint
from depth.estimator import DepthEstimator
from depth.networks import build_depth_net
from envs.registration import ENV_IDS
from envs.wrappers import (
    DepthNoise,
    DepthTruthMissing,
    PredictedDepth,
    PredictedDepthVector,
    RecordDepthVideo,
    depth_noise,
)

H, W = 64, 192  # camera and network size (the network's strides need multiples of 32)
FAST = dict(height=H, width=W, scene_seeds=(3,), texture_size=16, rooms=(2, 1))


# Rendering and torch threads fight on a small machine (docs/environment.md).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    net = build_depth_net("resnet18", decoder="unet", full_scale=False)
    path = tmp_path_factory.mktemp("ckpt") / "tiny.pth"
    return save_checkpoint(path, net, height=H, width=W, use_stereo=True, max_depth=10.0)


@pytest.fixture(scope="module")
def estimator(checkpoint):
    return DepthEstimator.from_checkpoint(checkpoint)


def _make(env_id: str = ENV_IDS[0], **kwargs) -> gym.Env:
    base = FAST if "Indoor" in env_id else {k: v for k, v in FAST.items() if k != "rooms"}
    return gym.make(env_id, **{**base, **kwargs})


def test_spaces_dtypes_and_values(estimator):
    env = PredictedDepth(_make(info_depth_true=True), estimator, mode="add", depth_error=True)
    space = env.observation_space
    assert set(space.spaces) == {"rgb", "depth", "depth_pred", "pointgoal"}
    assert space["depth_pred"] == space["depth"]  # same encoding as the true depth
    obs, info = env.reset(seed=0)
    assert space.contains(obs)
    pred = estimator.predict(obs["rgb"])[0]
    expect = np.round(np.minimum(pred, 10.0) * 25.5).astype(np.uint8)
    assert np.abs(obs["depth_pred"][..., 0].astype(int) - expect).max() <= 1
    assert info["depth_pred_scale"] == "metric"
    assert set(info["depth_error"]) == {"abs_rel", "rmse"} and info["depth_error"]["rmse"] > 0
    obs, _, _, _, info = env.step(env.action_space.sample())
    assert space.contains(obs) and math.isfinite(info["depth_error"]["abs_rel"])
    env.close()
    env = PredictedDepth(_make(depth_encoding="float"), estimator)
    obs, _ = env.reset(seed=0)
    assert obs["depth"].dtype == np.float32 and obs["depth"].shape == (H, W, 1)
    np.testing.assert_allclose(obs["depth"][..., 0], estimator.predict(obs["rgb"])[0], rtol=1e-5)
    env.close()


def test_median_true_matches_true_median_and_is_labelled(estimator):
    env = PredictedDepth(
        _make(info_depth_true=True, depth_encoding="float"),
        estimator,
        scale="median-true",
        depth_error=True,
    )
    obs, info = env.reset(seed=1)
    true = info["depth_true"]
    valid = (true > 1e-3) & (true < 10.0)
    pred = obs["depth"][..., 0]
    assert np.median(pred[valid]) == pytest.approx(np.median(true[valid]), rel=1e-3)
    assert info["depth_pred_scale"] == "median-true" and env.prediction.privileged
    env.close()


def test_batched_wrappers_equal_per_env_wrapper(estimator):
    n, steps = 3, 5
    seeds = [10, 11, 12]
    kw = dict(info_depth_true=True, max_episode_steps=3)  # episodes end within the run
    actions = np.random.default_rng(0).uniform(-1, 1, (steps, n, 2)).astype(np.float32)

    per_env = gym.vector.SyncVectorEnv(
        [lambda: PredictedDepth(_make(**kw), estimator, depth_error=True) for _ in range(n)]
    )
    batched = PredictedDepthVector(
        gym.vector.SyncVectorEnv([lambda: _make(**kw) for _ in range(n)]),
        estimator,
        depth_error=True,
    )
    assert batched.single_observation_space == per_env.single_observation_space
    o1, i1 = per_env.reset(seed=seeds)
    o2, i2 = batched.reset(seed=seeds)
    for t in range(steps + 1):
        for k in o1:
            assert np.abs(o1[k].astype(int) - o2[k].astype(int)).max() <= 1, (t, k)
        np.testing.assert_allclose(
            i1["depth_error"]["abs_rel"], i2["depth_error"]["abs_rel"], rtol=1e-4
        )
        if t < steps:
            o1, _, _, _, i1 = per_env.step(actions[t])
            o2, _, _, _, i2 = batched.step(actions[t])
    per_env.close()
    batched.close()

    # SB3: DummyVecEnv resets finished envs at once; terminal observations are predicted too.
    singles = [PredictedDepth(_make(**kw), estimator) for _ in range(n)]
    venv = VecPredictedDepth(DummyVecEnv([lambda: _make(**kw) for _ in range(n)]), estimator)
    venv.seed(20)
    obs = venv.reset()
    ref = [s.reset(seed=20 + i)[0] for i, s in enumerate(singles)]
    saw_terminal = False
    for t in range(steps):
        for i in range(n):
            assert np.abs(obs["depth"][i].astype(int) - ref[i]["depth"].astype(int)).max() <= 1
        obs, _, dones, infos = venv.step(actions[t])
        for i, s in enumerate(singles):
            o, _, term, trunc, _ = s.step(actions[t][i])
            if term or trunc:
                saw_terminal = True
                got = infos[i]["terminal_observation"]["depth"]
                assert np.abs(got.astype(int) - o["depth"].astype(int)).max() <= 1
                o, _ = s.reset()
            ref[i] = o
    assert saw_terminal
    venv.close()


def test_batched_wrapper_threads_apply_to_the_forward_pass_only(estimator, monkeypatch):
    """``threads`` sets torch's thread count around the forward pass and restores it; the
    observations are those of the process-setting run."""
    import torch

    seen = []
    real = type(estimator).predict

    def recording(self, images):
        seen.append(torch.get_num_threads())
        return real(self, images)

    monkeypatch.setattr(type(estimator), "predict", recording)
    before = torch.get_num_threads()
    assert before == 1  # (one_torch_thread) so that a request for 2 is observable
    plain = PredictedDepthVector(gym.vector.SyncVectorEnv([lambda: _make()] * 2), estimator)
    two = PredictedDepthVector(
        gym.vector.SyncVectorEnv([lambda: _make()] * 2), estimator, threads=2
    )
    o1, _ = plain.reset(seed=[3, 4])
    o2, _ = two.reset(seed=[3, 4])
    assert seen == [before, 2] and torch.get_num_threads() == before
    assert np.abs(o1["depth"].astype(int) - o2["depth"].astype(int)).max() <= 1
    plain.close()
    two.close()
    with pytest.raises(ValueError, match="threads must be >= 1"):
        PredictedDepthVector(gym.vector.SyncVectorEnv([lambda: _make()]), estimator, threads=0)


def test_noise_statistics_match_parameters():
    rng = np.random.default_rng(0)
    d = np.full((200, 300), 4.0, np.float32)
    noisy = depth_noise(d, rng, std=0.02, std_per_m=0.01)
    assert noisy.mean() == pytest.approx(4.0, abs=0.002)
    assert noisy.std() == pytest.approx(0.02 + 0.01 * 4.0, rel=0.03)
    dropped = depth_noise(d, rng, missing=0.2)
    assert (dropped == 0).mean() == pytest.approx(0.2, abs=0.01)
    assert np.all(dropped[dropped > 0] == 4.0)
    q = depth_noise(d + 0.013, rng, quantization=0.05)
    np.testing.assert_allclose(q, 4.0, atol=1e-6)
    # A step edge: only pixels next to the jump are dropped, at the given rate.
    step = np.where(np.arange(300)[None] < 150, 2.0, 6.0).repeat(200, 0).astype(np.float32)
    e = depth_noise(step, rng, edge_dropout=0.5)
    near = np.zeros_like(step, bool)
    near[:, 149:151] = True
    assert (e[~near] == 0).sum() == 0
    assert (e[near] == 0).mean() == pytest.approx(0.5, abs=0.05)
    with pytest.raises(ValueError, match="probability"):
        depth_noise(d, rng, missing=1.5)


def test_scale_error_and_edge_blur_against_exact_values():
    rng = np.random.default_rng(0)
    step = np.where(np.arange(300)[None] < 150, 2.0, 6.0).repeat(40, 0).astype(np.float32)
    step[:, 10:20] = 0.0  # no reading there
    scaled = depth_noise(step, rng, scale=1.25)
    np.testing.assert_allclose(scaled, step * 1.25, rtol=1e-6)
    blurred = depth_noise(step, rng, blur=2.0)
    far = np.abs(np.arange(300) - 149.5) > 8  # beyond 4 sigma of the edge
    np.testing.assert_allclose(blurred[:, far], step[:, far], rtol=1e-5)  # planes stay
    assert (blurred[:, 10:20] == 0).all()  # no reading stays none, and pulls nothing to 0
    np.testing.assert_allclose(blurred[:, 25], 2.0, rtol=1e-5)
    # Across the edge the depth is smeared: symmetric about the jump's middle (4 m).
    np.testing.assert_allclose(blurred[0, 149] + blurred[0, 150], 8.0, rtol=1e-5)
    assert 2.0 < blurred[0, 149] < 4.0 < blurred[0, 150] < 6.0
    with pytest.raises(ValueError, match="scale"):
        depth_noise(step, rng, scale=0.0)


def test_depth_noise_wrapper_keeps_space_and_reseeds():
    env = DepthNoise(_make(), std=0.05, missing=0.1)
    o1, _ = env.reset(seed=3)
    o2, _ = env.reset(seed=3)
    assert env.observation_space.contains(o1)
    np.testing.assert_array_equal(o1["depth"], o2["depth"])
    assert (o1["depth"] == 0).mean() == pytest.approx(0.1, abs=0.03)
    env.close()


@pytest.mark.parametrize("kind", ["predicted", "noise", "video"])
def test_wrapped_envs_pass_the_gymnasium_checker(kind, checkpoint, tmp_path):
    """Each wrapper records its arguments (env.spec rebuilds it) and the wrapped env passes
    Gymnasium's ``check_env`` and stable-baselines3's; the one warning left is Gymnasium's own
    for checking any wrapped env."""
    import warnings

    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    base = _make(info_depth_true=True)
    env = {
        "predicted": lambda: PredictedDepth(base, checkpoint, mode="add"),
        "noise": lambda: DepthNoise(base, std=0.05, missing=0.1),
        "video": lambda: RecordDepthVideo(base, tmp_path / "video"),
    }[kind]()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        warnings.filterwarnings("ignore", message=".*is different from the unwrapped version")
        check_env(env, skip_render_check=True)
        sb3_check_env(env, warn=True, skip_render_check=True)
    assert env.spec.additional_wrappers[-1].name == type(env).__name__
    env.close()


def test_record_video_writes_three_panels(estimator, tmp_path):
    env = RecordDepthVideo(
        PredictedDepth(_make(info_depth_true=True, max_episode_steps=4), estimator, mode="add"),
        tmp_path,
    )
    env.reset(seed=0)
    for _ in range(4):
        env.step(env.action_space.sample())
    env.close()
    assert env.last_frame.shape == (H, 3 * W, 3)
    cap = cv2.VideoCapture(str(tmp_path / "episode-0000.mp4"))
    frames = 0
    while cap.read()[0]:
        frames += 1
    assert frames == 5


def test_bad_inputs(estimator, checkpoint, tmp_path):
    with pytest.raises(ValueError, match="aspect"):
        PredictedDepth(_make(width=64), estimator)
    PredictedDepth(_make(width=64), estimator, check_aspect=False).close()
    with pytest.raises(ValueError, match="'rgb'"):
        PredictedDepth(_make(obs_keys=("depth", "pointgoal")), estimator)
    with pytest.raises(ValueError, match="unknown scale"):
        PredictedDepth(_make(), estimator, scale="median")
    net = build_depth_net("resnet18", decoder="unet", full_scale=False)
    mono = save_checkpoint(tmp_path / "mono.pth", net, height=H, width=W, use_stereo=False)
    with pytest.raises(ValueError, match="metric"):
        PredictedDepth(_make(), mono)
    PredictedDepth(_make(), mono, scale="none").close()  # by path, relative, raw scale
    env = PredictedDepth(_make(), estimator, scale="median-true")
    with pytest.raises(DepthTruthMissing, match="info_depth_true"):
        env.reset(seed=0)
    bad = tmp_path / "bad.pth"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(Exception, match="bad.pth"):
        PredictedDepth(_make(), bad)


@pytest.mark.slow  # ~25 s each on two shared cores
@pytest.mark.parametrize("env_id", ENV_IDS)
def test_ppo_learns_briefly_with_predicted_depth(env_id, estimator):
    from stable_baselines3 import PPO

    venv = VecPredictedDepth(DummyVecEnv([lambda: _make(env_id, max_episode_steps=40)]), estimator)
    model = PPO(
        "MultiInputPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu"
    )
    model.learn(total_timesteps=256)
    assert model.num_timesteps >= 256
    venv.close()
