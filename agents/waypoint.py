"""The mapping planner's next waypoint as an observation (``--waypoint``): a learned policy
that drives on what the planner makes of the depth.

:class:`PlannerWaypoint` runs :class:`~agents.planner.MappingPlanner` beside the policy: every
observation's depth goes into the planner's occupancy map (registered by dead reckoning
through the actions the policy took, and the goal vector, as the planner does itself), and
``obs["waypoint"]`` is the distance and bearing of the point the planner would steer at, on
the path it plans over that map. Nothing privileged: the waypoint comes from the same depth
and goal vector the policy sees, so without depth (or with bad depth) the map stays empty
(or wrong) and the waypoint is the goal's straight line. This is the modular split of
Active Neural SLAM (a planner on a depth-built map gives short-range goals, a learned local
policy reaches them), with the map from geometry instead of a learned mapper.
"""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.planner import MappingPlanner, PlannerConfig

WAYPOINT_SPACE = spaces.Box(
    np.array([0.0, -math.pi], np.float32), np.array([1000.0, math.pi], np.float32)
)
ACTION_SPACE = spaces.Box(-1.0, 1.0, (2,), np.float32)


def with_waypoint(space: spaces.Dict, residual: bool = False) -> spaces.Dict:
    """``space`` with the keys :class:`PlannerWaypoint` adds: ``waypoint``, and with
    ``residual`` the planner's own next action ``planner_action``."""
    extra = {"waypoint": WAYPOINT_SPACE, **({"planner_action": ACTION_SPACE} if residual else {})}
    return spaces.Dict({**space.spaces, **extra})


class PlannerWaypoint(gym.Wrapper):
    """Add ``waypoint`` (distance m, bearing rad; float32 ``(2,)``) to a PointNav env's
    ``Dict`` observation, from a :class:`MappingPlanner` fed its ``depth`` (uint8) and
    ``pointgoal``. The depth must be the one the policy gets (wrap after any noise or
    depth-prediction wrapper). ``shield``: every action is driven as the planner's step
    check lets it (:meth:`MappingPlanner.shield`, safe RL's shielding): a refused forward
    command steered to the nearest allowed heading (``shield_steer``) or turned on the spot,
    a backward one (the camera does not see behind) turned on the spot.

    ``residual`` (residual policy learning, Silver et al. 2018): the policy's action is added
    to the action the planner would take itself (its steering and step check on the same
    map), which the observation holds as ``planner_action``; a policy that outputs zeros
    drives as the planner does, and what it learns is the correction."""

    def __init__(
        self,
        env: gym.Env,
        config: PlannerConfig | None = None,
        shield: bool = False,
        shield_steer: bool = True,
        residual: bool = False,
    ) -> None:
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or not {"depth", "pointgoal"} <= set(space):
            raise ValueError(
                "PlannerWaypoint needs the depth and pointgoal observations; got "
                f"{list(space.spaces) if isinstance(space, spaces.Dict) else space}"
            )
        if not (isinstance(env.action_space, spaces.Box) and env.action_space.shape == (2,)):
            raise ValueError("PlannerWaypoint drives continuous actions (forward, turn)")
        if space["depth"].dtype != np.uint8:
            raise ValueError("PlannerWaypoint reads uint8 depth (the default depth_encoding)")
        self.observation_space = with_waypoint(space, residual)
        self.planner = MappingPlanner(config or PlannerConfig(scan=False))
        self.shield, self.shield_steer, self.residual = shield, shield_steer, residual
        self._base = np.zeros(2, np.float32)  # the planner's own next action (residual)

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self.planner.reset(self.env)
        self.planner.observe(obs)
        return self._with_waypoint(obs), info

    def step(self, action):
        action = np.asarray(action, np.float32).reshape(2)
        if self.residual:
            action = action + self._base
        action = np.clip(action, -1.0, 1.0)
        if self.shield:
            action = self.planner.shield(action, steer=self.shield_steer)
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.planner.observe(obs, last_action=action)
        return self._with_waypoint(obs), reward, terminated, truncated, info

    def _with_waypoint(self, obs: dict) -> dict:
        if not self.residual:
            return {**obs, "waypoint": self.planner.waypoint()}
        waypoint, self._base = self.planner.waypoint_and_action(float(obs["pointgoal"][0]))
        return {**obs, "waypoint": waypoint, "planner_action": self._base.copy()}
