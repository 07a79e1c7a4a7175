"""The camera rig a depth model learnt on, and how far another camera is from it.

A metric monocular depth model is metric only for the camera it learnt on: it reads depth
from how large things look (the focal length) and where the ground meets them (the camera's
height and pitch). The shipped ``street`` model scores AbsRel 0.09 on frames of the robot's
rig and 0.75 on frames of the KITTI-like dataset rig. So a model records its rig
(:class:`Rig`: intrinsics at its input size, image size, camera height and pitch, vertical
field of view, stereo baseline), and :func:`compare_rigs` / :func:`check_rig` say where a
camera departs from it:

>>> model = Rig.from_fovy(40.0, 96, 320, camera_height=1.2, pitch_deg=15.0)
>>> camera = Rig.from_fovy(29.0, 96, 320, camera_height=1.65, pitch_deg=0.0)
>>> len(check_rig(model, camera))       # focal length, height, pitch
3

Tolerances (:data:`FOCAL_TOLERANCE`, :data:`HEIGHT_TOLERANCE_M`, :data:`PITCH_TOLERANCE_DEG`)
are added to the spread the model saw in training (``*_range``: each generated scene draws
its rig with some jitter), so a camera the model learnt on never counts as different. The
stereo baseline does not matter to monocular inference and is reported as information only.

Where the focal length is the only difference, the depth is off by ``f_camera / f_model``
(an object looks ``f_camera / f_model`` times larger, so the model puts it that much closer):
:attr:`RigComparison.focal_scale` is that factor, and the predicted-depth wrappers multiply it
in with ``rescale_focal=True``. Measured with the shipped ``street`` model in three street
navigation worlds (9 frames each), camera height and pitch kept, only ``fovy`` changed:
AbsRel 0.243 -> 0.093 at fovy 30 deg (factor 1.36) and 0.280 -> 0.094 at 50 deg (0.78),
against 0.080 on its own 40 deg; ``tests/depth/test_rig.py`` checks it on one world.
"""

from __future__ import annotations

import functools
import json
import math
import os
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from depth.geometry import intrinsics_from_fovy, resize_intrinsics

FOCAL_TOLERANCE = 0.02
"""Largest relative focal-length difference (fx and fy, at the model's input size) taken as
the same rig."""
HEIGHT_TOLERANCE_M = 0.05
"""Largest camera-height difference taken as the same rig, metres."""
PITCH_TOLERANCE_DEG = 2.0
"""Largest pitch difference taken as the same rig, degrees."""
PRINCIPAL_TOLERANCE = 0.02
"""Largest principal-point offset taken as the same rig, as a fraction of the image side."""
BASELINE_TOLERANCE_M = 0.01
"""A baseline difference above this is mentioned (information only), metres."""

FIX = (
    "use a model trained on this camera's rig: record or generate frames with it "
    "(`simdepth record` in the navigation environment, or `simdepth generate --camera robot` "
    "for the robot's rig) and train one with `simdepth train-depth --data DIR`"
)
"""What the mismatch warning tells the user to do."""


class RigMismatchWarning(UserWarning):
    """A depth model is given frames of a camera rig other than the one it learnt on."""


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


# ------------------------------------------------------------------------------------------
# Where rigs come from


def dataset_rig(root: str | os.PathLike[str], split: str | None = None) -> Rig:
    """The rig of a generated (or recorded) dataset: every sequence's ``calib.json``, or
    only those of ``split`` (``splits/<split>_files.txt``) when given and present, merged
    (:func:`merge_rigs`). Raises :class:`RigError` when there is none."""
    root = Path(root)
    seq_root = root / "sequences"
    if not root.exists():
        raise RigError(f"{root}: no such folder")
    if not seq_root.is_dir():
        raise RigError(f"{root} has no sequences/ folder (not a simdepth dataset)")
    names = sorted(p.name for p in seq_root.iterdir() if (p / "calib.json").is_file())
    if split:
        split_path = root / "splits" / f"{split}_files.txt"
        if split_path.is_file():
            wanted = {line.split()[0] for line in split_path.read_text().splitlines() if line}
            names = [n for n in names if n in wanted] or names
    if not names:
        raise RigError(f"{root}: no sequences/<seq>/calib.json to read the rig from")
    calibs = []
    for n in names:
        path = seq_root / n / "calib.json"
        try:
            calibs.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as err:
            raise RigError(f"{path} is not readable JSON ({err})") from None
    return Rig.from_calibs(calibs, source=str(root))


