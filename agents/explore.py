"""An exploring policy for recording depth-training video as a robot drives: it heads at
whatever stands in front of it, stops close to it, turns on the spot (backing off first now and
then), and heads on, so that its frames hold the near range that a navigating robot sees
(walls and furniture within half a metre, turns in front of them) and that walks along
shortest paths, kept clear of obstacles, lack.

It reads only the observation's exact ``depth`` (uint8) through the gap follower's camera model
and draws its choices from its own seeded generator: an episode is a function of the seed.
"""

from __future__ import annotations

import numpy as np

from agents.gap_follower import GapFollower, GapFollowerConfig


class ExplorePolicy:
    """``reset(env)`` reads the calibration; ``policy(obs)`` maps ``depth`` (uint8) to a
    continuous action ``(forward, turn)``.

    | phase | what it does | until |
    |---|---|---|
    | approach | forward at 0.5-1 of full speed, a slow random drift of the heading | the free distance ahead is under a stop distance drawn in ``stop_range`` |
    | back off | (with probability ``back_off``) backwards at half speed | 1-3 steps |
    | turn | on the spot, a random side | 2-10 steps (45°-225°) |
    """

    def __init__(
        self,
        seed: int = 0,
        stop_range: tuple[float, float] = (0.05, 0.6),
        back_off: float = 0.3,
    ) -> None:
        self.seed = int(seed)
        self.stop_range = stop_range
        self.back_off = back_off
        self._sensor = GapFollower(GapFollowerConfig(stride=2, min_height=0.06, max_height=2.0))

    def reset(self, env, seed: int | None = None) -> None:
        self._sensor.reset(env)
        self.rng = np.random.default_rng([self.seed if seed is None else int(seed), 7])
        self._phase: list[np.ndarray] = []  # actions queued by a back-off or a turn
        self._new_approach()

    def _new_approach(self) -> None:
        self._stop = float(self.rng.uniform(*self.stop_range))
        self._speed = float(self.rng.uniform(0.5, 1.0))
        self._drift = float(self.rng.uniform(-0.3, 0.3))

    def free_ahead(self, obs: dict[str, np.ndarray]) -> float:
        """Free distance straight ahead in a corridor the robot's width plus a margin, m."""
        from envs.depth_encoding import decode_depth

        s = self._sensor
        depth = decode_depth(obs["depth"], "uint8", s.max_depth)
        return float(s.clearance(s.obstacles(depth), np.zeros(1))[0])

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        if self._phase:
            return self._phase.pop(0)
        if self.free_ahead(obs) > self._stop:
            self._drift = float(np.clip(self._drift + self.rng.normal(0.0, 0.1), -0.5, 0.5))
            return np.array([self._speed, self._drift], np.float32)
        side = 1.0 if self.rng.random() < 0.5 else -1.0
        if self.rng.random() < self.back_off:
            self._phase += [np.array([-0.5, 0.0], np.float32)] * int(self.rng.integers(1, 4))
        turns = int(self.rng.integers(2, 11))
        self._phase += [np.array([0.0, side], np.float32)] * turns
        self._new_approach()
        return self._phase.pop(0)
