"""What every agent shares: the observation kinds (which depth an agent sees and how its
environment is built), the policy's feature extractor, and the depth-model scale calibration.

| observation kind | the agent sees | built from |
|---|---|---|
| ``true-depth`` | the simulator's exact depth (uint8, ``max_depth / 255`` per level) | ``depth`` |
| ``noisy-depth`` | the exact depth through :class:`envs.wrappers.DepthNoise` | ``depth`` |
| ``pred-depth`` | BDEdepth's depth from the RGB image (:mod:`envs.wrappers`) | ``rgb`` |
| ``rgb`` | the RGB image itself | ``rgb`` |

Every kind also sees ``pointgoal`` (distance and bearing to the goal). The policy observation
holds only those two keys; the evaluation environment (:func:`make_eval_env`) keeps ``rgb``,
the delivered ``depth`` and the exact depth (``info["depth_true"]``) for the videos.
"""

from __future__ import annotations

import math
import os
import sys
from dataclasses import dataclass, field, replace
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

import envs  # noqa: F401  (registers the SimDepth ids)
from envs.errors import UserError

OBS_KINDS: tuple[str, ...] = ("true-depth", "noisy-depth", "pred-depth", "rgb")
PRED_SCALES: tuple[str, ...] = ("auto", "metric", "none", "median-true")


@dataclass
class ObsConfig:
    """The environment and the observation an agent acts on (shared by PPO and the baseline)."""

    env_id: str = "SimDepth/PointNav-Indoor-v0"
    """registered environment id"""
    obs: str = "true-depth"
    """observation kind: true-depth, noisy-depth, pred-depth or rgb"""
    height: int = 96
    """camera image height, pixels"""
    width: int = 320
    """camera image width, pixels"""
    depth_checkpoint: str = field(default="", metadata={"aliases": ("--depth-model",)})
    """depth checkpoint for --obs pred-depth: a file, or the name of a shipped model"""
    pred_scale: str = "auto"
    """scale of predicted depth: auto (metric for stereo-trained checkpoints, else none), metric, none (the network's scale times --depth-scale-factor) or median-true (privileged: rescaled by the exact depth)"""
    depth_scale_factor: float = 1.0
    """metres per network depth unit for a relative-scale checkpoint (a calibration, e.g. from its val split); 1 leaves it"""
    calibrate: str = ""
    """a generated dataset: set --depth-scale-factor from its val split (median of true / predicted depth over 40 images), for a relative-scale checkpoint"""
    noise_std: float = 0.02
    """noisy-depth: constant part of the Gaussian noise, m"""
    noise_std_per_m: float = 0.02
    """noisy-depth: distance-proportional part of the noise, m per m"""
    noise_missing: float = 0.05
    """noisy-depth: probability of a dropped pixel"""
    noise_edge_dropout: float = 0.5
    """noisy-depth: probability of a dropped pixel on a depth edge"""
    noise_scale: float = 1.0
    """noisy-depth: a global scale error, readings times this (1: none)"""
    noise_blur: float = 0.0
    """noisy-depth: Gaussian blur of the depth, pixels standard deviation (smears depth across object edges, as predicted depth does; 0: none)"""
    scene_seeds: str = "0-7"
    """scene seeds to draw from, e.g. 0-7 or 1,4,9"""
    rooms: str = ""
    """indoor room grid, e.g. 1x1 for one open room (empty: drawn per scene)"""
    texture_size: int = 128
    """scene texture side, pixels (smaller renders faster)"""
    max_episode_steps: int = 500
    """time limit of an episode, steps"""
    start_clearance: float = 0.0
    """episodes start at least this far from any obstacle, m (0: anywhere; the camera cannot see a low obstacle close to it)"""
    terminate_on_collision: bool | None = None
    """a collision ends the episode as a failure (default: on in evaluation, as in Habitat's, off in training)"""
    device: str = "cpu"
    """torch device of the depth network"""
    depth_fast: bool = True
    """run the depth network channels-last, with bf16 autocast where the device has native bf16 (depth.estimator.FastPath.recommended; about 1 % depth difference)"""

    def __post_init__(self) -> None:
        problems = []
        if self.obs not in OBS_KINDS:
            problems.append(f"--obs must be one of {', '.join(OBS_KINDS)}, got {self.obs!r}")
        if self.pred_scale not in PRED_SCALES:
            problems.append(f"--pred-scale must be one of {', '.join(PRED_SCALES)}")
        if self.obs == "pred-depth" and not self.depth_checkpoint:
            problems.append("--obs pred-depth needs --depth-checkpoint")
        if self.env_id not in gym.registry:
            problems.append(f"unknown --env-id {self.env_id!r}")
        if not self.depth_scale_factor > 0:
            problems.append("--depth-scale-factor must be positive")
        if self.start_clearance < 0:
            problems.append("--start-clearance must be >= 0")
        if not self.noise_scale > 0 or self.noise_blur < 0:
            problems.append("--noise-scale must be positive and --noise-blur >= 0")
        if self.calibrate and self.depth_scale_factor != 1.0:
            problems.append("give either --calibrate or --depth-scale-factor, not both")
        if self.calibrate and self.obs != "pred-depth":
            problems.append("--calibrate is for --obs pred-depth")
        if self.max_episode_steps < 1 or self.height < 8 or self.width < 8:
            problems.append("--max-episode-steps must be >= 1 and the camera at least 8x8")
        if self.device not in ("cpu", "cuda"):
            problems.append(f"--device must be cpu or cuda, got {self.device!r}")
        elif self.device == "cuda" and self.obs == "pred-depth":
            import torch

            if not torch.cuda.is_available():
                problems.append("--device cuda: PyTorch sees no CUDA device here; use --device cpu")
        if problems:
            raise UserError("; ".join(problems))
        parse_seeds(self.scene_seeds)
        parse_rooms(self.rooms)

    @property
    def image_key(self) -> str:
        """The image observation the policy reads: ``depth`` or ``rgb``."""
        return "rgb" if self.obs == "rgb" else "depth"

    @property
    def policy_keys(self) -> tuple[str, ...]:
        return (self.image_key, "pointgoal")