@functools.lru_cache(maxsize=8)
def _cached_dataset_rig(root: str, split: str | None, mtime: float) -> Rig:
    return dataset_rig(root, split)


def training_rig(config: Mapping[str, Any], height: int, width: int) -> tuple[Rig | None, str]:
    """The rig of a training run's data, from its config (``TrainConfig`` as plain data:
    ``dataset``, ``data``, ``train_split``), with intrinsics at the network's ``height`` x
    ``width``. Returns ``(rig, "")``, or ``(None, why it is unknown)``."""
    data = config.get("data")
    if not data:
        return None, "the checkpoint's training config names no --data"
    if config.get("dataset", "sim") != "sim":
        return None, (
            f"the training data {data} is a {config.get('dataset')} dataset; only generated "
            "(sim) datasets record their rig in calib.json"
        )
    split = config.get("train_split") or None
    try:
        seq = Path(data) / "sequences"
        rig = _cached_dataset_rig(str(data), split, seq.stat().st_mtime if seq.exists() else 0)
    except (RigError, OSError) as err:
        return None, f"the training data's calib.json cannot be read: {err}"
    return rig.resized(int(height), int(width)), ""


# ------------------------------------------------------------------------------------------
# Comparison


@dataclass(frozen=True)
class RigComparison:
    """How a camera's rig departs from a model's."""

    differences: list[str]
    """what differs beyond the tolerances, one sentence each (empty: the model's rig)"""
    notes: list[str]
    """information that does not make the depth wrong (the stereo baseline)"""
    focal_scale: float | None = None
    """``f_camera / f_model`` when the focal length is the only difference (and fx, fy agree
    on it): multiplying the predicted depth by it corrects the depth"""

    @property
    def same(self) -> bool:
        """Whether the camera is the model's rig within the tolerances."""
        return not self.differences


def _band(nominal: float, spread: Range | None) -> Range:
    return spread if spread is not None else (nominal, nominal)


