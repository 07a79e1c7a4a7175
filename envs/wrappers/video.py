"""An mp4 per episode: RGB, the depth the agent sees and the exact depth (:class:`RecordDepthVideo`)."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from depth.colormap import colorize_depth
from envs.depth_encoding import DepthEncoding, decode_depth
from envs.wrappers.truth import need_truth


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
            raise need_truth("RecordDepthVideo: the step's info")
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
