"""Wrappers that put BDEdepth-predicted (or noisy) depth in front of an agent, and record it.

| wrapper | wraps | what it does |
|---|---|---|
| :class:`PredictedDepth` | one ``gymnasium.Env`` | depth predicted from the ``rgb`` observation, one image per forward pass |
| :class:`PredictedDepthVector` | a ``gymnasium.vector.VectorEnv`` | the same, one forward pass for all environments |
| :class:`VecPredictedDepth` | a stable-baselines3 ``VecEnv`` | the same, for SB3's vectorised environments |
| :class:`DepthNoise` | one ``gymnasium.Env`` | depth-sensor noise on the ``depth`` observation |
| :class:`RecordDepthVideo` | one ``gymnasium.Env`` | mp4 per episode: RGB, predicted depth, true depth |

The three predicted-depth wrappers share :class:`DepthPrediction`, so they give the same
observations (to the float tolerance of batched convolutions, at most one uint8 level).

Scale of the prediction (``scale``):

| value | depth delivered | for |
|---|---|---|
| ``"metric"`` | the network's metres; needs a stereo-trained (metric) estimator | agents |
| ``"median-true"`` | rescaled per image by ``median(true) / median(predicted)``: **privileged**, it reads the exact depth | analysis only |
| ``"none"`` | the network's output as it is (a monocular model's arbitrary scale) | agents, ablations |

``"median-true"`` and ``depth_error=True`` need the exact depth of each frame: make the
environment with ``info_depth_true=True`` (``info["depth_true"]``). Every step's ``info`` says
which scale was used (``info["depth_pred_scale"]``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import cv2
import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.vector.utils import batch_space
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from depth.colormap import colorize_depth
from depth.estimator import DepthEstimator
from depth.metrics import MIN_DEPTH, compute_metrics, median_ratio, valid_mask
from envs.pointnav import DepthEncoding, decode_depth, depth_space, encode_depth

DepthScale = Literal["metric", "median-true", "none"]
SCALES: tuple[str, ...] = ("metric", "median-true", "none")
ASPECT_TOLERANCE = 0.02
"""Largest relative difference between the camera's and the network's aspect ratios that
:class:`DepthPrediction` accepts without ``check_aspect=False``."""


class DepthTruthMissing(RuntimeError):
    """A wrapper needs the exact depth and the environment does not report it."""


def _need_truth(where: str) -> DepthTruthMissing:
    return DepthTruthMissing(
        f"{where} has no 'depth_true': scale='median-true' and depth_error=True need the exact "
        "depth; make the environment with info_depth_true=True"
    )


class DepthPrediction:
    """Depth predicted from a batch of ``rgb`` observations, scaled and encoded as an
    observation: the part every predicted-depth wrapper shares.

    Args:
        estimator: a :class:`~depth.estimator.DepthEstimator` or a checkpoint path.
        observation_space: the environment's (single) ``Dict`` observation space; it must
            hold ``rgb`` ``(H, W, 3)`` uint8.
        scale: ``"metric"``, ``"median-true"`` (privileged) or ``"none"``, see the module doc.
        mode: ``"replace"`` puts the prediction under ``depth``; ``"add"`` under ``depth_pred``,
            keeping the true ``depth``.
        encoding: ``"uint8"`` or ``"float"``; None follows the environment's ``depth`` space
            (uint8 when it has none).
        max_depth: depth of uint8 level 255 and upper cap of the median scaling and errors, m.
        depth_error: report ``abs_rel`` and ``rmse`` of the delivered prediction against the
            exact depth (``info["depth_error"]``).
        check_aspect: refuse a camera whose aspect ratio differs from the network's by more
            than ``ASPECT_TOLERANCE`` (the resize would distort the geometry it learnt).
        device: where a checkpoint given by path runs.
        threads: torch CPU threads of the forward pass (None: the process's setting). A
            batched wrapper over subprocess environments can give the network every core
            while the workers, which only render, wait for the next action.
    """

    def __init__(
        self,
        estimator: DepthEstimator | str | os.PathLike[str],
        observation_space: spaces.Space,
        scale: DepthScale = "metric",
        mode: Literal["replace", "add"] = "replace",
        encoding: DepthEncoding | None = None,
        max_depth: float | None = None,
        depth_error: bool = False,
        check_aspect: bool = True,
        device: str = "cpu",
        threads: int | None = None,
    ) -> None:
        if not isinstance(estimator, DepthEstimator):
            estimator = DepthEstimator.from_checkpoint(estimator, device=device)
        if scale not in SCALES:
            raise ValueError(f"unknown scale {scale!r}; choose one of {', '.join(SCALES)}")
        if mode not in ("replace", "add"):
            raise ValueError(f"unknown mode {mode!r}; choose 'replace' or 'add'")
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
        if scale == "metric" and estimator.scale != "metric":
            raise ValueError(
                "scale='metric' needs a metric (stereo-trained) estimator; this checkpoint is "
                f"{estimator.scale!r}: use scale='none' or the privileged 'median-true'"
            )
        h, w = rgb.shape[:2]
        nh, nw = estimator.input_size
        if check_aspect and abs((w / h) / (nw / nh) - 1.0) > ASPECT_TOLERANCE:
            raise ValueError(
                f"the estimator runs at {nh}x{nw} (aspect {nw / nh:.2f}) but the camera gives "
                f"{h}x{w} (aspect {w / h:.2f}); resizing would distort the image: make the "
                f"environment with a width of about {round(h * nw / nh)}, or pass "
                "check_aspect=False"
            )
        depth = observation_space.spaces.get("depth")
        if encoding is None:
            encoding = "float" if depth is not None and depth.dtype == np.float32 else "uint8"
        if max_depth is None:
            raise ValueError("max_depth is needed (the environment does not say it)")
        if threads is not None and threads < 1:
            raise ValueError(f"threads must be >= 1 (or None), got {threads}")
        self.estimator = estimator
        self.threads = threads
        self.scale: DepthScale = scale
        self.mode = mode
        self.key = "depth" if mode == "replace" else "depth_pred"
        self.encoding: DepthEncoding = encoding
        self.max_depth = float(max_depth)
        self.depth_error = depth_error
        self.needs_truth = scale == "median-true" or depth_error
        spaces_ = dict(observation_space.spaces)
        spaces_[self.key] = depth_space(h, w, encoding, self.max_depth)
        self.observation_space = spaces.Dict(spaces_)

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
            raise _need_truth("the environment's info")
        pred = self.metres(obs["rgb"], truth)
        out = dict(obs)
        out[self.key] = encode_depth(pred, self.encoding, self.max_depth)
        return out, (self.errors(pred, truth) if self.depth_error else None)

    def info_entries(self, error: dict[str, float] | None) -> dict[str, Any]:
        entries: dict[str, Any] = {"depth_pred_scale": self.scale}
        if error is not None:
            entries["depth_error"] = error
        return entries


def _max_depth(given: float | None, lookup) -> float | None:
    if given is not None:
        return given
    try:
        return float(lookup())
    except AttributeError:
        return None


class PredictedDepth(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Replace (or add beside) the ``depth`` observation with the BDEdepth prediction from the
    ``rgb`` observation, one image per forward pass. Arguments as :class:`DepthPrediction`;
    ``max_depth`` defaults to the environment's.

    >>> env = PredictedDepth(gym.make("SimDepth/PointNav-Indoor-v0"), "model.pth")  # doctest: +SKIP
    """

    def __init__(
        self,
        env: gym.Env,
        estimator: DepthEstimator | str | os.PathLike[str],
        scale: DepthScale = "metric",
        mode: Literal["replace", "add"] = "replace",
        encoding: DepthEncoding | None = None,
        max_depth: float | None = None,
        depth_error: bool = False,
        check_aspect: bool = True,
        threads: int | None = None,
    ) -> None:
        # What env.spec records to rebuild this wrapper (as Gymnasium's own wrappers do).
        gym.utils.RecordConstructorArgs.__init__(
            self, estimator=estimator, scale=scale, mode=mode, encoding=encoding,
            max_depth=max_depth, depth_error=depth_error, check_aspect=check_aspect,
            threads=threads,
        )  # fmt: skip
        gym.Wrapper.__init__(self, env)
        self.prediction = DepthPrediction(
            estimator,
            env.observation_space,
            scale,
            mode,
            encoding,
            _max_depth(max_depth, lambda: env.get_wrapper_attr("max_depth")),
            depth_error,
            check_aspect,
            threads=threads,
        )
        self.observation_space = self.prediction.observation_space

    def _apply(self, obs: dict, info: dict) -> tuple[dict, dict]:
        truth = info.get("depth_true")
        batch = {k: v[None] for k, v in obs.items()}
        out, errors = self.prediction.apply(batch, None if truth is None else truth[None])
        info = {**info, **self.prediction.info_entries(errors[0] if errors else None)}
        return {k: v[0] for k, v in out.items()}, info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._apply(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._apply(obs, info)
        return obs, reward, terminated, truncated, info


class PredictedDepthVector(gym.vector.VectorWrapper):
    """:class:`PredictedDepth` for a Gymnasium ``VectorEnv`` (sync or async): one forward pass
    per step for all environments. ``info["depth_error"]`` holds arrays ``abs_rel``, ``rmse``."""

    def __init__(
        self,
        env: gym.vector.VectorEnv,
        estimator: DepthEstimator | str | os.PathLike[str],
        scale: DepthScale = "metric",
        mode: Literal["replace", "add"] = "replace",
        encoding: DepthEncoding | None = None,
        max_depth: float | None = None,
        depth_error: bool = False,
        check_aspect: bool = True,
        threads: int | None = None,
    ) -> None:
        super().__init__(env)
        self.prediction = DepthPrediction(
            estimator,
            env.single_observation_space,
            scale,
            mode,
            encoding,
            _max_depth(max_depth, lambda: env.get_attr("max_depth")[0]),
            depth_error,
            check_aspect,
            threads=threads,
        )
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

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        obs, infos = self.env.reset(seed=seed, options=options)
        return self._apply(obs, infos)

    def step(self, actions):
        obs, rewards, terminations, truncations, infos = self.env.step(actions)
        obs, infos = self._apply(obs, infos)
        return obs, rewards, terminations, truncations, infos


class VecPredictedDepth(VecEnvWrapper):
    """:class:`PredictedDepth` for a stable-baselines3 ``VecEnv`` (``DummyVecEnv``,
    ``SubprocVecEnv``): one forward pass per step, terminal observations of finished
    episodes (``info["terminal_observation"]``) included."""

    def __init__(
        self,
        venv: VecEnv,
        estimator: DepthEstimator | str | os.PathLike[str],
        scale: DepthScale = "metric",
        mode: Literal["replace", "add"] = "replace",
        encoding: DepthEncoding | None = None,
        max_depth: float | None = None,
        depth_error: bool = False,
        check_aspect: bool = True,
        threads: int | None = None,
    ) -> None:
        self.prediction = DepthPrediction(
            estimator,
            venv.observation_space,
            scale,
            mode,
            encoding,
            _max_depth(max_depth, lambda: venv.get_attr("max_depth")[0]),
            depth_error,
            check_aspect,
            threads=threads,
        )
        super().__init__(venv, observation_space=self.prediction.observation_space)

    def _truth(self, infos: Sequence[dict], where: str) -> np.ndarray | None:
        if not self.prediction.needs_truth:
            return None
        if any("depth_true" not in info for info in infos):
            raise _need_truth(where)
        return np.stack([info["depth_true"] for info in infos])

    def reset(self):
        obs = self.venv.reset()
        infos = self.venv.reset_infos
        out, errors = self.prediction.apply(dict(obs), self._truth(infos, "reset_infos"))
        for i, info in enumerate(infos):
            info.update(self.prediction.info_entries(errors[i] if errors else None))
        return out

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        n = len(dones)
        done = [i for i in range(n) if dones[i]]
        # The returned observation of a finished env is its reset observation (its truth is in
        # reset_infos); the step's info belongs to the terminal one.
        now_infos = [self.venv.reset_infos[i] if dones[i] else infos[i] for i in range(n)]
        batch = dict(obs)
        if done:
            terminal = [infos[i]["terminal_observation"] for i in done]
            batch = {
                k: np.concatenate([v, np.stack([t[k] for t in terminal])]) for k, v in batch.items()
            }
            now_infos = now_infos + [infos[i] for i in done]
        out, errors = self.prediction.apply(batch, self._truth(now_infos, "infos"))
        result = {k: v[:n] for k, v in out.items()}
        for j, i in enumerate(done):
            infos[i]["terminal_observation"] = {k: v[n + j] for k, v in out.items()}
        for i in range(n):
            # The step's info describes the frame it came with: the terminal one when done.
            k = n + done.index(i) if dones[i] else i
            infos[i].update(self.prediction.info_entries(errors[k] if errors else None))
            if dones[i]:
                self.venv.reset_infos[i].update(
                    self.prediction.info_entries(errors[i] if errors else None)
                )
        return result, rewards, dones, infos


# --------------------------------------------------------------------------------------------
# Depth-sensor noise


def depth_noise(
    depth: np.ndarray,
    rng: np.random.Generator,
    std: float = 0.0,
    std_per_m: float = 0.0,
    missing: float = 0.0,
    edge_dropout: float = 0.0,
    edge_threshold: float = 0.1,
    quantization: float = 0.0,
    scale: float = 1.0,
    blur: float = 0.0,
) -> np.ndarray:
    """A noisy copy of ``depth`` ``(H, W)`` metres (0 = no reading), as a depth sensor sees it
    (or, with ``blur`` and ``scale``, as a depth network's errors look).

    In this order: a Gaussian blur of ``blur`` pixels standard deviation over the readings
    (depth smeared across object edges, as predicted depth is); a global ``scale`` error (the
    readings times ``scale``); Gaussian noise of standard deviation ``std + std_per_m * d`` (metres;
    ``std_per_m`` is the distance-proportional part, as for time-of-flight sensors); dropped
    pixels with probability ``missing`` everywhere and ``edge_dropout`` on depth edges (a
    neighbour differs by more than ``edge_threshold`` relative depth, where stereo and
    structured-light sensors lose their readings); rounding to multiples of ``quantization``
    metres. Dropped pixels read 0 (no reading). Noise never makes a reading negative (clipped
    at 0.001 m)."""
    d = np.asarray(depth, dtype=np.float64)
    if d.ndim != 2:
        raise ValueError(f"expected a depth map (H, W), got shape {d.shape}")
    for name, value in (("std", std), ("std_per_m", std_per_m), ("quantization", quantization),
                        ("blur", blur)):  # fmt: skip
        if value < 0:
            raise ValueError(f"{name} must be >= 0, got {value}")
    if not scale > 0:
        raise ValueError(f"scale must be > 0, got {scale}")
    for name, value in (("missing", missing), ("edge_dropout", edge_dropout)):
        if not 0 <= value <= 1:
            raise ValueError(f"{name} must be a probability in [0, 1], got {value}")
    has = d > 0
    if blur > 0:  # normalised over the readings, so that "no reading" pulls nothing towards 0
        k = 2 * int(math.ceil(3 * blur)) + 1
        num = cv2.GaussianBlur(np.where(has, d, 0.0), (k, k), blur, borderType=cv2.BORDER_REFLECT)
        den = cv2.GaussianBlur(has.astype(np.float64), (k, k), blur, borderType=cv2.BORDER_REFLECT)
        d = np.where(has, num / np.maximum(den, 1e-12), 0.0)
    if scale != 1.0:
        d = d * scale
    out = d.copy()
    if std > 0 or std_per_m > 0:
        sigma = std + std_per_m * d
        out = np.where(has, np.maximum(d + sigma * rng.standard_normal(d.shape), 1e-3), 0.0)
    drop = np.zeros(d.shape, bool)
    if missing > 0:
        drop |= rng.random(d.shape) < missing
    if edge_dropout > 0:
        safe = np.where(has, d, np.inf)
        lo = cv2.erode(safe, np.ones((3, 3), np.uint8))
        hi = cv2.dilate(np.where(has, d, 0.0), np.ones((3, 3), np.uint8))
        edges = has & ((hi - lo) > edge_threshold * d)
        drop |= edges & (rng.random(d.shape) < edge_dropout)
    out[drop] = 0.0
    if quantization > 0:
        out = np.where(out > 0, np.maximum(np.round(out / quantization), 1) * quantization, 0.0)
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
        std: float = 0.0,
        std_per_m: float = 0.0,
        missing: float = 0.0,
        edge_dropout: float = 0.0,
        edge_threshold: float = 0.1,
        quantization: float = 0.0,
        scale: float = 1.0,
        blur: float = 0.0,
        key: str = "depth",
        seed: int | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, std=std, std_per_m=std_per_m, missing=missing, edge_dropout=edge_dropout,
            edge_threshold=edge_threshold, quantization=quantization, scale=scale, blur=blur,
            key=key, seed=seed,
        )  # fmt: skip
        gym.ObservationWrapper.__init__(self, env)
        if (
            not isinstance(env.observation_space, spaces.Dict)
            or key not in env.observation_space.spaces
        ):
            raise ValueError(f"DepthNoise needs a Dict observation with a {key!r} key")
        self.params = dict(
            std=std,
            std_per_m=std_per_m,
            missing=missing,
            edge_dropout=edge_dropout,
            edge_threshold=edge_threshold,
            quantization=quantization,
            scale=scale,
            blur=blur,
        )
        depth_noise(np.ones((2, 2)), np.random.default_rng(0), **self.params)  # validate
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
        noisy = depth_noise(metres, self._rng, **self.params)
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


# --------------------------------------------------------------------------------------------
# Video


class RecordDepthVideo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Write each episode to ``folder/episode-NNNN.mp4`` (OpenCV, ``mp4v``): three panels side
    by side, the ``rgb`` observation, the predicted depth (``depth_pred``, else ``depth``) and
    the exact depth (``info["depth_true"]``, needs ``info_depth_true=True``), both depths
    coloured on one inverse-depth scale from ``min_depth`` to ``max_depth``.

    Put it outside :class:`PredictedDepth` (``mode="add"`` keeps the true ``depth`` too)."""

    def __init__(
        self,
        env: gym.Env,
        folder: str | os.PathLike[str],
        fps: float | None = None,
        min_depth: float = 0.3,
        max_depth: float | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, folder=str(folder), fps=fps, min_depth=min_depth, max_depth=max_depth
        )
        gym.Wrapper.__init__(self, env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or "rgb" not in space.spaces:
            raise ValueError("RecordDepthVideo needs a Dict observation with an 'rgb' key")
        self.pred_key = "depth_pred" if "depth_pred" in space.spaces else "depth"
        if self.pred_key not in space.spaces:
            raise ValueError("RecordDepthVideo needs a 'depth_pred' or 'depth' observation")
        self.pred_encoding: DepthEncoding = (
            "uint8" if space[self.pred_key].dtype == np.uint8 else "float"
        )
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.fps = float(fps or env.metadata.get("render_fps", 4))
        self.min_depth = min_depth
        self.max_depth = float(max_depth or env.get_wrapper_attr("max_depth"))
        self.episode = -1
        self.last_frame: np.ndarray | None = None
        self._writer: cv2.VideoWriter | None = None

    def panels(self, obs: dict, info: dict) -> np.ndarray:
        """The RGB | predicted | true depth frame ``(H, 3W, 3)`` uint8 RGB of one step."""
        if "depth_true" not in info:
            raise _need_truth("RecordDepthVideo: the step's info")
        pred = decode_depth(obs[self.pred_key], self.pred_encoding, self.max_depth)
        lo, hi = self.min_depth, self.max_depth
        return np.concatenate(
            [
                obs["rgb"],
                colorize_depth(pred, lo, hi),
                colorize_depth(info["depth_true"], lo, hi),
            ],
            axis=1,
        )

    def _write(self, obs: dict, info: dict) -> None:
        frame = self.panels(obs, info)
        if self._writer is None:
            self.episode += 1
            path = self.folder / f"episode-{self.episode:04d}.mp4"
            h, w = frame.shape[:2]
            self._writer = cv2.VideoWriter(
                str(path), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, (w, h)
            )
            if not self._writer.isOpened():
                raise RuntimeError(f"OpenCV cannot write {path} (no mp4v encoder?)")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.last_frame = frame

    def _finish(self) -> None:
        if self._writer is not None:
            self._writer.release()
            self._writer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        self._finish()
        obs, info = self.env.reset(seed=seed, options=options)
        self._write(obs, info)
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._write(obs, info)
        if terminated or truncated:
            self._finish()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._finish()
        super().close()