def compare_rigs(model: Rig, camera: Rig) -> RigComparison:
    """Where ``camera`` departs from ``model`` (the camera's intrinsics resized to the model's
    input size first, as the estimator resizes its images): focal length beyond
    ``FOCAL_TOLERANCE``, principal point beyond ``PRINCIPAL_TOLERANCE`` of the side, camera
    height beyond ``HEIGHT_TOLERANCE_M`` and pitch beyond ``PITCH_TOLERANCE_DEG`` of what the
    model saw; the baseline as a note. Values either side does not know are not compared."""
    cam = camera.resized(model.height, model.width)
    diffs: list[str] = []
    notes: list[str] = []
    size = f"at the model's {model.width}x{model.height}"

    # Focal length, relative, fx and fy (fx follows fy's spread).
    m_lo, m_hi = _band(model.fy, model.focal_range)
    c_lo, c_hi = _band(cam.fy, cam.focal_range)
    focal_off = []
    for axis, mf, cf in (("fx", model.fx, cam.fx), ("fy", model.fy, cam.fy)):
        lo, hi = m_lo * mf / model.fy, m_hi * mf / model.fy
        clo, chi = c_lo * cf / cam.fy, c_hi * cf / cam.fy
        if clo < lo * (1 - FOCAL_TOLERANCE) or chi > hi * (1 + FOCAL_TOLERANCE):
            focal_off.append(f"{axis} {cf:.1f} px against the model's {_shown(mf, (lo, hi), 1)} px")
            focal_off[-1] += f" ({cf / mf - 1:+.0%})"
    if focal_off:
        diffs.append(
            f"focal length {' and '.join(focal_off)} {size} (tolerance {FOCAL_TOLERANCE:.0%})"
        )
    for axis, mp, cp, side in (
        ("cx", model.cx, cam.cx, model.width),
        ("cy", model.cy, cam.cy, model.height),
    ):
        if abs(cp - mp) > PRINCIPAL_TOLERANCE * side:
            diffs.append(
                f"principal point {axis} {cp:.1f} px against the model's {mp:.1f} px {size} "
                f"(tolerance {PRINCIPAL_TOLERANCE:.0%} of the side)"
            )
    if model.camera_height is not None and camera.camera_height is not None:
        lo, hi = _band(model.camera_height, model.camera_height_range)
        clo, chi = _band(camera.camera_height, camera.camera_height_range)
        if clo < lo - HEIGHT_TOLERANCE_M or chi > hi + HEIGHT_TOLERANCE_M:
            diffs.append(
                f"camera height {_shown(camera.camera_height, camera.camera_height_range, 2)} m "
                f"against the model's {_shown(model.camera_height, (lo, hi), 2)} m "
                f"(tolerance {HEIGHT_TOLERANCE_M * 100:.0f} cm)"
            )
    if model.pitch_deg is not None and camera.pitch_deg is not None:
        lo, hi = _band(model.pitch_deg, model.pitch_range_deg)
        clo, chi = _band(camera.pitch_deg, camera.pitch_range_deg)
        if clo < lo - PITCH_TOLERANCE_DEG or chi > hi + PITCH_TOLERANCE_DEG:
            diffs.append(
                f"pitch {_shown(camera.pitch_deg, camera.pitch_range_deg, 1)} deg against the "
                f"model's {_shown(model.pitch_deg, (lo, hi), 1)} deg "
                f"(tolerance {PITCH_TOLERANCE_DEG:g} deg)"
            )
    only_focal = bool(focal_off) and len(diffs) == 1
    if model.baseline is not None and camera.baseline is not None:
        if abs(model.baseline - camera.baseline) > BASELINE_TOLERANCE_M:
            notes.append(
                f"stereo baseline {camera.baseline:.2f} m against the model's "
                f"{model.baseline:.2f} m (information only: monocular inference does not use it)"
            )
    scale = None
    if only_focal:
        sx, sy = cam.fx / model.fx, cam.fy / model.fy
        if abs(sx / sy - 1) <= FOCAL_TOLERANCE:
            scale = float(sy)
            notes.append(
                f"the focal length is the only difference: focal-length rescaling applies, "
                f"depth times f_camera / f_model = {scale:.3f}"
            )
    return RigComparison(diffs, notes, scale)


def check_rig(model_rig: Rig, camera_rig: Rig) -> list[str]:
    """The differences of ``camera_rig`` from ``model_rig`` beyond the tolerances, one
    sentence each; empty when the camera is the model's rig (:func:`compare_rigs`)."""
    return compare_rigs(model_rig, camera_rig).differences


def _shown(value: float, spread: Range | None, digits: int) -> str:
    if spread is None or abs(spread[1] - spread[0]) < 10 ** (-digits):
        return f"{value:.{digits}f}"
    return f"{value:.{digits}f} ({spread[0]:.{digits}f} to {spread[1]:.{digits}f})"


def _rows(rig: Rig) -> list[str]:
    def opt(v: float | None, spread: Range | None, digits: int) -> str:
        return "?" if v is None else _shown(v, spread, digits)

    return [
        f"{rig.width}x{rig.height}",
        f"{rig.fx:.1f}, {rig.fy:.1f}",
        f"{rig.cx:.1f}, {rig.cy:.1f}",
        opt(rig.fovy_deg, None, 1),
        opt(rig.camera_height, rig.camera_height_range, 2),
        opt(rig.pitch_deg, rig.pitch_range_deg, 1),
        opt(rig.baseline, None, 2),
    ]


