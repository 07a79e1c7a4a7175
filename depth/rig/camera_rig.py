"""``Rig``: a camera rig as a depth model sees it (intrinsics at an image size, camera height,
pitch, field of view, stereo baseline), as plain data, and one rig for several."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np

from depth.geometry import intrinsics_from_fovy, resize_intrinsics


class RigError(ValueError):
    """A rig cannot be read (no calib.json, missing fields)."""


Range = tuple[float, float]


@dataclass(frozen=True)
class Rig:
    """A camera rig as a depth model sees it: pinhole intrinsics at an image size, and where
    the camera sits. Unknown values are None and are not compared."""

    fx: float
    """horizontal focal length, pixels at ``width`` x ``height``"""
    fy: float
    """vertical focal length, pixels at ``width`` x ``height``"""
    cx: float
    """principal point, pixels (OpenCV pixel-centre convention, ``depth.geometry``)"""
    cy: float
    """principal point, pixels"""
    width: int
    """image width the intrinsics are for, pixels"""
    height: int
    """image height the intrinsics are for, pixels"""
    camera_height: float | None = None
    """height of the camera above the ground, metres"""
    pitch_deg: float | None = None
    """downward pitch of the camera, degrees"""
    fovy_deg: float | None = None
    """vertical field of view, degrees"""
    baseline: float | None = None
    """stereo baseline, metres (monocular inference does not use it)"""
    camera_height_range: Range | None = None
    """(lowest, highest) camera height seen, metres (None: only ``camera_height``)"""
    pitch_range_deg: Range | None = None
    """(lowest, highest) pitch seen, degrees"""
    focal_range: Range | None = None
    """(lowest, highest) ``fy`` seen, pixels at ``width`` x ``height``; ``fx`` spreads alike"""
    source: str = ""
    """where the values come from (a dataset folder, a scene config, an environment)"""

    # -- construction ------------------------------------------------------------------

    @classmethod
    def from_K(
        cls, K: np.ndarray | Iterable[Iterable[float]], height: int, width: int, **kwargs: Any
    ) -> Rig:
        """A rig with the 3x3 intrinsics ``K`` of a ``height`` x ``width`` image; ``fovy_deg``
        follows from ``fy`` unless given. Other keyword arguments are the fields'."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise RigError(f"K must be 3x3, got shape {K.shape}")
        fy = float(K[1, 1])
        kwargs.setdefault("fovy_deg", math.degrees(2.0 * math.atan(0.5 * height / fy)))
        return cls(
            fx=float(K[0, 0]), fy=fy, cx=float(K[0, 2]), cy=float(K[1, 2]),
            width=int(width), height=int(height), **kwargs,
        )  # fmt: skip

    @classmethod
    def from_fovy(cls, fovy_deg: float, height: int, width: int, **kwargs: Any) -> Rig:
        """A centred square-pixel camera of vertical field of view ``fovy_deg``
        (``depth.geometry.intrinsics_from_fovy``)."""
        K = intrinsics_from_fovy(fovy_deg, height, width)
        return cls.from_K(K, height, width, fovy_deg=float(fovy_deg), **kwargs)

    @classmethod
    def from_calib(cls, calib: Mapping[str, Any], source: str = "") -> Rig:
        """The rig of one sequence's ``calib.json`` (``K``, ``height``, ``width``,
        ``fovy_deg``, ``camera_height``, ``pitch_deg``, ``baseline``)."""
        try:
            K, h, w = calib["K"], int(calib["height"]), int(calib["width"])
        except (KeyError, TypeError, ValueError) as err:
            raise RigError(f"{source or 'calib'}: no K / height / width ({err})") from None
        try:
            opt = {
                k: _float_or_none(calib.get(k)) for k in ("camera_height", "pitch_deg", "baseline")
            }
            fovy = _float_or_none(calib.get("fovy_deg"))
            fov = {"fovy_deg": fovy} if fovy else {}
            return cls.from_K(K, h, w, **opt, **fov, source=source)
        except (TypeError, ValueError) as err:
            raise RigError(f"{source or 'calib'}: not a camera calibration ({err})") from None

    @classmethod
    def from_calibs(cls, calibs: list[Mapping[str, Any]], source: str = "") -> Rig:
        """One rig for several sequences' ``calib.json``: intrinsics resized to the first
        one's image size and averaged, the spread of focal length, height and pitch kept in
        the ``*_range`` fields."""
        if not calibs:
            raise RigError(f"{source or 'calibs'}: no calib.json to read a rig from")
        rigs = [cls.from_calib(c, source) for c in calibs]
        return merge_rigs(rigs, source)

    # -- use ---------------------------------------------------------------------------

    @property
    def K(self) -> np.ndarray:
        """The 3x3 intrinsics, pixels at ``width`` x ``height``."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def resized(self, height: int, width: int) -> Rig:
        """The same rig with its intrinsics (and focal range) for images resized to
        ``height`` x ``width`` (``depth.geometry.resize_intrinsics``)."""
        if (height, width) == (self.height, self.width):
            return self
        K = resize_intrinsics(self.K, (self.height, self.width), (height, width))
        sy = height / self.height
        rng = None if self.focal_range is None else tuple(f * sy for f in self.focal_range)
        return replace(
            self, fx=float(K[0, 0]), fy=float(K[1, 1]), cx=float(K[0, 2]), cy=float(K[1, 2]),
            width=int(width), height=int(height), focal_range=rng,
        )  # fmt: skip

    def describe(self) -> str:
        """One line: focal length and image size, field of view, height, pitch, baseline."""
        parts = [f"fx {self.fx:.1f} fy {self.fy:.1f} px at {self.width}x{self.height}"]
        if self.fovy_deg is not None:
            parts.append(f"fovy {self.fovy_deg:.1f} deg")
        if self.camera_height is not None:
            parts.append(f"height {self.camera_height:.2f} m")
        if self.pitch_deg is not None:
            parts.append(f"pitch {self.pitch_deg:.1f} deg")
        if self.baseline is not None:
            parts.append(f"baseline {self.baseline:.2f} m")
        return ", ".join(parts)

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON, checkpoints): the fields, ranges as two-element lists."""
        d = asdict(self)
        for k in ("camera_height_range", "pitch_range_deg", "focal_range"):
            if d[k] is not None:
                d[k] = [float(v) for v in d[k]]
        return d

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Rig:
        """The inverse of :meth:`to_dict`; unknown keys are ignored."""
        names = set(cls.__dataclass_fields__)
        kw = {k: v for k, v in data.items() if k in names}
        try:
            for k in ("camera_height_range", "pitch_range_deg", "focal_range"):
                if kw.get(k) is not None:
                    lo, hi = kw[k]
                    kw[k] = (float(lo), float(hi))
            return cls(**kw)
        except (TypeError, ValueError) as err:
            raise RigError(f"not a rig: {err}") from None


