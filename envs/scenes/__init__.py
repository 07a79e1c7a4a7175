"""Procedural MuJoCo scenes: ``build_scene(SceneConfig(...))`` is a pure function of the config."""

from __future__ import annotations

import numpy as np

from envs.scenes.builder import RigConfig, SceneBuilder
from envs.scenes.config import SCENES, Scene, SceneConfig

__all__ = ["SCENES", "RigConfig", "Scene", "SceneConfig", "build_scene"]


def build_scene(config: SceneConfig) -> Scene:
    """Build and compile the scene of ``config`` (deterministic in ``config``)."""
    # Independent streams: layout/rig/lights from the scene seed, textures from texture_seed.
    layout_rng = np.random.default_rng([config.seed, 0])
    tex_seed = config.seed if config.texture_seed is None else config.texture_seed
    builder = SceneBuilder(
        rng=layout_rng,
        tex_rng=np.random.default_rng([tex_seed, 1]),
        name=f"{config.scene}_{config.seed}",
        texture_size=config.texture_size,
    )
    rig = config.rig(layout_rng)
    lj = config.light_jitter
    if config.scene == "street":
        from envs.scenes.street import build_street

        layout = build_street(builder, config.length, config.color_jitter)
        az, el = layout_rng.uniform(0, 2 * np.pi), layout_rng.uniform(0.5, 1.2) * (1 + 0.3 * lj)
        builder.sun(
            [np.cos(az) * np.cos(el), np.sin(az) * np.cos(el), -np.sin(el)],
            diffuse=0.6 * (1 + lj * layout_rng.uniform(-1, 1)),
            ambient=0.25,
            shadows=config.shadows,
        )
        builder.headlight(ambient=0.3 * (1 + lj * layout_rng.uniform(-1, 1)), diffuse=0.0)
        builder.skybox()
    else:
        from envs.scenes.indoor import build_indoor

        layout = build_indoor(builder, config, lj)
    builder.rig(rig, stereo=config.stereo)
    builder.spec.assets = dict(builder.assets)
    model = builder.spec.compile()
    return Scene(
        config=config,
        spec=builder.spec,
        assets=dict(builder.assets),
        model=model,
        rig=rig,
        layout=layout,
    )
