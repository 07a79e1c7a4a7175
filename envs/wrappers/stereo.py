"""Classical stereo depth in front of an agent (:class:`StereoDepth`): semi-global matching
(:func:`envs.stereo.sgbm_depth`) on the robot's ``rgb`` (left) and ``stereo_rgb`` (right)
images, in place of (or beside) the ``depth`` observation."""

from __future__ import annotations

from typing import Any, Literal

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from envs.camera import camera_intrinsics
from envs.depth_encoding import DepthEncoding, decode_depth, depth_space, encode_depth
from envs.stereo import StereoConfig, sgbm_depth

StereoFill = Literal["none", "incoming"]
FILLS: tuple[str, ...] = ("none", "incoming")
LEFT_CAMERA = "robot/cam2"
"""The navigation robot's left camera, whose image is ``rgb`` (``stereo_rgb`` is ``cam3``)."""


def encode_stereo(depth: np.ndarray, encoding: DepthEncoding, max_depth: float) -> np.ndarray:
    """Stereo depth ``(H, W)`` metres (0 = no match) as a ``(H, W, 1)`` observation in
    ``encoding``. ``"uint8"``: level ``clip(round(255 * d / max_depth), 1, 255)`` for a
    reading (255: at least ``max_depth``), **level 0 for no match** (no reading, as a
    dropped pixel of :class:`envs.wrappers.DepthNoise`; unlike the exact depth, where no
    surface reads 255). ``"float"``: metres capped at the far plane, 0 for no match."""
    d = np.asarray(depth, dtype=np.float32)
    if encoding == "float":
        return encode_depth(d, "float", max_depth)
    levels = encode_depth(d, "uint8", max_depth)[..., 0]
    levels = np.maximum(levels, 1)
    levels[d <= 0] = 0
    return levels[..., None]