def parse_seeds(text: str) -> tuple[int, ...]:
    """``"0-7"`` -> ``(0, ..., 7)``; ``"1,4,9"`` -> ``(1, 4, 9)``; ranges and lists mix."""
    seeds: list[int] = []
    try:
        for part in str(text).split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = part.split("-", 1)
                seeds += range(int(lo), int(hi) + 1)
            elif part:
                seeds.append(int(part))
    except ValueError:
        raise UserError(f"scene seeds must read like 0-7 or 1,4,9; got {text!r}") from None
    if not seeds:
        raise UserError(f"no scene seeds in {text!r}")
    return tuple(seeds)


def parse_rooms(text: str) -> tuple[int, int] | None:
    """``"2x1"`` -> ``(2, 1)``; ``""`` -> None."""
    if not text:
        return None
    try:
        nx, ny = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise UserError(f"--rooms must read NxM, e.g. 1x1; got {text!r}") from None
    if nx < 1 or ny < 1:
        raise UserError(f"--rooms needs at least 1x1, got {text!r}")
    return nx, ny


def env_kwargs(cfg: ObsConfig, obs_keys: tuple[str, ...], **extra: Any) -> dict[str, Any]:
    """``gym.make`` arguments of ``cfg`` with the environment's own ``obs_keys``."""
    kwargs: dict[str, Any] = dict(
        height=cfg.height,
        width=cfg.width,
        obs_keys=obs_keys,
        scene_seeds=parse_seeds(cfg.scene_seeds),
        texture_size=cfg.texture_size,
        max_episode_steps=cfg.max_episode_steps,
    )
    if cfg.start_clearance:
        kwargs["start_clearance"] = cfg.start_clearance
    if "Indoor" in cfg.env_id:
        kwargs["rooms"] = parse_rooms(cfg.rooms)
    kwargs.update(extra)
    return kwargs


# --------------------------------------------------------------------------------------------
# Depth models


_CALIBRATIONS: dict[tuple, float] = {}
"""``--calibrate`` factors already computed in this process."""


