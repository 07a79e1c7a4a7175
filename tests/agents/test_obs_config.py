"""``ObsConfig``'s noisy-depth options reach the noise wrapper as one
:class:`~envs.wrappers.configs.DepthNoiseConfig`, each option to the field it names."""

from __future__ import annotations

from dataclasses import fields

import pytest

from agents.observations import NOISE_FIELD, ObsConfig
from envs.wrappers.configs import DepthNoiseConfig


def test_the_noise_options_build_the_noise_config():
    cfg = ObsConfig(obs="noisy-depth", noise_std=0.1, noise_missing=0.2, noise_blur=1.5)
    assert cfg.noise_config() == DepthNoiseConfig(
        std=0.1, std_per_m=0.02, missing=0.2, edge_dropout=0.5, scale=1.0, blur=1.5
    )
    noise_options = [f.name for f in fields(ObsConfig) if f.name.startswith("noise_")]
    assert [f.name for f in fields(ObsConfig) if NOISE_FIELD in f.metadata] == noise_options
    assert {f.name for f in fields(DepthNoiseConfig)} >= {
        f.metadata[NOISE_FIELD] for f in fields(ObsConfig) if NOISE_FIELD in f.metadata
    }


def test_a_bad_noise_option_is_refused_by_the_noise_config():
    with pytest.raises(ValueError, match=r"missing must be a probability in \[0, 1\], got 1.5"):
        ObsConfig(obs="noisy-depth", noise_missing=1.5).noise_config()


def test_textured_props_reach_the_environment():
    """``--textured-props`` is passed to ``gym.make`` (and the environment builds its world with
    it); left off, the environment gets no such argument and keeps its default."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers the ids)
    from agents.observations import env_kwargs

    street = "SimDepth/PointNav-Street-v0"
    on = env_kwargs(ObsConfig(env_id=street, textured_props=True), ("depth", "pointgoal"))
    assert on["textured_props"] is True
    assert "textured_props" not in env_kwargs(ObsConfig(env_id=street), ("depth", "pointgoal"))
    env = gym.make(street, **on)
    env.reset(seed=0)
    model = env.unwrapped.world.model  # the props' materials carry textures
    textured = [m for m in range(model.nmat) if model.mat(m).name.startswith("nav_")]
    assert textured and all(model.mat_texid[m].max() >= 0 for m in textured)
    env.close()