class StereoDepth(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Depth from the robot's stereo pair by semi-global matching (OpenCV ``StereoSGBM``,
    settings :class:`envs.stereo.StereoConfig`) under ``depth``, in the environment's encoding.

    The environment must render ``rgb`` (the left camera) and ``stereo_rgb`` (the right one):
    ``obs_keys=("rgb", "stereo_rgb", "depth", "pointgoal")``. ``fx`` and ``baseline`` are read
    from the environment's current scene (its rig is drawn per scene: the focal length varies
    by about 1 % between scenes), unless given.

    Args:
        env: a ``Dict``-observation environment with ``rgb`` and ``stereo_rgb`` (the
            navigation env, ``envs.pointnav.PointNavEnv``, or one wrapping it).
        config: the matcher's settings (default: :class:`~envs.stereo.StereoConfig`'s).
        fill: what an unmatched pixel reads. ``"none"``: no reading (uint8 level 0, float
            0); ``"incoming"``: the ``depth`` the wrapped environment delivers there (e.g. a
            :class:`envs.wrappers.PredictedDepth`'s prediction: stereo where it matches, the
            network elsewhere).
        mode: ``"replace"`` puts the stereo depth under ``depth``; ``"add"`` under
            ``depth_stereo``, keeping ``depth`` as it is.
        encoding: ``"uint8"`` or ``"float"``; None follows the environment's ``depth`` space
            (uint8 when it has none).
        max_depth: depth of uint8 level 255, m (default: the environment's ``max_depth``).
        fx, baseline: the left camera's focal length (pixels) and the baseline (m); None: the
            current scene's.

    Every step's ``info["stereo_matched"]`` is the fraction of pixels that SGBM matched.
    """

    def __init__(
        self,
        env: gym.Env,
        config: StereoConfig | None = None,
        fill: StereoFill = "none",
        mode: Literal["replace", "add"] = "replace",
        encoding: DepthEncoding | None = None,
        max_depth: float | None = None,
        fx: float | None = None,
        baseline: float | None = None,
    ) -> None:
        gym.utils.RecordConstructorArgs.__init__(
            self, config=config, fill=fill, mode=mode, encoding=encoding, max_depth=max_depth,
            fx=fx, baseline=baseline,
        )  # fmt: skip
        gym.Wrapper.__init__(self, env)
        space = env.observation_space
        missing = [k for k in ("rgb", "stereo_rgb") if not isinstance(space, spaces.Dict)
                   or k not in space.spaces]  # fmt: skip
        if missing:
            raise ValueError(
                f"StereoDepth needs the stereo pair, and the environment does not render "
                f"{' or '.join(repr(k) for k in missing)}: make it with 'rgb' (left camera) "
                "and 'stereo_rgb' (right camera) in obs_keys, e.g. "
                "obs_keys=('rgb', 'stereo_rgb', 'depth', 'pointgoal')"
            )
        if space["rgb"].shape != space["stereo_rgb"].shape:
            raise ValueError(
                f"'rgb' {space['rgb'].shape} and 'stereo_rgb' {space['stereo_rgb'].shape} "
                "differ in shape"
            )
        if fill not in FILLS:
            raise ValueError(f"unknown fill {fill!r}; choose one of {', '.join(FILLS)}")
        if mode not in ("replace", "add"):
            raise ValueError(f"unknown mode {mode!r}; choose 'replace' or 'add'")
        depth = space.spaces.get("depth")
        if fill == "incoming" and depth is None:
            raise ValueError("fill='incoming' keeps the incoming 'depth': the env has none")
        if encoding is None:
            encoding = "float" if depth is not None and depth.dtype == np.float32 else "uint8"
        if encoding not in ("uint8", "float"):
            raise ValueError(f"unknown depth encoding {encoding!r}; choose 'uint8' or 'float'")
        for name, value in (("fx", fx), ("baseline", baseline), ("max_depth", max_depth)):
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")
        self.config = config or StereoConfig()
        self.fill: StereoFill = fill
        self.mode = mode
        self.key = "depth" if mode == "replace" else "depth_stereo"
        self.encoding: DepthEncoding = encoding
        self.max_depth = float(max_depth or env.get_wrapper_attr("max_depth"))
        self._incoming: DepthEncoding = (
            "uint8" if depth is None or depth.dtype == np.uint8 else "float"
        )
        self._fx, self._baseline = fx, baseline
        h, w = space["rgb"].shape[:2]
        self.observation_space = spaces.Dict(
            {**space.spaces, self.key: depth_space(h, w, encoding, self.max_depth)}
        )

    def rig(self) -> tuple[float, float]:
        """``(fx, baseline)`` of the current scene: the left camera's focal length in pixels
        at the observation's size and the baseline in metres (the ones given, else the
        environment's current scene rig)."""
        if self._fx is not None and self._baseline is not None:
            return self._fx, self._baseline
        world = getattr(self.env.unwrapped, "world", None)
        if world is None:
            raise RuntimeError(
                "StereoDepth reads fx and baseline from the navigation env's scene "
                "(env.unwrapped.world, after reset); this env has none: pass fx= and baseline="
            )
        h, w = self.observation_space["rgb"].shape[:2]
        fx = self._fx or float(camera_intrinsics(world.model, LEFT_CAMERA, h, w)[0, 0])
        return fx, self._baseline or float(world.scene.rig.baseline)

    def stereo_metres(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """The SGBM depth ``(H, W)`` float32 metres of an observation's pair (0: no match)."""
        fx, baseline = self.rig()
        return sgbm_depth(obs["rgb"], obs["stereo_rgb"], fx, baseline, config=self.config)

    def _apply(self, obs: dict, info: dict) -> tuple[dict, dict[str, Any]]:
        metres = self.stereo_metres(obs)
        matched = metres > 0
        out = dict(obs)
        enc = encode_stereo(metres, self.encoding, self.max_depth)
        if self.fill == "incoming":
            incoming = obs["depth"]
            if self._incoming != self.encoding:  # re-encode what the env delivered
                incoming = encode_depth(
                    decode_depth(incoming, self._incoming, self.max_depth), self.encoding,
                    self.max_depth,
                )  # fmt: skip
            enc = np.where(matched[..., None], enc, incoming).astype(enc.dtype)
        out[self.key] = enc
        return out, {**info, "stereo_matched": float(matched.mean())}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return self._apply(obs, info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        obs, info = self._apply(obs, info)
        return obs, reward, terminated, truncated, info
