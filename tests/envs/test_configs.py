"""The config dataclasses of the environment and its depth wrappers: a config built from
keywords is the one passed whole, both build the same environment (the same observations on
the same seed), and a bad field is refused with the same message either way."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import envs  # noqa: F401  (registers the ids)
from depth.stereo import StereoConfig
from envs.pointnav import PointNavConfig, PointNavEnv
from envs.registration import ENV_IDS
from envs.wrappers import DepthNoise, StereoDepth, depth_noise
from envs.wrappers.configs import DepthNoiseConfig, PredictedDepthConfig, StereoDepthConfig

SMALL = dict(height=24, width=80, scene_seeds=(3,), texture_size=16, rooms=(2, 1))
STEREO_KEYS = ("rgb", "stereo_rgb", "depth", "pointgoal")


def _rollout(env: gym.Env, seed: int, steps: int = 4) -> list:
    """Observations, rewards and infos of a reset on ``seed`` and ``steps`` fixed actions."""
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for k in range(steps):
        obs, reward, _, _, info = env.step(np.array([0.8, 0.3 * (-1) ** k], np.float32))
        out.append((obs, reward, info))
    env.close()
    return out


def _assert_same(a: list, b: list) -> None:
    assert len(a) == len(b)
    for (obs_a, rew_a, info_a), (obs_b, rew_b, info_b) in zip(a, b, strict=True):
        assert obs_a.keys() == obs_b.keys()
        for key in obs_a:
            np.testing.assert_array_equal(obs_a[key], obs_b[key], err_msg=key)
        assert rew_a == rew_b
        assert info_a.keys() == info_b.keys()
        for key in info_a:
            np.testing.assert_array_equal(info_a[key], info_b[key], err_msg=key)


# ------------------------------------------------------------------------------------------
# PointNavConfig


def test_keywords_build_the_config_passed_directly():
    kw = dict(SMALL, obs_keys=["depth", "pointgoal", "depth"], discrete_actions=True)
    direct = PointNavConfig(**kw)
    assert direct.obs_keys == ("depth", "pointgoal")  # one form: a tuple without repeats
    assert PointNavEnv(**kw).config == direct
    assert PointNavEnv(config=direct).config is direct
    made = gym.make(ENV_IDS[0], **kw)
    assert made.unwrapped.config == dataclasses.replace(direct, scene="indoor")
    made.close()
    street = gym.make(ENV_IDS[1], config=direct)  # the id's scene replaces the config's
    assert street.unwrapped.config == dataclasses.replace(direct, scene="street")
    assert street.unwrapped.max_depth == 20.0 and street.unwrapped.blocked_straight_line
    street.close()
    # Keywords beside a config replace its fields.
    env = PointNavEnv(config=direct, height=32, success_distance=0.5)
    assert env.config == dataclasses.replace(direct, height=32, success_distance=0.5)
    assert env.height == 32 and env.success_distance == 0.5
    assert env.observation_space["depth"].shape == (32, 80, 1)


def test_the_scene_defaults_follow_the_scene():
    indoor, street = PointNavConfig(), PointNavConfig(scene="street")
    assert (indoor.depth_cap(), street.depth_cap()) == (10.0, 20.0)
    assert (indoor.goal_distances(), street.goal_distances()) == ((1.5, 10.0), (1.5, 20.0))
    assert (indoor.blocks_straight_line(), street.blocks_straight_line()) == (False, True)
    # replace() resolves them again for the new scene (they are not stored resolved)
    assert dataclasses.replace(indoor, scene="street").depth_cap() == 20.0
    assert PointNavConfig(max_depth=5.0, blocked_straight_line=True).depth_cap() == 5.0


def test_an_env_from_a_config_observes_what_one_from_keywords_does():
    kw = dict(SMALL, obs_keys=("rgb", "depth", "pointgoal"), info_depth_true=True)
    by_keywords = _rollout(gym.make(ENV_IDS[0], **kw), seed=5)
    by_config = _rollout(gym.make(ENV_IDS[0], config=PointNavConfig(**kw)), seed=5)
    _assert_same(by_keywords, by_config)
    assert by_keywords[1][2]["path_length"] > 0  # the robot moved: the steps were compared


BAD_FIELDS = [
    ({"scene": "forest"}, "unknown scene 'forest'; choose 'indoor' or 'street'"),
    ({"obs_keys": ("rgb", "lidar")}, "unknown observation keys ['lidar']"),
    ({"obs_keys": ()}, "obs_keys is empty"),
    ({"depth_encoding": "png"}, "unknown depth encoding 'png'"),
    ({"render_mode": "ansi"}, "render_mode 'ansi' not supported"),
    ({"scene_seeds": ()}, "scene_seeds is empty"),
    ({"episodes_per_scene": 0}, "episodes_per_scene must be >= 1, got 0"),
    ({"height": 4}, "camera size must be at least 8x8, got 4x320"),
    ({"control_dt": 0.0}, "max_forward, max_turn and control_dt must be positive"),
    ({"start_clearance": -0.1}, "start_clearance must be >= 0, got -0.1"),
    ({"min_goal_distance": 12.0}, "need 0 <= min_goal_distance < max_goal_distance"),
]


@pytest.mark.filterwarnings("ignore:.*not in the possible render_modes")
@pytest.mark.parametrize(("bad", "message"), BAD_FIELDS, ids=[next(iter(b)) for b, _ in BAD_FIELDS])
def test_a_bad_field_is_refused_with_the_same_message_every_way(bad, message):
    with pytest.raises(ValueError) as direct:
        PointNavConfig(**bad)
    assert str(direct.value).startswith(message)
    with pytest.raises(ValueError) as by_keywords:
        PointNavEnv(**bad)
    with pytest.raises(ValueError) as replaced:
        PointNavEnv(config=PointNavConfig(), **bad)
    with pytest.raises(ValueError) as made:
        gym.make(ENV_IDS[0], **bad)
    assert str(by_keywords.value) == str(replaced.value) == str(made.value) == str(direct.value)


def test_an_unknown_field_or_a_foreign_config_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword argument 'lidar'"):
        PointNavEnv(lidar=True)
    with pytest.raises(TypeError, match="config must be a PointNavConfig, got DepthNoiseConfig"):
        PointNavEnv(config=DepthNoiseConfig())
    with pytest.raises(dataclasses.FrozenInstanceError):
        PointNavConfig().height = 8  # type: ignore[misc]


# ------------------------------------------------------------------------------------------
# The wrappers' configs


def test_noise_from_a_config_is_the_noise_from_keywords():
    kw = dict(std=0.05, std_per_m=0.01, missing=0.1, edge_dropout=0.5, blur=1.0)
    config = DepthNoiseConfig(**kw)
    d = np.random.default_rng(0).uniform(0.5, 8.0, (24, 80))
    np.testing.assert_array_equal(
        depth_noise(d, np.random.default_rng(1), **kw),
        depth_noise(d, np.random.default_rng(1), config),
    )
    by_keywords = DepthNoise(gym.make(ENV_IDS[0], **SMALL), seed=2, **kw)
    by_config = DepthNoise(gym.make(ENV_IDS[0], **SMALL), config, seed=2)
    assert by_keywords.config == by_config.config == config
    _assert_same(_rollout(by_keywords, seed=4), _rollout(by_config, seed=4))
    # the recorded arguments rebuild the same wrapper
    assert by_config.spec.additional_wrappers[-1].kwargs["config"] == config


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"std": -0.1}, "std must be >= 0, got -0.1"),
        ({"missing": 1.5}, "missing must be a probability in [0, 1], got 1.5"),
        ({"scale": 0.0}, "scale must be > 0, got 0.0"),
    ],
)
def test_a_bad_noise_field_is_refused_with_the_same_message(bad, message):
    with pytest.raises(ValueError) as direct:
        DepthNoiseConfig(**bad)
    assert str(direct.value) == message
    with pytest.raises(ValueError) as in_function:
        depth_noise(np.ones((4, 4)), np.random.default_rng(0), **bad)
    env = gym.make(ENV_IDS[0], **SMALL)
    with pytest.raises(ValueError) as in_wrapper:
        DepthNoise(env, **bad)
    env.close()
    assert str(in_function.value) == str(in_wrapper.value) == message


def test_stereo_from_a_config_is_the_stereo_from_keywords():
    matcher = StereoConfig(block_size=5)
    config = StereoDepthConfig(sgbm=matcher, mode="add", encoding="float")
    base = dict(SMALL, obs_keys=STEREO_KEYS)
    by_keywords = StereoDepth(gym.make(ENV_IDS[0], **base), matcher, mode="add", encoding="float")
    by_config = StereoDepth(gym.make(ENV_IDS[0], **base), config)
    assert by_keywords.config == config and by_config.config.sgbm is matcher
    assert "depth_stereo" in by_config.observation_space.spaces
    _assert_same(_rollout(by_keywords, seed=1, steps=2), _rollout(by_config, seed=1, steps=2))


@pytest.mark.parametrize(
    ("cls", "bad", "message"),
    [
        (
            StereoDepthConfig,
            {"fill": "nearest"},
            "unknown fill 'nearest'; choose one of none, incoming",
        ),
        (StereoDepthConfig, {"mode": "both"}, "unknown mode 'both'; choose 'replace' or 'add'"),
        (StereoDepthConfig, {"baseline": 0.0}, "baseline must be positive, got 0.0"),
        (PredictedDepthConfig, {"scale": "median"}, "unknown scale 'median'; choose one of metric"),
        (PredictedDepthConfig, {"threads": 0}, "threads must be >= 1 (or None), got 0"),
        (PredictedDepthConfig, {"encoding": "png"}, "unknown depth encoding 'png'"),
    ],
)
def test_a_bad_depth_output_field_is_refused(cls, bad, message):
    with pytest.raises(ValueError) as direct:
        cls(**bad)
    assert str(direct.value).startswith(message)
    if cls is StereoDepthConfig:  # the wrapper's keywords give the same message
        env = gym.make(ENV_IDS[0], **dict(SMALL, obs_keys=STEREO_KEYS))
        with pytest.raises(ValueError) as in_wrapper:
            StereoDepth(env, **bad)
        env.close()
        assert str(in_wrapper.value) == str(direct.value)


def test_the_output_key_follows_the_mode():
    assert PredictedDepthConfig().key == StereoDepthConfig().key == "depth"
    assert PredictedDepthConfig(mode="add").key == "depth_pred"
    assert StereoDepthConfig(mode="add").key == "depth_stereo"
