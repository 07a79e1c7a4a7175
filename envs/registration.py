"""Gymnasium registration of the simdepth environments (run on ``import envs``).

| id | environment |
|---|---|
| ``SimDepth/PointNav-Indoor-v0`` | :class:`envs.pointnav.PointNavEnv` with ``scene="indoor"`` |
| ``SimDepth/PointNav-Street-v0`` | :class:`envs.pointnav.PointNavEnv` with ``scene="street"`` |

Both are wrapped in ``TimeLimit`` (500 steps); any constructor argument passes through
``gymnasium.make``, e.g. ``gym.make("SimDepth/PointNav-Indoor-v0", discrete_actions=True)``.
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

POINTNAV_MAX_STEPS = 500
ENV_IDS: tuple[str, ...] = ("SimDepth/PointNav-Indoor-v0", "SimDepth/PointNav-Street-v0")


def register_envs() -> None:
    """Register every id of :data:`ENV_IDS` (idempotent)."""
    for env_id, scene in zip(ENV_IDS, ("indoor", "street"), strict=True):
        if env_id not in registry:
            register(
                id=env_id,
                entry_point="envs.pointnav:PointNavEnv",
                max_episode_steps=POINTNAV_MAX_STEPS,
                kwargs={"scene": scene},
            )


register_envs()
