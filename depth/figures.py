"""Figures of ``simdepth eval-depth``, drawn with OpenCV only (no plotting library).

* :func:`example_grid`: one row per image, RGB | true depth | predicted depth | error map;
* :func:`line_plot`: a curve with axes, ticks, grid and labels (abs_rel against distance).

Every function returns an RGB uint8 image ``(H, W, 3)``; :func:`write_png` saves one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from depth.colormap import colorize_depth

# Layout of the example grid [px]; the tests compute the expected image size from these.
GRID_HEADER = 22
"""Strip above the panels with the column titles."""
GRID_FOOTER = 22
"""Strip below the panels with the colour bars."""
GRID_GAP = 2
"""White space between panels."""
GRID_MAX_PANEL_WIDTH = 480
"""Wider scored regions (KITTI's 1242 px) are shown downscaled to this width."""
GRID_MIN_PANEL_WIDTH = 192
"""Narrower ones (tiny test datasets) are enlarged by a whole factor to at least this width."""
SPARSE_FRACTION = 0.3
"""Ground truth with fewer valid pixels than this (velodyne, Make3D) is spread for display."""
SPARSE_SPREAD_PX = 2
"""Radius by which sparse ground truth and its errors are spread for display."""

ERROR_COLORMAP = cv2.COLORMAP_VIRIDIS
"""Error maps: 0 dark blue-violet, ``error_max`` and above yellow."""
NO_DATA = (110, 110, 110)
"""Colour of pixels without ground truth (grey: magma's far end is black)."""
DEPTH_COLORMAP = cv2.COLORMAP_MAGMA
"""Depth panels: :func:`depth.colormap.colorize_depth` (inverse depth, near bright)."""

_FONT = cv2.FONT_HERSHEY_SIMPLEX
_WHITE = (255, 255, 255)
_BLACK = (0, 0, 0)
_GREY = (150, 150, 150)
_LIGHT = (225, 225, 225)
_CURVE = (31, 119, 180)


@dataclass
class Example:
    """One image as scored: the maps at the size of the scored true depth ``(h, w)``."""

    name: str
    rgb: np.ndarray
    """``(H, W, 3)`` uint8 RGB of the scored region, cut from the network input at its own
    resolution (Make3D's depth grid is coarser and of another aspect ratio than its image)."""
    gt: np.ndarray
    """``(h, w)`` true depth [m]."""
    pred: np.ndarray
    """``(h, w)`` predicted depth [m] after the protocol's scaling and clamping."""
    valid: np.ndarray
    """``(h, w)`` bool: pixels that were scored."""


# --------------------------------------------------------------------------------------------
# Small drawing helpers


def write_png(path: str | Path, rgb: np.ndarray) -> Path:
    """Save an RGB uint8 image as PNG; returns the path."""
    from simdepth.io import atomic_write_png

    p = Path(path)
    atomic_write_png(p, rgb, 3)
    return p


def _text(
    img: np.ndarray,
    text: str,
    org: tuple[int, int],
    scale: float,
    color: tuple[int, int, int] = _BLACK,
    outline: bool = False,
) -> None:
    """Text with its baseline at ``org``; ``outline`` draws a black border for text on images."""
    if outline:
        cv2.putText(img, text, org, _FONT, scale, _BLACK, 2 if scale < 0.45 else 3, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, scale, color, 1, cv2.LINE_AA)


def _text_width(text: str, scale: float) -> int:
    return cv2.getTextSize(text, _FONT, scale, 1)[0][0]


def _fit_scale(text: str, width: int, scale: float) -> float:
    """``scale`` reduced until ``text`` fits in ``width`` px (not below 0.3)."""
    while scale > 0.3 and _text_width(text, scale) > width:
        scale -= 0.05
    return scale


def _fit_text(text: str, width: int, scale: float) -> tuple[str, float]:
    """``text`` and a scale at which it fits in ``width`` px; long text keeps its end (where
    image names differ), the start replaced by ``..``."""
    scale = _fit_scale(text, width, scale)
    while len(text) > 3 and _text_width(text, scale) > width:
        text = ".." + text[3:]
    return text, scale


def error_image(
    error: np.ndarray, valid: np.ndarray, error_max: float, colormap: int = ERROR_COLORMAP
) -> np.ndarray:
    """RGB picture of a per-pixel error ``(h, w)`` on a fixed scale ``[0, error_max]``;
    pixels outside ``valid`` are :data:`NO_DATA`."""
    t = np.clip(np.where(valid, error, 0.0) / error_max, 0.0, 1.0)
    levels = np.round(t * 255.0).astype(np.uint8)
    rgb = cv2.cvtColor(cv2.applyColorMap(levels, colormap), cv2.COLOR_BGR2RGB)
    rgb[~valid] = NO_DATA
    return rgb


def _colour_bar(width: int, height: int, colormap: int, reverse: bool = False) -> np.ndarray:
    ramp = np.linspace(255, 0, width) if reverse else np.linspace(0, 255, width)
    levels = np.tile(np.round(ramp).astype(np.uint8), (height, 1))
    return cv2.cvtColor(cv2.applyColorMap(levels, colormap), cv2.COLOR_BGR2RGB)


def spread_sparse(
    values: np.ndarray, valid: np.ndarray, radius: int
) -> tuple[np.ndarray, np.ndarray]:
    """Grow sparse samples by ``radius`` px for display: each empty pixel near samples takes
    their largest value (for inverse depth: the nearest surface). Returns ``(values, valid)``."""
    size = 2 * radius + 1
    kernel = np.ones((size, size), np.uint8)
    v = np.where(valid, values, -np.inf).astype(np.float32)
    grown = cv2.dilate(v, kernel)
    mask = cv2.dilate(valid.astype(np.uint8), kernel) > 0
    return np.where(valid, values, grown), mask


# --------------------------------------------------------------------------------------------
# The example grid


def panel_size(rgb_hw: tuple[int, int]) -> tuple[int, int]:
    """``(height, width)`` of a panel: the RGB region's aspect ratio (Make3D's depth grid has
    another one), at most :data:`GRID_MAX_PANEL_WIDTH` wide; regions narrower than
    :data:`GRID_MIN_PANEL_WIDTH` are enlarged by a whole factor."""
    h, w = rgb_hw
    if w < GRID_MIN_PANEL_WIDTH:
        k = math.ceil(GRID_MIN_PANEL_WIDTH / w)
        return h * k, w * k
    width = min(w, GRID_MAX_PANEL_WIDTH)
    return max(1, round(h * width / w)), width


def _example_panels(
    ex: Example, size: tuple[int, int], error_max: float
) -> tuple[list[np.ndarray], str]:
    """The four panels of one example at ``size`` and the depth range shown."""
    gt, pred, valid = ex.gt, ex.pred, ex.valid
    error = np.zeros_like(gt)
    error[valid] = np.abs(gt[valid] - pred[valid]) / gt[valid]
    shown_gt, shown_valid = gt, valid
    if valid.mean() < SPARSE_FRACTION:
        inv, shown_valid = spread_sparse(
            np.where(valid, 1.0 / np.where(valid, gt, 1.0), 0.0), valid, SPARSE_SPREAD_PX
        )
        shown_gt = np.where(shown_valid, 1.0 / np.maximum(inv, 1e-9), 0.0)
        error, _ = spread_sparse(error, valid, SPARSE_SPREAD_PX)
    lo, hi = float(gt[valid].min()), float(gt[valid].max())
    ph, pw = size
    gt_rgb = colorize_depth(np.where(shown_valid, shown_gt, 0.0), vmin=lo, vmax=hi)
    gt_rgb[~shown_valid] = NO_DATA
    pred_rgb = colorize_depth(pred, vmin=lo, vmax=hi)
    err_rgb = error_image(error, shown_valid, error_max)
    panels = [cv2.resize(ex.rgb, (pw, ph), interpolation=cv2.INTER_AREA)]
    panels += [
        cv2.resize(p, (pw, ph), interpolation=cv2.INTER_NEAREST)
        for p in (gt_rgb, pred_rgb, err_rgb)
    ]
    return panels, f"{lo:.3g}-{hi:.3g} m"


def example_grid_size(n: int, panel_hw: tuple[int, int]) -> tuple[int, int]:
    """``(height, width)`` of :func:`example_grid` for ``n`` rows of ``panel_hw`` panels."""
    ph, pw = panel_hw
    return GRID_HEADER + n * ph + (n - 1) * GRID_GAP + GRID_FOOTER, 4 * pw + 3 * GRID_GAP


def example_grid(examples: Sequence[Example], error_max: float = 0.5) -> np.ndarray:
    """RGB | true depth | predicted depth | error map, one row per example.

    True and predicted depth of a row share one colour scale, the row's true depth range
    (printed on its true-depth panel); the error map is ``|gt - pred| / gt`` on the fixed scale
    ``[0, error_max]`` for every row. Pixels without ground truth are grey in both the true
    depth and the error panel. Sparse ground truth is spread by
    :data:`SPARSE_SPREAD_PX` px so that it can be seen. Panels keep the first example's size.
    """
    if not examples:
        raise ValueError("no example to draw")
    size = panel_size(examples[0].rgb.shape[:2])
    ph, pw = size
    height, width = example_grid_size(len(examples), size)
    canvas = np.full((height, width, 3), 255, np.uint8)
    scale = min(0.5, max(0.3, pw / 400.0))

    titles = ("RGB", "true depth", "predicted", f"abs rel 0-{error_max:g}")
    for col, title in enumerate(titles):
        s = _fit_scale(title, pw - 4, scale)
        x = col * (pw + GRID_GAP) + (pw - _text_width(title, s)) // 2
        _text(canvas, title, (max(x, 0), GRID_HEADER - 7), s)

    for row, ex in enumerate(examples):
        panels, depth_range = _example_panels(ex, size, error_max)
        y = GRID_HEADER + row * (ph + GRID_GAP)
        for col, panel in enumerate(panels):
            x = col * (pw + GRID_GAP)
            canvas[y : y + ph, x : x + pw] = panel
        name, s = _fit_text(ex.name, pw - 4, scale * 0.8)
        _text(canvas[y : y + ph, 0:pw], name, (2, ph - 4), s, _WHITE, outline=True)
        s = _fit_scale(depth_range, pw - 4, scale * 0.8)
        x = pw + GRID_GAP
        _text(canvas[y : y + ph, x : x + pw], depth_range, (2, ph - 4), s, _WHITE, outline=True)

    # Colour bars: depth under the two depth columns (near bright, far dark), error under its own.
    y0 = height - GRID_FOOTER + 4
    bar_h, margin = 8, 8
    depth_x0, depth_w = pw + GRID_GAP + margin, 2 * pw + GRID_GAP - 2 * margin
    canvas[y0 : y0 + bar_h, depth_x0 : depth_x0 + depth_w] = _colour_bar(
        depth_w, bar_h, DEPTH_COLORMAP, reverse=True
    )
    err_x0, err_w = 3 * (pw + GRID_GAP) + margin, pw - 2 * margin
    canvas[y0 : y0 + bar_h, err_x0 : err_x0 + err_w] = _colour_bar(err_w, bar_h, ERROR_COLORMAP)
    s = scale * 0.7
    ty = height - 2
    _text(canvas, "near", (depth_x0, ty), s)
    _text(canvas, "far", (depth_x0 + depth_w - _text_width("far", s), ty), s)
    _text(canvas, "0", (err_x0, ty), s)
    hi_label = f"{error_max:g}+"
    _text(canvas, hi_label, (err_x0 + err_w - _text_width(hi_label, s), ty), s)
    return canvas


# --------------------------------------------------------------------------------------------
# A line plot


def nice_ticks(lo: float, hi: float, target: int = 6) -> np.ndarray:
    """Round tick values (steps of 1, 2 or 5 times a power of ten) covering ``[lo, hi]``."""
    span = hi - lo
    if not span > 0:
        return np.array([lo])
    raw = span / target
    power = 10.0 ** math.floor(math.log10(raw))
    step = next(m * power for m in (1.0, 2.0, 5.0, 10.0) if m * power >= raw)
    first = math.ceil(lo / step - 1e-9) * step
    n = int(math.floor((hi - first) / step + 1e-9)) + 1
    return first + step * np.arange(n)


def _tick_label(v: float) -> str:
    return f"{v:.10g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.1e}"


def _axes(
    size: tuple[int, int], x_max: float, y_top: float, x_label: str, y_label: str, title: str
):
    """A white canvas with grid, ticks, axis labels and title for ``x`` in ``[0, x_max]`` and
    ``y`` in ``[0, y_top]``; returns the canvas and the data-to-pixel map."""
    height, width = size
    left, right, top, bottom = 70, 20, 36, 50
    canvas = np.full((height, width, 3), 255, np.uint8)

    def px(xv: float, yv: float) -> tuple[int, int]:
        u = left + (xv / x_max) * (width - left - right)
        v = height - bottom - (yv / y_top) * (height - top - bottom)
        return round(u), round(v)

    x0, y0 = px(0.0, 0.0)
    x1, y1 = px(x_max, y_top)
    for t in nice_ticks(0.0, y_top):  # grid and y ticks
        _, v = px(0.0, float(t))
        cv2.line(canvas, (x0, v), (x1, v), _LIGHT, 1)
        cv2.line(canvas, (x0 - 4, v), (x0, v), _BLACK, 1)
        label = _tick_label(float(t))
        _text(canvas, label, (x0 - 8 - _text_width(label, 0.4), v + 4), 0.4)
    for t in nice_ticks(0.0, x_max):
        u, _ = px(float(t), 0.0)
        cv2.line(canvas, (u, y1), (u, y0), _LIGHT, 1)
        cv2.line(canvas, (u, y0), (u, y0 + 4), _BLACK, 1)
        label = _tick_label(float(t))
        _text(canvas, label, (u - _text_width(label, 0.4) // 2, y0 + 18), 0.4)
    cv2.line(canvas, (x0, y0), (x1, y0), _BLACK, 1)
    cv2.line(canvas, (x0, y0), (x0, y1), _BLACK, 1)
    _text(canvas, x_label, ((x0 + x1 - _text_width(x_label, 0.5)) // 2, height - 12), 0.5)
    # The y label, written horizontally on its own strip and turned a quarter.
    strip = np.full((22, _text_width(y_label, 0.5) + 8, 3), 255, np.uint8)
    _text(strip, y_label, (4, 16), 0.5)
    strip = cv2.rotate(strip, cv2.ROTATE_90_COUNTERCLOCKWISE)
    sh, sw = strip.shape[:2]
    yc = max(0, min(height - sh, (y0 + y1) // 2 - sh // 2))
    canvas[yc : yc + sh, 4 : 4 + sw] = np.minimum(canvas[yc : yc + sh, 4 : 4 + sw], strip)
    s = _fit_scale(title, width - 20, 0.55)
    _text(canvas, title, ((width - _text_width(title, s)) // 2, 22), s)
    return canvas, px


def line_plot(
    x: Sequence[float],
    y: Sequence[float | None],
    *,
    x_max: float,
    x_label: str,
    y_label: str,
    title: str,
    hline: tuple[float, str] | None = None,
    size: tuple[int, int] = (400, 640),
) -> np.ndarray:
    """A curve through ``(x, y)`` with markers, on axes from 0 to ``x_max`` and from 0 to a
    round value above the largest ``y``. ``None`` values leave a gap. ``hline`` draws a
    labelled dashed reference line at a ``y`` value. Returns RGB ``size = (H, W)``."""
    ys = [v for v in y if v is not None and math.isfinite(v)]
    if hline is not None:
        ys.append(hline[0])
    y_top_raw = max(ys) * 1.1 if ys and max(ys) > 0 else 1.0
    y_ticks = nice_ticks(0.0, y_top_raw)
    step = y_ticks[1] - y_ticks[0] if len(y_ticks) > 1 else y_top_raw
    y_top = y_ticks[-1] if y_ticks[-1] >= y_top_raw else y_ticks[-1] + step
    canvas, px = _axes(size, x_max, y_top, x_label, y_label, title)
    x0, _ = px(0.0, 0.0)
    x1, _ = px(x_max, y_top)

    if hline is not None:
        value, label = hline
        _, v = px(0.0, value)
        for u in range(x0, x1, 12):
            cv2.line(canvas, (u, v), (min(u + 6, x1), v), _GREY, 1)
        _text(canvas, label, (x1 - _text_width(label, 0.4) - 4, v - 5), 0.4, _GREY)

    segment: list[tuple[int, int]] = []
    points = [(xv, yv) for xv, yv in zip(x, y, strict=True)]
    for xv, yv in [*points, (None, None)]:
        if yv is None or xv is None or not math.isfinite(yv):
            if len(segment) > 1:
                cv2.polylines(canvas, [np.array(segment, np.int32)], False, _CURVE, 2, cv2.LINE_AA)
            segment = []
            continue
        p = px(float(xv), float(yv))
        segment.append(p)
        cv2.circle(canvas, p, 3, _CURVE, -1, cv2.LINE_AA)
    return canvas


SERIES_COLOURS = (
    (31, 119, 180), (214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14),
    (140, 86, 75), (23, 190, 207),
)  # fmt: skip
"""RGB colours of the series of a :func:`scatter_plot`, in order."""


def scatter_plot(
    series: Sequence[tuple[str, Sequence[tuple[float, float, str]]]],
    *,
    x_max: float,
    y_max: float,
    x_label: str,
    y_label: str,
    title: str,
    size: tuple[int, int] = (440, 720),
    joined: bool = False,
) -> np.ndarray:
    """Labelled points: ``series`` is ``[(name, [(x, y, label), ...]), ...]``, one colour and
    a legend entry per series, each point marked and its label written beside it (points
    beyond ``x_max`` are drawn at the right edge with an arrow); ``joined``: each series'
    points joined by a line in their order (curves). Returns RGB ``size``."""
    canvas, px = _axes(size, x_max, y_max, x_label, y_label, title)
    for k, (name, points) in enumerate(series):
        colour = SERIES_COLOURS[k % len(SERIES_COLOURS)]
        if joined:
            line = [px(min(float(xv), x_max), float(yv)) for xv, yv, _ in points
                    if math.isfinite(xv) and math.isfinite(yv)]  # fmt: skip
            if len(line) > 1:
                cv2.polylines(canvas, [np.array(line, np.int32)], False, colour, 2, cv2.LINE_AA)
        for xv, yv, label in points:
            if not (math.isfinite(xv) and math.isfinite(yv)):
                continue
            u, v = px(min(float(xv), x_max), float(yv))
            cv2.circle(canvas, (u, v), 3 if joined else 5, colour, -1, cv2.LINE_AA)
            if xv > x_max:
                cv2.arrowedLine(canvas, (u - 14, v), (u - 2, v), colour, 1, cv2.LINE_AA)
            if label:
                w = _text_width(label, 0.35)
                at = (u + 7, v - 6) if u + 7 + w < size[1] - 4 else (u - 7 - w, v - 6)
                _text(canvas, label, at, 0.35, colour)
        lx, ly = px(0.0, y_max)
        _text(canvas, f"o {name}", (lx + 10, ly + 18 + 16 * k), 0.45, colour)
    return canvas
