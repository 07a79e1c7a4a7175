"""Depth-sensor noise on the exact ``depth`` observation (:class:`DepthNoise`)."""

from __future__ import annotations

import math
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.config_tools import config_with
from envs.depth_encoding import DepthEncoding, decode_depth
from envs.wrappers.configs import DepthNoiseConfig


def depth_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    config: DepthNoiseConfig | None = None,
    **fields: Any,
) -> np.ndarray:
    """A noisy copy of ``depth`` ``(H, W)`` metres (0 = no reading), as a depth sensor sees it
    (or, with ``blur`` and ``scale``, as a depth network's errors look). The noise is
    ``config`` (:class:`~envs.wrappers.configs.DepthNoiseConfig`) or its fields as keywords
    (``depth_noise(d, rng, std=0.02)``).

    In this order: a Gaussian blur of ``blur`` pixels standard deviation over the readings
    (depth smeared across object edges, as predicted depth is); a global ``scale`` error (the
    readings times ``scale``); Gaussian noise of standard deviation ``std + std_per_m * d`` (metres;
    ``std_per_m`` is the distance-proportional part, as for time-of-flight sensors); dropped
    pixels with probability ``missing`` everywhere and ``edge_dropout`` on depth edges (a
    neighbour differs by more than ``edge_threshold`` relative depth, where stereo and
    structured-light sensors lose their readings); rounding to multiples of ``quantization``
    metres. Dropped pixels read 0 (no reading). Noise never makes a reading negative (clipped
    at 0.001 m)."""
    c = config_with(DepthNoiseConfig, config, fields)
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"expected a depth map (H, W), got shape {d.shape}")
    has = d > 0
    if c.blur > 0:  # normalised over the readings, so that "no reading" pulls nothing towards 0
        k = 2 * int(math.ceil(3 * c.blur)) + 1
        num = cv2.GaussianBlur(np.where(has, d, 0.0), (k, k), c.blur, borderType=cv2.BORDER_REFLECT)
        den = cv2.GaussianBlur(
            has.astype(np.float64), (k, k), c.blur, borderType=cv2.BORDER_REFLECT
        )
        d = np.where(has, num / np.maximum(den, 1e-12), 0.0)
    if c.scale != 1.0:
        d = d * c.scale
    out = d.copy()
    if c.std > 0 or c.std_per_m > 0:
        sigma = c.std + c.std_per_m * d
        out = np.where(has, np.maximum(d + sigma * rng.standard_normal(d.shape), 1e-3), 0.0)
    drop = np.zeros(d.shape, bool)
    if c.missing > 0:
        drop |= rng.random(d.shape) < c.missing
    if c.edge_dropout > 0:
        safe = np.where(has, d, np.inf)
        lo = cv2.erode(safe, np.ones((3, 3), np.uint8))
        hi = cv2.dilate(np.where(has, d, 0.0), np.ones((3, 3), np.uint8))
        edges = has & ((hi - lo) > c.edge_threshold * d)
        drop |= edges & (rng.random(d.shape) < c.edge_dropout)
    out[drop] = 0.0
    if c.quantization > 0:
        out = np.where(out > 0, np.maximum(np.round(out / c.quantization), 1) * c.quantization, 0.0)
    return out.astype(np.float32)


class DepthNoise(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """Depth-sensor noise on the ``depth`` observation (see :func:`depth_noise` for the
    models and their order). Works in either encoding: uint8 levels are decoded to metres,
    noised and encoded again; dropped pixels become level 0 ("no reading", which a true
    reading never is: it would be closer than ``max_depth / 510``), and level 255 (no surface
    or beyond ``max_depth``) can be dropped but gets no noise. ``reset(seed=...)`` reseeds
    the noise."""

    def __init__(
        self,
        env: gym.Env,
        config: DepthNoiseConfig | None = None,
        key: str = "depth",
        seed: int | None = None,
        **fields: Any,
    ) -> None:
        """``config`` (:class:`~envs.wrappers.configs.DepthNoiseConfig`) or its fields as
        keywords (``DepthNoise(env, std=0.05, missing=0.1)``); ``key``: the observation to
        noise; ``seed``: of the noise until a seeded reset."""
        self.config = config_with(DepthNoiseConfig, config, fields)
        gym.utils.RecordConstructorArgs.__init__(self, config=self.config, key=key, seed=seed)
        gym.ObservationWrapper.__init__(self, env)
        if (
            not isinstance(env.observation_space, spaces.Dict)
            or key not in env.observation_space.spaces
        ):
            raise ValueError(f"DepthNoise needs a Dict observation with a {key!r} key")
        self.key = key
        space = env.observation_space[key]
        self.encoding: DepthEncoding = "uint8" if space.dtype == np.uint8 else "float"
        self.max_depth = (
            float(env.get_wrapper_attr("max_depth")) if self.encoding == "uint8" else 0.0
        )
        self._rng = np.random.default_rng(seed)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng([seed, 0xD])
        return super().reset(seed=seed, options=options)

    def observation(self, observation: dict) -> dict:
        enc = observation[self.key]
        metres = decode_depth(enc, self.encoding, self.max_depth)
        noisy = depth_noise(metres, self._rng, self.config)
        out = dict(observation)
        if self.encoding == "uint8":
            levels = np.clip(np.round(noisy * (255.0 / self.max_depth)), 1, 255).astype(np.uint8)
            levels[noisy == 0] = 0  # dropped
            # Level 255 (no surface, or beyond max_depth) is a limit, not a reading: no noise.
            levels[(enc[..., 0] == 255) & (noisy > 0)] = 255
            out[self.key] = levels[..., None]
        else:
            out[self.key] = noisy[..., None]
        return out