def load_estimator(cfg: ObsConfig):
    """The depth estimator of ``cfg.depth_checkpoint`` with ``depth_scale_factor`` applied,
    and the wrapper scale it runs under (``auto`` resolved)."""
    from depth.estimator import DepthEstimator
    from depth.networks.weights import CheckpointError
    from depth.pretrained import resolve

    try:
        path = str(resolve(cfg.depth_checkpoint))  # a file, or a shipped model's name
    except CheckpointError as err:
        raise UserError(f"--depth-checkpoint: {err}") from None
    if not os.path.isfile(path):
        raise UserError(f"--depth-checkpoint {path}: not found")
    try:
        est = DepthEstimator.from_checkpoint(path, cfg.device, fast=cfg.depth_fast)
    except CheckpointError as err:
        raise UserError(str(err)) from None
    factor = cfg.depth_scale_factor
    if cfg.calibrate:
        if est.scale == "metric":
            raise UserError(f"{path} is metric (stereo-trained): it needs no --calibrate")
        # train-agent loads the estimator for its training and its evaluation environments:
        # calibrate once per checkpoint file, data set and numeric path.
        key = (os.path.abspath(path), os.stat(path).st_mtime_ns, os.path.abspath(cfg.calibrate),
               cfg.device, cfg.depth_fast)  # fmt: skip
        if key not in _CALIBRATIONS:
            _CALIBRATIONS[key] = calibrate_scale(est, cfg.calibrate)
            print(
                f"calibrated on {cfg.calibrate} (val split): "
                f"--depth-scale-factor {_CALIBRATIONS[key]:.4f}",
                file=sys.stderr,
            )
        factor = _CALIBRATIONS[key]
    if factor != 1.0:
        meta = replace(est.meta, depth_scale=est.meta.depth_scale * factor)
        est = DepthEstimator(est.net, meta, est.device, est.fast, est.batch_size, est.input_size)
    scale = cfg.pred_scale
    if scale == "auto":
        scale = "metric" if est.scale == "metric" else "none"
    if scale == "none" and est.scale != "metric" and est.meta.depth_scale == 1.0:
        raise UserError(
            f"{path} is a relative-scale (monocular) checkpoint and nothing sets its scale: its "
            "depth would be in the network's units, not metres. Add --calibrate DATA (a "
            "generated dataset with exact depth, e.g. data/indoor), or a --depth-scale-factor "
            "from an earlier calibration, or use the privileged --pred-scale median-true"
        )
    if scale == "metric" and est.scale != "metric":
        raise UserError(
            f"{path} is a relative-scale (monocular) checkpoint: use --pred-scale none with a "
            "--depth-scale-factor calibration, or the privileged median-true"
        )
    return est, scale


def calibrate_scale(estimator, data: str | os.PathLike[str], split: str = "val", n: int = 40):
    """One global metres-per-unit factor for a relative-scale estimator: the median over ``n``
    images of a generated dataset's ``split`` of ``median(true) / median(predicted)``.

    A calibration done once on data with known depth; the agent then runs without the exact
    depth (unlike the per-frame ``median-true`` scale)."""
    from depth.metrics import MIN_DEPTH, median_ratio, valid_mask
    from envs.dataset import SimDataset

    ds = SimDataset(data)
    cap = 10.0 if ds.scene == "indoor" else 80.0
    entries = ds.split(split)
    if not entries:
        raise UserError(f"split {split!r} of {data} is empty")
    ratios = []
    for k in np.linspace(0, len(entries) - 1, min(n, len(entries))).round().astype(int):
        seq, i, side = entries[int(k)]
        gt = ds.depth(seq, i, side)
        pred = estimator.predict(ds.rgb(seq, i, side))[0]
        valid = valid_mask(gt, MIN_DEPTH, cap)
        if valid.any():
            ratios.append(float(median_ratio(gt[valid], pred[valid])))
    if not ratios:
        raise UserError(f"no image of {data} split {split!r} has valid depth")
    return float(np.median(ratios))


# --------------------------------------------------------------------------------------------
# Environments


class VecKeepKeys(VecEnvWrapper):
    """Keep only ``keys`` of a ``Dict`` observation (terminal observations included): drops
    the ``rgb`` a predicted-depth agent's environment renders for the depth network."""

    def __init__(self, venv: VecEnv, keys: tuple[str, ...]) -> None:
        self.keys = tuple(keys)
        space = spaces.Dict({k: venv.observation_space[k] for k in self.keys})
        super().__init__(venv, observation_space=space)

    def reset(self):
        return {k: v for k, v in self.venv.reset().items() if k in self.keys}

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = {
                    k: info["terminal_observation"][k] for k in self.keys
                }
        return {k: obs[k] for k in self.keys}, rewards, dones, infos


def _noise(env: gym.Env, cfg: ObsConfig, seed: int | None) -> gym.Env:
    from envs.wrappers import DepthNoise

    return DepthNoise(
        env,
        std=cfg.noise_std,
        std_per_m=cfg.noise_std_per_m,
        missing=cfg.noise_missing,
        edge_dropout=cfg.noise_edge_dropout,
        scale=cfg.noise_scale,
        blur=cfg.noise_blur,
        seed=seed,
    )


class _EnvFactory:
    """A picklable ``() -> env`` for SB3's subprocess environments (one training env)."""

    def __init__(self, cfg: ObsConfig, seed: int, threads: int = 1) -> None:
        self.cfg, self.seed, self.threads = cfg, seed, threads

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        torch.set_num_threads(self.threads)  # renderer and torch threads fight otherwise
        cfg = self.cfg
        if cfg.obs == "pred-depth":
            keys: tuple[str, ...] = ("rgb", "pointgoal")
            extra = {"info_depth_true": cfg.pred_scale == "median-true"}
        else:
            keys, extra = cfg.policy_keys, {}
        extra = {"terminate_on_collision": bool(cfg.terminate_on_collision), **extra}
        env = gym.make(cfg.env_id, **env_kwargs(cfg, keys, **extra))
        if cfg.obs == "noisy-depth":
            env = _noise(env, cfg, self.seed)
        env = Monitor(env, info_keywords=("is_success", "spl", "collisions"))
        env.reset(seed=self.seed)
        env.action_space.seed(self.seed)
        return env


