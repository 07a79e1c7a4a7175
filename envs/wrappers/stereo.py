"""Classical stereo depth in front of an agent (:class:`StereoDepth`): semi-global matching
(:func:`depth.stereo.sgbm_depth`) on the robot's ``rgb`` (left) and ``stereo_rgb`` (right)
images, in place of (or beside) the ``depth`` observation."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from depth.stereo import StereoConfig, sgbm_depth
from envs.camera import camera_intrinsics
from envs.config_tools import config_with
from envs.depth_encoding import DepthEncoding, decode_depth, depth_space, encode_depth
from envs.wrappers.base import ObsInfoWrapper
from envs.wrappers.configs import FILLS, StereoDepthConfig, StereoFill  # noqa: F401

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


class StereoDepth(ObsInfoWrapper, gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Depth from the robot's stereo pair by semi-global matching (OpenCV ``StereoSGBM``,
    settings :class:`depth.stereo.StereoConfig`) under ``depth``, in the environment's encoding.

    The environment must render ``rgb`` (the left camera) and ``stereo_rgb`` (the right one):
    ``obs_keys=("rgb", "stereo_rgb", "depth", "pointgoal")``. ``fx`` and ``baseline`` are read
    from the environment's current scene (its rig is drawn per scene: the focal length varies
    by about 1 % between scenes), unless given.

    Args:
        env: a ``Dict``-observation environment with ``rgb`` and ``stereo_rgb`` (the
            navigation env, ``envs.pointnav.PointNavEnv``, or one wrapping it).
        config: a :class:`~envs.wrappers.configs.StereoDepthConfig` (what is matched and how
            the depth is delivered: ``fill``, ``mode``, ``encoding``, ``max_depth``, ``fx``,
            ``baseline``, the matcher's ``sgbm`` settings), or just the matcher's
            :class:`~depth.stereo.StereoConfig`.
        **fields: the config's fields as keywords (``StereoDepth(env, fill="incoming")``),
            replacing those of ``config``.

    Every step's ``info["stereo_matched"]`` is the fraction of pixels that SGBM matched.
    """

    def __init__(
        self,
        env: gym.Env,
        config: StereoDepthConfig | StereoConfig | None = None,
        **fields: Any,
    ) -> None:
        if isinstance(config, StereoConfig):  # the matcher's settings alone
            config, fields = None, {"sgbm": config, **fields}
        cfg = self.config = config_with(StereoDepthConfig, config, fields)
        gym.utils.RecordConstructorArgs.__init__(self, config=cfg)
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
        depth = space.spaces.get("depth")
        if cfg.fill == "incoming" and depth is None:
            raise ValueError("fill='incoming' keeps the incoming 'depth': the env has none")
        encoding = cfg.encoding
        if encoding is None:
            encoding = "float" if depth is not None and depth.dtype == np.float32 else "uint8"
        self.fill: StereoFill = cfg.fill
        self.mode = cfg.mode
        self.key = cfg.key
        self.encoding: DepthEncoding = encoding
        self.max_depth = float(cfg.max_depth or env.get_wrapper_attr("max_depth"))
        self._incoming: DepthEncoding = (
            "uint8" if depth is None or depth.dtype == np.uint8 else "float"
        )
        self._fx, self._baseline = cfg.fx, cfg.baseline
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
        return sgbm_depth(obs["rgb"], obs["stereo_rgb"], fx, baseline, config=self.config.sgbm)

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
