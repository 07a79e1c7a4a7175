"""Wrappers that put BDEdepth-predicted (or noisy) depth in front of an agent, and record it.

| wrapper | wraps | what it does |
|---|---|---|
| :class:`PredictedDepth` | one ``gymnasium.Env`` | depth predicted from the ``rgb`` observation, one image per forward pass |
| :class:`PredictedDepthVector` | a ``gymnasium.vector.VectorEnv`` | the same, one forward pass for all environments |
| :class:`DepthNoise` | one ``gymnasium.Env`` | depth-sensor noise on the ``depth`` observation |
| :class:`StereoDepth` | one ``gymnasium.Env`` | classical stereo depth (OpenCV SGBM) from ``rgb`` and ``stereo_rgb`` |
| :class:`RecordDepthVideo` | one ``gymnasium.Env`` | mp4 per episode: RGB, predicted depth, true depth |

The predicted-depth wrappers, and ``agents.vec_depth.VecPredictedDepth`` for a
stable-baselines3 ``VecEnv``, share :class:`DepthPrediction`, so they give the same
observations (to the float tolerance of batched convolutions, at most one uint8 level).

Each takes its settings as one frozen config (:mod:`envs.wrappers.configs`:
:class:`DepthNoiseConfig`, :class:`PredictedDepthConfig`, :class:`StereoDepthConfig`), or the
config's fields as keywords. Scales of the prediction: :mod:`envs.wrappers.prediction`.
Exported lazily, so that ``from envs.wrappers import DepthNoise`` (or ``StereoDepth``, or a
config) does not import torch.
"""

from typing import Any

_LAZY = {
    "ASPECT_TOLERANCE": "prediction", "SCALES": "prediction", "DepthPrediction": "prediction",
    "DepthScale": "prediction", "DepthTruthMissing": "truth",
    "PredictedDepth": "prediction", "PredictedDepthVector": "prediction",
    "DepthNoise": "noise", "depth_noise": "noise", "RecordDepthVideo": "video",
    "StereoDepth": "stereo", "DepthNoiseConfig": "configs", "PredictedDepthConfig": "configs",
    "StereoDepthConfig": "configs",
}  # fmt: skip
__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(f"envs.wrappers.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'envs.wrappers' has no attribute {name!r}")
