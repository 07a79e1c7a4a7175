"""Predicted depth in front of an agent: :class:`DepthPrediction` (what every predicted-depth
wrapper shares), :class:`PredictedDepth` for one environment and :class:`PredictedDepthVector`
for a Gymnasium ``VectorEnv`` (stable-baselines3's ``VecEnv``: ``agents.vec_depth``).

Scale of the prediction (``scale``):


| value | depth delivered | for |
|---|---|---|
| ``"metric"`` | the network's metres; needs a stereo-trained (metric) estimator | agents |
| ``"median-true"`` | rescaled per image by ``median(true) / median(predicted)``: **privileged**, it reads the exact depth | analysis only |
| ``"none"`` | the network's output as it is (a monocular model's arbitrary scale) | agents, ablations |

``"median-true"`` and ``depth_error=True`` need the exact depth of each frame: make the
environment with ``info_depth_true=True`` (``info["depth_true"]``). Every step's ``info`` says
which scale was used (``info["depth_pred_scale"]``).

The camera rig: a metric model is metric only for the camera rig it learnt on
(``DepthEstimator.rig``, ``depth.rig``). The wrappers compare it with the environment's camera
(:func:`env_camera_rig`: the robot's rig of the loaded world, intrinsics at the environment's
image size) when they are made and when a reset loads another world, and warn once
(``depth.rig.RigMismatchWarning``, a ``UserWarning``) with both rigs side by side where they
differ. ``rescale_focal=True`` multiplies the depth by ``f_camera / f_model`` where the focal
length is the only difference (``depth.rig.RigComparison.focal_scale``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from depth.estimator import DepthEstimator
from depth.metrics import MIN_DEPTH, compute_metrics, median_ratio, valid_mask
from depth.rig import Rig, RigComparison, warn_if_mismatch
from envs.config_tools import config_with
from envs.depth_encoding import DepthEncoding, depth_space, encode_depth
from envs.rig import scene_rig
from envs.wrappers.base import ObsInfoWrapper
from envs.wrappers.configs import SCALES, DepthScale, PredictedDepthConfig  # noqa: F401
from envs.wrappers.truth import need_truth

ASPECT_TOLERANCE = 0.02
"""Largest relative difference between the camera's and the network's aspect ratios that
:class:`DepthPrediction` accepts without ``check_aspect=False``."""


def _rgb_size(observation_space: spaces.Space) -> tuple[int, int]:
    """``(H, W)`` of the ``rgb`` observation a network reads, refused with the fix unless a
    ``Dict`` space holds a uint8 ``(H, W, 3)`` ``rgb``."""
    if not isinstance(observation_space, spaces.Dict) or "rgb" not in observation_space.spaces:
        raise ValueError(
            "predicted depth needs a Dict observation with an 'rgb' key; make the "
            "environment with 'rgb' in obs_keys"
        )
    rgb = observation_space["rgb"]
    if not (
        isinstance(rgb, spaces.Box)
        and rgb.dtype == np.uint8
        and len(rgb.shape) == 3
        and rgb.shape[2] == 3
    ):
        raise ValueError(f"'rgb' must be a uint8 (H, W, 3) Box, got {rgb}")
    return rgb.shape[0], rgb.shape[1]


def _max_depth_or_env(given: float | None, lookup: Callable[[], float] | None) -> float | None:
    if given is not None or lookup is None:
        return given
    try:
        return float(lookup())
    except AttributeError:
        return None


class DepthPrediction:
    """Depth predicted from a batch of ``rgb`` observations, scaled and encoded as an
    observation: the part every predicted-depth wrapper shares.

    Args:
        estimator: a :class:`~depth.estimator.DepthEstimator` or a checkpoint path (loaded on
            the config's ``device`` with its ``fast`` and ``engine``; on the CPU, OpenVINO
            where the ``fast`` extra is installed, ``engine="auto"``).
        observation_space: the environment's (single) ``Dict`` observation space; it must
            hold ``rgb`` ``(H, W, 3)`` uint8.
        config: a :class:`~envs.wrappers.configs.PredictedDepthConfig`: the scale (see the
            module doc), where the depth goes (``mode``), its ``encoding`` and ``max_depth``,
            ``depth_error``, ``check_aspect`` (refuse a camera whose aspect ratio differs from
            the network's by more than ``ASPECT_TOLERANCE``: the resize would distort the
            geometry it learnt), ``threads`` (a batched wrapper over subprocess environments
            can give the network every core while the workers, which only render, wait),
            ``rescale_focal`` (:meth:`check_camera`).
        env_max_depth: where the config has no ``max_depth``, a callable that reads the
            environment's (an ``AttributeError``: it has none).
        **fields: the config's fields as keywords, replacing those of ``config``.
    """

    def __init__(
        self,
        estimator: DepthEstimator | str | os.PathLike[str],
        observation_space: spaces.Space,
        config: PredictedDepthConfig | None = None,
        env_max_depth: Callable[[], float] | None = None,
        **fields: Any,
    ) -> None:
        cfg = self.config = config_with(PredictedDepthConfig, config, fields)
        if not isinstance(estimator, DepthEstimator):
            estimator = DepthEstimator.from_checkpoint(
                estimator, device=cfg.device, fast=cfg.fast, engine=cfg.engine
            )
        h, w = _rgb_size(observation_space)
        if cfg.scale == "metric" and estimator.scale != "metric":
            raise ValueError(
                "scale='metric' needs a metric (stereo-trained) estimator; this checkpoint is "
                f"{estimator.scale!r}: use scale='none' or the privileged 'median-true'"
            )
        nh, nw = estimator.input_size
        if cfg.check_aspect and abs((w / h) / (nw / nh) - 1.0) > ASPECT_TOLERANCE:
            raise ValueError(
                f"the estimator runs at {nh}x{nw} (aspect {nw / nh:.2f}) but the camera gives "
                f"{h}x{w} (aspect {w / h:.2f}); resizing would distort the image: make the "
                f"environment with a width of about {round(h * nw / nh)}, or pass "
                "check_aspect=False"
            )
        depth = observation_space.spaces.get("depth")
        encoding = cfg.encoding
        if encoding is None:
            encoding = "float" if depth is not None and depth.dtype == np.float32 else "uint8"
        max_depth = _max_depth_or_env(cfg.max_depth, env_max_depth)
        if max_depth is None:
            raise ValueError("max_depth is needed (the environment does not say it)")
        self.estimator = estimator
        self.threads = cfg.threads
        self.scale: DepthScale = cfg.scale
        self.mode = cfg.mode
        self.key = cfg.key
        self.encoding: DepthEncoding = encoding
        self.max_depth = float(max_depth)
        self.depth_error = cfg.depth_error
        self.needs_truth = cfg.scale == "median-true" or cfg.depth_error
        self.rescale_focal = bool(cfg.rescale_focal)
        self.depth_factor = 1.0
        """what the prediction is multiplied by: ``f_camera / f_model`` with
        ``rescale_focal`` where the focal length is the only rig difference, else 1"""
        self.rig_comparison: RigComparison | None = None
        """the last :meth:`check_camera` result (None: not compared, a rig unknown)"""
        self._rig_warned = False
        spaces_ = dict(observation_space.spaces)
        spaces_[self.key] = depth_space(h, w, encoding, self.max_depth)
        self.observation_space = spaces.Dict(spaces_)

    def check_camera(
        self, camera: Rig | None, camera_name: str = "camera", stacklevel: int = 1
    ) -> RigComparison | None:
        """Compare the camera's rig with the model's (``estimator.rig``) and warn
        (``RigMismatchWarning``, once per wrapper) with both rigs side by side when they differ;
        with ``rescale_focal``, set :attr:`depth_factor` to the focal-length factor where the
        focal length is the only difference. Nothing happens when either rig is unknown.
        ``stacklevel`` 1 attributes the warning to the caller, 2 to its caller, ..."""
        model = self.estimator.rig
        if model is None or camera is None:
            return None
        if self._rig_warned:
            from depth.rig import compare_rigs

            comparison = compare_rigs(model, camera)
        else:
            comparison = warn_if_mismatch(
                model, camera, "the depth model", camera_name, stacklevel=stacklevel + 1
            )
            assert comparison is not None
            self._rig_warned = not comparison.same
        self.rig_comparison = comparison
        scale = comparison.focal_scale
        self.depth_factor = float(scale) if self.rescale_focal and scale is not None else 1.0
        return comparison

    @property
    def privileged(self) -> bool:
        """Whether the delivered depth used the exact depth (``"median-true"``)."""
        return self.scale == "median-true"

    def metres(self, rgb: np.ndarray, truth: np.ndarray | None) -> np.ndarray:
        """Predicted depth ``(N, H, W)`` float32 metres of ``rgb`` ``(N, H, W, 3)``, scaled."""
        if self.threads is None:
            pred = self.estimator.predict(rgb)
        else:
            before = torch.get_num_threads()
            torch.set_num_threads(self.threads)
            try:
                pred = self.estimator.predict(rgb)
            finally:
                torch.set_num_threads(before)
        if self.depth_factor != 1.0:
            pred *= np.float32(self.depth_factor)
        if self.scale == "median-true":
            for k in range(len(pred)):
                valid = valid_mask(truth[k], MIN_DEPTH, self.max_depth)
                if valid.any():
                    pred[k] *= np.float32(median_ratio(truth[k][valid], pred[k][valid]))
        return pred

    def errors(self, pred: np.ndarray, truth: np.ndarray) -> list[dict[str, float]]:
        """``abs_rel`` and ``rmse`` of each prediction (NaN where no true depth is valid)."""
        out = []
        for p, t in zip(pred, truth, strict=True):
            if valid_mask(t, MIN_DEPTH, self.max_depth).any():
                m = compute_metrics(t, p, median_scaling=False, max_depth=self.max_depth)
                out.append({"abs_rel": float(m["abs_rel"]), "rmse": float(m["rmse"])})
            else:
                out.append({"abs_rel": math.nan, "rmse": math.nan})
        return out

    def apply(
        self, obs: dict[str, np.ndarray], truth: np.ndarray | None
    ) -> tuple[dict[str, np.ndarray], list[dict[str, float]] | None]:
        """The batched observation ``obs`` (arrays with a leading ``N``) with the prediction
        under :attr:`key`, and the per-image errors (None unless ``depth_error``)."""
        if self.needs_truth and truth is None:
            raise need_truth("the environment's info")
        pred = self.metres(obs["rgb"], truth)
        out = dict(obs)
        out[self.key] = encode_depth(pred, self.encoding, self.max_depth)
        return out, (self.errors(pred, truth) if self.depth_error else None)

    def info_entries(self, error: dict[str, float] | None) -> dict[str, Any]:
        entries: dict[str, Any] = {"depth_pred_scale": self.scale}
        if error is not None:
            entries["depth_error"] = error
        return entries


def env_camera_rig(env: gym.Env) -> Rig | None:
    """The rig of a navigation environment's camera (``robot/cam2``): its loaded world's
    (``world.scene.rig``: height, pitch, baseline; ``K`` from ``envs.camera.camera_intrinsics``
    at the environment's ``height`` x ``width``), or before the first reset the nominal robot
    rig of its scene family with the per-scene spread (``envs.rig.scene_rig``). None for an
    environment that is not one (no ``height`` / ``width`` / ``scene_name`` / ``world``)."""
    u = env.unwrapped
    h, w = getattr(u, "height", None), getattr(u, "width", None)
    if not isinstance(h, int) or not isinstance(w, int):
        return None
    world = getattr(u, "world", None)
    name = env.spec.id if env.spec is not None else type(u).__name__
    if world is not None:
        from envs.camera import camera_intrinsics

        try:
            K = camera_intrinsics(world.model, "robot/cam2", h, w)
            r = world.scene.rig
        except (AttributeError, KeyError, ValueError):
            return None
        seed = getattr(u, "_world_seed", None)
        return Rig.from_K(
            K, h, w, camera_height=float(r.height), pitch_deg=float(r.pitch_deg),
            baseline=float(r.baseline), source=f"{name}, the world of scene seed {seed}",
        )  # fmt: skip
    scene = getattr(u, "scene_name", None)
    if scene in ("street", "indoor"):
        from dataclasses import replace

        rig = scene_rig(scene, "robot", h, w)
        return replace(rig, source=f"{name}: the {scene} robot rig (before the first reset)")
    return None


def vector_camera_rig(env: gym.vector.VectorEnv) -> Rig | None:
    """The rig of a vector environment's cameras: the sub-environments' loaded worlds merged
    (``depth.rig.merge_rigs``) for a ``SyncVectorEnv``, else the nominal robot rig of their
    scene family (read with ``get_attr``; one family for all). None when unknown."""
    from dataclasses import replace

    from depth.rig import merge_rigs

    subs = getattr(env, "envs", None)
    if subs:
        rigs = [env_camera_rig(e) for e in subs]
        if all(r is not None for r in rigs):
            return merge_rigs(rigs, f"the {len(rigs)} sub-environments' cameras")  # type: ignore[arg-type]
        return None
    try:
        scenes = set(env.get_attr("scene_name"))
        h, w = env.get_attr("height")[0], env.get_attr("width")[0]
    except (AttributeError, TypeError, ValueError, RuntimeError):
        return None
    if len(scenes) != 1 or not isinstance(h, int) or not isinstance(w, int):
        return None
    (scene,) = scenes
    if scene not in ("street", "indoor"):
        return None
    rig = scene_rig(scene, "robot", h, w)
    return replace(rig, source=f"the sub-environments' {scene} robot rig")


class PredictedDepth(ObsInfoWrapper, gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace (or add beside) the ``depth`` observation with the BDEdepth prediction from the
    ``rgb`` observation, one image per forward pass. Arguments as :class:`DepthPrediction`
    (a :class:`~envs.wrappers.configs.PredictedDepthConfig`, or its fields as keywords);
    ``max_depth`` defaults to the environment's.

    >>> env = PredictedDepth(gym.make("SimDepth/PointNav-Indoor-v0"), "model.pth")  # doctest: +SKIP
    """

    def __init__(
        self,
        env: gym.Env,
        estimator: DepthEstimator | str | os.PathLike[str],
        config: PredictedDepthConfig | None = None,
        **fields: Any,
    ) -> None:
        config = config_with(PredictedDepthConfig, config, fields)
        # What env.spec records to rebuild this wrapper (as Gymnasium's own wrappers do).
        gym.utils.RecordConstructorArgs.__init__(self, estimator=estimator, config=config)
        gym.Wrapper.__init__(self, env)
        self.prediction = DepthPrediction(
            estimator, env.observation_space, config, lambda: env.get_wrapper_attr("max_depth")
        )
        self.observation_space = self.prediction.observation_space
        self._checked_world: Any = None
        self._check_rig()

    def _check_rig(self, stacklevel: int = 3) -> None:
        """Compare the model's rig with the camera's, now and whenever another world is
        loaded (each scene draws its own rig); ``stacklevel`` as ``check_camera``'s, from the
        caller of this method's caller."""
        world = getattr(self.env.unwrapped, "world", None)
        if world is not None and world is self._checked_world:
            return
        self._checked_world = world
        self.prediction.check_camera(env_camera_rig(self.env), "environment camera", stacklevel)

    def _on_reset(self) -> None:
        self._check_rig(stacklevel=4)

    def _apply(self, obs: dict, info: dict) -> tuple[dict, dict]:
        truth = info.get("depth_true")
        batch = {k: v[None] for k, v in obs.items()}
        out, errors = self.prediction.apply(batch, None if truth is None else truth[None])
        info = {**info, **self.prediction.info_entries(errors[0] if errors else None)}
        return {k: v[0] for k, v in out.items()}, info


class PredictedDepthVector(ObsInfoWrapper, gym.vector.VectorWrapper):
    """:class:`PredictedDepth` for a Gymnasium ``VectorEnv`` (sync or async): one forward pass
    per step for all environments. ``info["depth_error"]`` holds arrays ``abs_rel``, ``rmse``.

    The camera rig is compared when the wrapper is made: each sub-environment's loaded world
    for a ``SyncVectorEnv``, else the nominal robot rig of the sub-environments' scene family
    (their ``scene_name``, ``height``, ``width``); ``rescale_focal`` then applies one factor
    to all."""

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        estimator: DepthEstimator | str | os.PathLike[str],
        config: PredictedDepthConfig | None = None,
        **fields: Any,
    ) -> None:
        super().__init__(env)
        self.prediction = DepthPrediction(
            estimator, env.single_observation_space, config,
            lambda: env.get_attr("max_depth")[0], **fields,
        )  # fmt: skip
        self.prediction.check_camera(vector_camera_rig(env), "environment camera", 2)
        self.single_observation_space = self.prediction.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

    def _apply(self, obs: dict, infos: dict) -> tuple[dict, dict]:
        truth = infos.get("depth_true")
        out, errors = self.prediction.apply(obs, truth)
        infos = dict(infos)
        for i in range(self.num_envs):
            infos = self._add_info(
                infos, self.prediction.info_entries(errors[i] if errors else None), i
            )
        return out, infos