def make_train_env(cfg: ObsConfig, n_envs: int, seed: int, subprocess: bool) -> VecEnv:
    """The vectorised training environments of ``cfg`` (policy keys only), seeded ``seed +
    rank``; predicted depth runs once per step for all of them in this process."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [_EnvFactory(cfg, seed + rank) for rank in range(n_envs)]
    venv: VecEnv = SubprocVecEnv(fns, start_method="spawn") if subprocess else DummyVecEnv(fns)
    venv.seed(seed)
    if cfg.obs == "pred-depth":
        from envs.wrappers import VecPredictedDepth

        est, scale = load_estimator(cfg)
        try:
            venv = VecPredictedDepth(venv, est, scale=scale)
        except ValueError as err:
            venv.close()
            raise UserError(str(err)) from None
        venv = VecKeepKeys(venv, cfg.policy_keys)
    return venv


def make_eval_env(cfg: ObsConfig, render: bool = False, estimator=None) -> gym.Env:
    """One environment of ``cfg`` for fixed-episode evaluation: ``rgb``, the delivered
    ``depth`` (true, noisy or predicted) and ``pointgoal``, the exact depth in
    ``info["depth_true"]``, and with ``render`` the top-down map. ``estimator``: an already
    loaded ``(estimator, scale)`` pair to reuse."""
    kwargs = env_kwargs(
        cfg,
        ("rgb", "depth", "pointgoal"),
        info_depth_true=True,
        render_mode="rgb_array" if render else None,
        terminate_on_collision=cfg.terminate_on_collision is not False,
    )
    env = gym.make(cfg.env_id, **kwargs)
    if cfg.obs == "noisy-depth":
        env = _noise(env, cfg, None)
    elif cfg.obs == "pred-depth":
        from envs.wrappers import PredictedDepth

        est, scale = estimator or load_estimator(cfg)
        try:
            env = PredictedDepth(env, est, scale=scale)
        except ValueError as err:
            env.close()
            raise UserError(str(err)) from None
    return env


# --------------------------------------------------------------------------------------------
# Policy network


class DepthGoalExtractor(BaseFeaturesExtractor):
    """A small CNN on the image observation beside an encoding of the goal vector.

    Input (after SB3's preprocessing): the image ``(B, C, H, W)`` in [0, 1] (depth: ``d /
    max_depth``; C = 1 for depth, 3 for RGB) and ``pointgoal`` ``(B, 2)`` (metres, radians).
    Output ``(B, cnn_dim + 32)``: the CNN's features and ``(log1p(distance), cos, sin of the
    bearing)`` through a linear layer. Any image of at least 16 x 16 works (adaptive pooling).
    """

    def __init__(self, observation_space: spaces.Dict, cnn_dim: int = 256) -> None:
        image_key = "depth" if "depth" in observation_space.spaces else "rgb"
        c = observation_space[image_key].shape[0]
        super().__init__(observation_space, features_dim=cnn_dim + 32)
        self.image_key = image_key
        self.cnn = torch.nn.Sequential(
            torch.nn.Conv2d(c, 32, 8, stride=4, padding=2),
            torch.nn.ReLU(),
            torch.nn.Conv2d(32, 64, 4, stride=2, padding=1),
            torch.nn.ReLU(),
            torch.nn.Conv2d(64, 64, 3, stride=1, padding=1),
            torch.nn.ReLU(),
            torch.nn.AdaptiveAvgPool2d((3, 8)),
            torch.nn.Flatten(),
            torch.nn.Linear(64 * 3 * 8, cnn_dim),
            torch.nn.ReLU(),
        )
        self.goal = torch.nn.Sequential(torch.nn.Linear(3, 32), torch.nn.ReLU())

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        dist, bearing = obs["pointgoal"][:, 0], obs["pointgoal"][:, 1]
        goal = torch.stack([torch.log1p(dist), torch.cos(bearing), torch.sin(bearing)], 1)
        return torch.cat([self.cnn(obs[self.image_key]), self.goal(goal)], 1)


def max_depth_of(cfg: ObsConfig) -> float:
    """Depth of uint8 level 255 in ``cfg``'s environment, metres (its ``max_depth``)."""
    from envs.pointnav import NAV_MAX_DEPTH

    kwargs = gym.spec(cfg.env_id).kwargs
    return float(kwargs.get("max_depth") or NAV_MAX_DEPTH[kwargs.get("scene", "indoor")])


def mean_or_nan(values) -> float:
    values = list(values)
    return float(np.mean(values)) if values else math.nan