def _float_or_none(v: Any) -> float | None:
    return None if v is None else float(v)


def _span(values: list[float | None]) -> Range | None:
    known = [v for v in values if v is not None]
    if not known:
        return None
    return (float(min(known)), float(max(known)))


def _mean(values: list[float | None]) -> float | None:
    known = [v for v in values if v is not None]
    return float(np.mean(known)) if known else None


def merge_rigs(rigs: list[Rig], source: str = "") -> Rig:
    """One rig for several (each scene's jittered one): intrinsics resized to the first
    one's size and averaged, heights, pitches and baselines averaged, and the spread of
    focal length, height and pitch in the ``*_range`` fields (ranges of the rigs included)."""
    if not rigs:
        raise RigError(f"{source or 'rigs'}: no rig to merge")
    h, w = rigs[0].height, rigs[0].width
    rigs = [r.resized(h, w) for r in rigs]

    def spread(value: str, range_: str) -> Range | None:
        vals: list[float | None] = []
        for r in rigs:
            rr = getattr(r, range_)
            vals.extend(rr if rr is not None else (getattr(r, value),))
        return _span(vals)

    return Rig(
        fx=float(np.mean([r.fx for r in rigs])),
        fy=float(np.mean([r.fy for r in rigs])),
        cx=float(np.mean([r.cx for r in rigs])),
        cy=float(np.mean([r.cy for r in rigs])),
        width=w,
        height=h,
        camera_height=_mean([r.camera_height for r in rigs]),
        pitch_deg=_mean([r.pitch_deg for r in rigs]),
        fovy_deg=_mean([r.fovy_deg for r in rigs]),
        baseline=_mean([r.baseline for r in rigs]),
        camera_height_range=spread("camera_height", "camera_height_range"),
        pitch_range_deg=spread("pitch_deg", "pitch_range_deg"),
        focal_range=spread("fy", "focal_range"),
        source=source or rigs[0].source,
    )
