"""The observation an agent acts on (:class:`ObsConfig`): which depth it sees and how its
environment is built. The environments themselves are ``agents.env_factory``, the depth model
behind ``pred-depth`` ``agents.depth_source``, the policy's feature extractor
``agents.extractor``.

| observation kind | the agent sees | built from |
|---|---|---|
| ``true-depth`` | the simulator's exact depth (uint8, ``max_depth / 255`` per level) | ``depth`` |
| ``noisy-depth`` | the exact depth through :class:`envs.wrappers.DepthNoise` | ``depth`` |
| ``pred-depth`` | BDEdepth's depth from the RGB image (:mod:`envs.wrappers`) | ``rgb`` |
| ``stereo-depth`` | classical stereo depth, OpenCV SGBM on the stereo pair (:class:`envs.wrappers.StereoDepth`); unmatched pixels read level 0 (no reading) | ``rgb``, ``stereo_rgb`` |
| ``fused-depth`` | ``stereo-depth`` where SGBM matches, ``pred-depth`` elsewhere | ``rgb``, ``stereo_rgb`` |
| ``rgb`` | the RGB image itself | ``rgb`` |

Every kind also sees ``pointgoal`` (distance and bearing to the goal), and with ``waypoint``
the mapping planner's next waypoint (:mod:`agents.waypoint`). The policy observation holds
only those keys; the evaluation environment (:func:`agents.env_factory.make_eval_env`) keeps ``rgb`` (where a video or the depth network reads it),
the delivered ``depth`` and the exact depth (``info["depth_true"]``) for the videos.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np

import envs  # noqa: F401  (registers the SimDepth ids)
from depth.engine import ENGINE_CHOICES
from simdepth.errors import UserError

if TYPE_CHECKING:
    from envs.wrappers.configs import DepthNoiseConfig

OBS_KINDS: tuple[str, ...] = (
    "true-depth", "noisy-depth", "pred-depth", "stereo-depth", "fused-depth", "rgb",
)  # fmt: skip
STEREO_KINDS: tuple[str, ...] = ("stereo-depth", "fused-depth")
"""The kinds whose depth comes from the stereo pair (the env renders ``rgb`` and ``stereo_rgb``)."""
PRED_KINDS: tuple[str, ...] = ("pred-depth", "fused-depth")
"""The kinds that run the depth network (``--depth-checkpoint``)."""
PRED_SCALES: tuple[str, ...] = ("auto", "metric", "none", "median-true")
NOISE_FIELD = "noise_field"
"""Metadata key of the ``noise_*`` options: the :class:`~envs.wrappers.configs.DepthNoiseConfig`
field each sets (:meth:`ObsConfig.noise_config`)."""


@dataclass
class ObsConfig:
    """The environment and the observation an agent acts on (shared by PPO and the baseline)."""

    env_id: str = "SimDepth/PointNav-Indoor-v0"
    """registered environment id"""
    obs: str = "true-depth"
    """observation kind: true-depth, noisy-depth, pred-depth, stereo-depth (OpenCV SGBM on the stereo pair), fused-depth (stereo where it matches, pred-depth elsewhere) or rgb"""
    height: int = 96
    """camera image height, pixels"""
    width: int = 320
    """camera image width, pixels"""
    depth_checkpoint: str = field(default="", metadata={"aliases": ("--depth-model",)})
    """depth checkpoint for --obs pred-depth and fused-depth: a file, or the name of a shipped model"""
    pred_scale: str = "auto"
    """scale of predicted depth: auto (metric for stereo-trained checkpoints, else none), metric, none (the network's scale times --depth-scale-factor) or median-true (privileged: rescaled by the exact depth)"""
    depth_scale_factor: float = 1.0
    """metres per network depth unit for a relative-scale checkpoint (a calibration, e.g. from its val split); 1 leaves it"""
    calibrate: str = ""
    """a generated dataset: set --depth-scale-factor from its val split (median of true / predicted depth over 40 images), for a relative-scale checkpoint"""
    noise_std: float = field(default=0.02, metadata={NOISE_FIELD: "std"})
    """noisy-depth: constant part of the Gaussian noise, m"""
    noise_std_per_m: float = field(default=0.02, metadata={NOISE_FIELD: "std_per_m"})
    """noisy-depth: distance-proportional part of the noise, m per m"""
    noise_missing: float = field(default=0.05, metadata={NOISE_FIELD: "missing"})
    """noisy-depth: probability of a dropped pixel"""
    noise_edge_dropout: float = field(default=0.5, metadata={NOISE_FIELD: "edge_dropout"})
    """noisy-depth: probability of a dropped pixel on a depth edge"""
    noise_scale: float = field(default=1.0, metadata={NOISE_FIELD: "scale"})
    """noisy-depth: a global scale error, readings times this (1: none)"""
    noise_blur: float = field(default=0.0, metadata={NOISE_FIELD: "blur"})
    """noisy-depth: Gaussian blur of the depth, pixels standard deviation (smears depth across object edges, as predicted depth does; 0: none)"""
    scene_seeds: str = "0-7"
    """scene seeds to draw from, e.g. 0-7 or 1,4,9"""
    rooms: str = ""
    """indoor room grid, e.g. 1x1 for one open room (empty: drawn per scene)"""
    texture_size: int = 128
    """scene texture side, pixels (smaller renders faster)"""
    textured_props: bool = False
    """street: props painted with textures instead of flat colours (envs.pointnav_config)"""
    max_episode_steps: int = 500
    """time limit of an episode, steps"""
    start_clearance: float = 0.0
    """episodes start at least this far from any obstacle, m (0: anywhere; the camera cannot see a low obstacle close to it)"""
    collision_resolution: float = 0.02
    """cell of the clearance field collisions are tested on, m: the robot's disc against the scene's geometry; 0: the 0.1 m occupancy grid's free space, up to 0.15 m more room (results before 2026-12-17)"""
    terminate_on_collision: bool | None = None
    """a collision ends the episode as a failure (default: on in evaluation, as in Habitat's, off in training)"""
    device: str = "cpu"
    """torch device of the depth network"""
    waypoint: bool = False
    """the policy also sees the mapping planner's next waypoint (distance, bearing) on the occupancy map it builds from the delivered depth (agents.waypoint; with a predicted depth each environment runs the network on its own frame, for the planner to map)"""
    shield: bool = False
    """with --waypoint: a forward command the planner's step check refuses (nearer than the robot's radius and 5 cm to a mapped obstacle point, and nearer than it is) is steered round it (--shield-steer), and any backward one (blind: the camera looks ahead) is driven as a turn on the spot"""
    shield_steer: bool = True
    """with --shield: a refused forward command is steered to the allowed heading nearest the one asked for (an arc, or a turn on the spot toward it), as the planner steers round what it refuses; --no-shield-steer: turned on the spot with the policy's own turn (the shield of the first PPO runs, where a policy turning little stood at the wall)"""
    residual: bool = False
    """with --waypoint: the agent's action is added to the planner's own (residual policy learning: a policy of zeros drives as the planner does), and the policy sees the planner's action (agents.waypoint)"""
    depth_fast: bool = True
    """run the depth network channels-last, with bf16 autocast where the device has native bf16 (depth.estimator.FastPath.recommended; about 1 % depth difference)"""
    depth_engine: str = field(default="auto", metadata={"choices": ENGINE_CHOICES})
    """inference engine of the depth network: auto (OpenVINO where the fast extra is installed, else torch), torch or openvino (depth.engine)"""

    def __post_init__(self) -> None:
        problems = []
        if self.obs not in OBS_KINDS:
            problems.append(f"--obs must be one of {', '.join(OBS_KINDS)}, got {self.obs!r}")
        if self.pred_scale not in PRED_SCALES:
            problems.append(f"--pred-scale must be one of {', '.join(PRED_SCALES)}")
        if self.obs in PRED_KINDS and not self.depth_checkpoint:
            problems.append(f"--obs {self.obs} needs --depth-checkpoint")
        if self.depth_engine not in ENGINE_CHOICES:
            problems.append(
                f"--depth-engine must be one of {', '.join(ENGINE_CHOICES)}, got {self.depth_engine!r}"
            )
        if self.env_id not in gym.registry:
            problems.append(f"unknown --env-id {self.env_id!r}")
        if not self.depth_scale_factor > 0:
            problems.append("--depth-scale-factor must be positive")
        if self.start_clearance < 0:
            problems.append("--start-clearance must be >= 0")
        if self.collision_resolution < 0:
            problems.append("--collision-resolution must be >= 0 (0: the occupancy grid)")
        if not self.noise_scale > 0 or self.noise_blur < 0:
            problems.append("--noise-scale must be positive and --noise-blur >= 0")
        if self.calibrate and self.depth_scale_factor != 1.0:
            problems.append("give either --calibrate or --depth-scale-factor, not both")
        if self.calibrate and self.obs not in PRED_KINDS:
            problems.append("--calibrate is for --obs pred-depth or fused-depth")
        if self.max_episode_steps < 1 or self.height < 8 or self.width < 8:
            problems.append("--max-episode-steps must be >= 1 and the camera at least 8x8")
        if self.device not in ("cpu", "cuda"):
            problems.append(f"--device must be cpu or cuda, got {self.device!r}")
        elif self.device == "cuda" and self.obs in PRED_KINDS:
            import torch

            if not torch.cuda.is_available():
                problems.append("--device cuda: PyTorch sees no CUDA device here; use --device cpu")
        if self.shield and not self.waypoint:
            problems.append("--shield is the waypoint planner's step check: add --waypoint")
        if self.residual and not self.waypoint:
            problems.append(
                "--residual adds the agent's action to the waypoint planner's: add --waypoint"
            )
        if self.waypoint and self.obs == "rgb":
            problems.append("--waypoint maps the depth: choose a depth --obs, not rgb")
        if problems:
            raise UserError("; ".join(problems))
        parse_seeds(self.scene_seeds)
        parse_rooms(self.rooms)

    @property
    def image_key(self) -> str:
        """The image observation the policy reads: ``depth`` or ``rgb``."""
        return "rgb" if self.obs == "rgb" else "depth"

    @property
    def stereo(self) -> bool:
        """Whether the delivered depth comes from the stereo pair (``stereo-depth``,
        ``fused-depth``): the env renders ``rgb`` and ``stereo_rgb``."""
        return self.obs in STEREO_KINDS

    @property
    def predicted(self) -> bool:
        """Whether the depth network runs (``pred-depth``, ``fused-depth``)."""
        return self.obs in PRED_KINDS

    @property
    def policy_keys(self) -> tuple[str, ...]:
        extra = (
            ("waypoint", *(("planner_action",) if self.residual else ())) if self.waypoint else ()
        )
        return (self.image_key, "pointgoal", *extra)

    def noise_config(self) -> DepthNoiseConfig:
        """The ``noisy-depth`` sensor model: each ``noise_*`` option as the
        :class:`envs.wrappers.configs.DepthNoiseConfig` field its metadata names (the fields
        without an option keep their defaults)."""
        from envs.wrappers.configs import DepthNoiseConfig

        return DepthNoiseConfig(
            **{f.metadata[NOISE_FIELD]: getattr(self, f.name) for f in fields(self)
               if NOISE_FIELD in f.metadata}
        )  # fmt: skip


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
        collision_resolution=cfg.collision_resolution,
    )
    if cfg.start_clearance:
        kwargs["start_clearance"] = cfg.start_clearance
    if gym.spec(cfg.env_id).kwargs.get("scene") == "indoor":
        kwargs["rooms"] = parse_rooms(cfg.rooms)
    if cfg.textured_props:
        kwargs["textured_props"] = True
    kwargs.update(extra)
    return kwargs


def max_depth_of(cfg: ObsConfig) -> float:
    """Depth of uint8 level 255 in ``cfg``'s environment, metres (its ``max_depth``)."""
    from envs.depth_encoding import NAV_MAX_DEPTH

    kwargs = gym.spec(cfg.env_id).kwargs
    return float(kwargs.get("max_depth") or NAV_MAX_DEPTH[kwargs.get("scene", "indoor")])


def mean_or_nan(values) -> float:
    values = list(values)
    return float(np.mean(values)) if values else math.nan
