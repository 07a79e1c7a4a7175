"""How far a camera's rig is from a model's: the tolerances, :func:`compare_rigs`, the two rigs
side by side, and the :class:`RigMismatchWarning` that names the differences and the fix."""

from __future__ import annotations

import warnings
from dataclasses import dataclass

from depth.rig.camera_rig import Range, Rig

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
    # Where the camera sits: height and pitch, each against the spread the model saw.
    for field, spread, tolerance, words, unit, digits, shown_tolerance in (
        ("camera_height", "camera_height_range", HEIGHT_TOLERANCE_M, "camera height", "m", 2,
         f"{HEIGHT_TOLERANCE_M * 100:.0f} cm"),
        ("pitch_deg", "pitch_range_deg", PITCH_TOLERANCE_DEG, "pitch", "deg", 1,
         f"{PITCH_TOLERANCE_DEG:g} deg"),
    ):  # fmt: skip
        mv, cv = getattr(model, field), getattr(camera, field)
        if mv is None or cv is None:
            continue
        lo, hi = _band(mv, getattr(model, spread))
        clo, chi = _band(cv, getattr(camera, spread))
        if clo < lo - tolerance or chi > hi + tolerance:
            diffs.append(
                f"{words} {_shown(cv, getattr(camera, spread), digits)} {unit} against the "
                f"model's {_shown(mv, (lo, hi), digits)} {unit} (tolerance {shown_tolerance})"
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
