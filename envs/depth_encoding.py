"""The depth observation's encodings: ``uint8`` levels up to a per-scene ``max_depth`` (what
the agents see) or float32 metres, their inverse and observation space."""

from __future__ import annotations

from typing import Literal

import numpy as np
from gymnasium import spaces

from depth.metrics import MAX_DEPTH_INDOOR
from envs.camera import FAR_M

#: Depth of the uint8 encoding's level 255 per scene, m: the range a robot navigates by.
#: Indoor: the 10 m evaluation cap (levels of 3.9 cm). Street: 20 m, not the 80 m evaluation
#: cap, whose 31 cm levels lift the near road by up to 9 cm under the robot's pitched camera
#: and hide a 15 cm kerb from a depth-based controller (levels here: 7.8 cm).
NAV_MAX_DEPTH = {"indoor": MAX_DEPTH_INDOOR, "street": 20.0}

DepthEncoding = Literal["uint8", "float"]


def encode_depth(depth: np.ndarray, encoding: DepthEncoding, max_depth: float) -> np.ndarray:
    """Depth maps ``(..., H, W)`` in metres (0 = no surface) as a ``(..., H, W, 1)`` observation.

    ``"uint8"``: ``round(255 * min(depth, max_depth) / max_depth)``, with no surface (0) read as
    ``max_depth`` (255): far, which is what the robot needs to know. A level is
    ``max_depth / 255`` metres. ``"float"``: float32 metres (0 = no surface), capped at the
    renderer's far plane ``FAR_M`` (nothing deeper is ever measured)."""
    d = np.asarray(depth, dtype=np.float32)
    if encoding == "float":
        return np.minimum(d, np.float32(FAR_M))[..., None]
    if encoding != "uint8":
        raise ValueError(f"unknown depth encoding {encoding!r}; choose 'uint8' or 'float'")
    far = np.where(d > 0, np.minimum(d, max_depth), max_depth)
    return np.round(far * (255.0 / max_depth)).astype(np.uint8)[..., None]


def decode_depth(obs: np.ndarray, encoding: DepthEncoding, max_depth: float) -> np.ndarray:
    """The inverse of :func:`encode_depth`: ``(..., H, W)`` float32 metres (``uint8`` levels
    back to metres, 255 meaning at least ``max_depth``)."""
    if encoding == "float":
        return np.asarray(obs[..., 0], dtype=np.float32)
    return obs[..., 0].astype(np.float32) * np.float32(max_depth / 255.0)


def depth_space(height: int, width: int, encoding: DepthEncoding, max_depth: float) -> spaces.Box:
    """The observation space of a depth map in ``encoding``."""
    if encoding == "uint8":
        return spaces.Box(0, 255, (height, width, 1), np.uint8)
    if encoding == "float":
        return spaces.Box(0.0, FAR_M, (height, width, 1), np.float32)
    raise ValueError(f"unknown depth encoding {encoding!r}; choose 'uint8' or 'float'")
