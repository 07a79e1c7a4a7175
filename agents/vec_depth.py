"""BDEdepth-predicted depth for stable-baselines3's vectorised environments
(:class:`VecPredictedDepth`), on the same :class:`~envs.wrappers.prediction.DepthPrediction` as
the Gymnasium wrappers."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

from depth.estimator import DepthEstimator
from envs.wrappers.configs import PredictedDepthConfig
from envs.wrappers.prediction import DepthPrediction, vector_camera_rig
from envs.wrappers.truth import need_truth


class VecPredictedDepth(VecEnvWrapper):
    """:class:`PredictedDepth` for a stable-baselines3 ``VecEnv`` (``DummyVecEnv``,
    ``SubprocVecEnv``): one forward pass per step, terminal observations of finished
    episodes (``info["terminal_observation"]``) included. Arguments as
    :class:`~envs.wrappers.prediction.DepthPrediction` (a
    :class:`~envs.wrappers.configs.PredictedDepthConfig`, or its fields as keywords)."""

    def __init__(
        self,
        venv: VecEnv,
        estimator: DepthEstimator | str | os.PathLike[str],
        config: PredictedDepthConfig | None = None,
        **fields: Any,
    ) -> None:
        self.prediction = DepthPrediction(
            estimator, venv.observation_space, config,
            lambda: venv.get_attr("max_depth")[0], **fields,
        )  # fmt: skip
        # The model's rig against the environments' cameras: warned once, with both rigs.
        self.prediction.check_camera(vector_camera_rig(venv), "environment camera", 2)
        super().__init__(venv, observation_space=self.prediction.observation_space)

    def _truth(self, infos: Sequence[dict], where: str) -> np.ndarray | None:
        if not self.prediction.needs_truth:
            return None
        if any("depth_true" not in info for info in infos):
            raise need_truth(where)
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


class VecFuseStereo(VecEnvWrapper):
    """``fused-depth`` in training: ``depth`` becomes the stereo depth (``depth_stereo``, from
    per-environment :class:`envs.wrappers.StereoDepth` wrappers with ``mode="add"``) where SGBM
    matched and stays what it is (:class:`VecPredictedDepth`'s prediction) elsewhere; the
    ``depth_stereo`` key is dropped. Terminal observations included. Both depths in one
    encoding; an unmatched stereo pixel reads 0 (uint8 level 0 or float 0 m)."""

    def __init__(self, venv: VecEnv, key: str = "depth_stereo") -> None:
        space = venv.observation_space
        if key not in space.spaces or "depth" not in space.spaces:
            raise ValueError(
                f"VecFuseStereo needs 'depth' and {key!r} observations (StereoDepth with "
                "mode='add' in every environment)"
            )
        if space[key] != space["depth"]:
            raise ValueError(f"{key!r} {space[key]} and 'depth' {space['depth']} differ")
        self.key = key
        kept = type(space)({k: v for k, v in space.spaces.items() if k != key})
        super().__init__(venv, observation_space=kept)

    def _fuse(self, obs: dict) -> dict:
        stereo = obs[self.key]
        out = {k: v for k, v in obs.items() if k != self.key}
        out["depth"] = np.where(stereo > 0, stereo, obs["depth"]).astype(stereo.dtype)
        return out

    def reset(self):
        return self._fuse(dict(self.venv.reset()))

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = self._fuse(info["terminal_observation"])
        return self._fuse(dict(obs)), rewards, dones, infos