def side_by_side(model: Rig, camera: Rig, camera_name: str = "camera") -> str:
    """The two rigs as a small table (the camera's intrinsics also at the model's size)."""
    labels = [
        "image (px)", "fx, fy (px)", "cx, cy (px)", "fovy (deg)", "height (m)",
        "pitch (deg)", "baseline (m)",
    ]  # fmt: skip
    cam = _rows(camera)
    if (camera.height, camera.width) != (model.height, model.width):
        resized = camera.resized(model.height, model.width)
        cam[1] += f" ({resized.fx:.1f}, {resized.fy:.1f} at {model.width}x{model.height})"
        cam[2] += f" ({resized.cx:.1f}, {resized.cy:.1f})"
    columns = [labels, _rows(model), cam]
    heads = ["", "model", camera_name]
    widths = [max(len(s) for s in [h, *c]) for h, c in zip(heads, columns, strict=True)]
    lines = ["  " + "  ".join(h.ljust(w) for h, w in zip(heads, widths, strict=True)).rstrip()]
    for i in range(len(labels)):
        cells = [c[i].ljust(w) for c, w in zip(columns, widths, strict=True)]
        lines.append("  " + "  ".join(cells).rstrip())
    return "\n".join(lines)


def mismatch_message(
    model: Rig,
    camera: Rig,
    comparison: RigComparison | None = None,
    model_name: str = "the depth model",
    camera_name: str = "camera",
) -> str:
    """The warning text: what differs, both rigs side by side, and the fix."""
    comparison = comparison or compare_rigs(model, camera)
    lines = [
        f"{model_name} learnt on another camera rig than this {camera_name}'s, so its depth "
        "will be off (a metric model is metric only for the rig it learnt on):",
        *(f"- {d}" for d in comparison.differences),
        *(f"- note: {n}" for n in comparison.notes),
        side_by_side(model, camera, camera_name),
        f"  model rig from: {model.source or 'its checkpoint'}",
        f"  {camera_name} rig from: {camera.source or 'the caller'}",
        f"Fix: {FIX}.",
    ]
    return "\n".join(lines)


def warn_if_mismatch(
    model: Rig | None,
    camera: Rig | None,
    model_name: str = "the depth model",
    camera_name: str = "camera",
    stacklevel: int = 2,
) -> RigComparison | None:
    """Compare the rigs and ``warnings.warn`` a :class:`RigMismatchWarning` (a
    ``UserWarning``) with :func:`mismatch_message` when they differ. Returns the comparison,
    or None when either rig is unknown (nothing to compare)."""
    if model is None or camera is None:
        return None
    comparison = compare_rigs(model, camera)
    if comparison.differences:
        warnings.warn(
            mismatch_message(model, camera, comparison, model_name, camera_name),
            RigMismatchWarning,
            stacklevel=stacklevel + 1,
        )
    return comparison


def checkpoint_rig(path: Path, extra: Mapping[str, Any]) -> Rig | None:
    """The rig a checkpoint file records (its ``rig`` entry), else the one the manifest
    beside it records for it (a shipped model, ``depth.pretrained``), else None."""
    raw = extra.get("rig")
    if isinstance(raw, Mapping):
        try:
            return Rig.from_dict(raw)
        except RigError:
            raw = None  # a malformed entry in the file: the manifest's, if any, stands instead
    from depth.registry import MANIFEST

    manifest = Path(path).parent / MANIFEST
    if not manifest.is_file():
        return None
    try:
        models = json.loads(manifest.read_text(encoding="utf-8")).get("models", {})
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    for entry in models.values():
        if isinstance(entry, Mapping) and entry.get("file") == Path(path).name:
            raw = entry.get("rig")
            if isinstance(raw, Mapping):
                try:
                    return Rig.from_dict(raw)
                except RigError:
                    return None
    return None


__all__ = [
    "FIX",
    "Rig",
    "RigComparison",
    "RigError",
    "RigMismatchWarning",
    "check_rig",
    "checkpoint_rig",
    "compare_rigs",
    "dataset_rig",
    "merge_rigs",
    "mismatch_message",
    "side_by_side",
    "training_rig",
    "warn_if_mismatch",
]
