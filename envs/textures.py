"""Procedural textures: every surface in a scene carries one, since photometric
self-supervision learns nothing from flat colours.

Each generator is a pure function of a NumPy ``Generator`` and returns uint8 RGB ``(S, S, 3)``.
"""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np

Rng = np.random.Generator


def value_noise(
    rng: Rng, size: int, octaves: int = 5, base: int = 4, persistence: float = 0.55
) -> np.ndarray:
    """Tileable fractal value noise in [0, 1], ``(size, size)`` float32."""
    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = base * 2**o
        if cells > size:
            break
        grid = rng.random((cells, cells)).astype(np.float32)
        # Wrap so the layer tiles, then upsample smoothly.
        grid = np.pad(grid, ((0, 1), (0, 1)), mode="wrap")
        up = cv2.resize(
            grid, (size + size // cells, size + size // cells), interpolation=cv2.INTER_CUBIC
        )
        out += amp * up[:size, :size]
        total += amp
        amp *= persistence
    out /= total
    lo, hi = np.percentile(out, [1, 99])
    return np.clip((out - lo) / max(hi - lo, 1e-6), 0.0, 1.0)


def _tint(gray: np.ndarray, color: np.ndarray, contrast: float) -> np.ndarray:
    """Colour a [0, 1] pattern: ``color * (1 - contrast/2 + contrast * gray)``, as uint8."""
    shade = 1.0 - contrast / 2 + contrast * gray[..., None]
    return np.clip(color[None, None, :] * shade * 255.0, 0, 255).astype(np.uint8)


def _color(rng: Rng, base: tuple[float, float, float], jitter: float) -> np.ndarray:
    return np.clip(np.asarray(base) * (1.0 + jitter * rng.uniform(-1, 1, 3)), 0.02, 1.0)


def noise(rng: Rng, size: int = 256, color=(0.6, 0.6, 0.6), jitter: float = 0.2) -> np.ndarray:
    """Mottled plaster or paint."""
    return _tint(value_noise(rng, size), _color(rng, color, jitter), 0.6)


def plaster(rng: Rng, size: int = 256, color=(0.6, 0.6, 0.6), jitter: float = 0.2) -> np.ndarray:
    """Painted plaster indoors: mottling plus a fine trowel grain, so that a wall a metre or two
    away still has detail at a 320x96 camera's pixel (about 1.5 cm there)."""
    coarse = value_noise(rng, size, octaves=5, base=4)
    fine = value_noise(rng, size, octaves=3, base=max(2, min(32, size // 8)), persistence=0.7)
    grain = cv2.GaussianBlur(rng.random((size, size)).astype(np.float32), (3, 3), 0.8)
    g = 0.45 * coarse + 0.35 * fine + 0.2 * grain
    return _tint(g, _color(rng, color, jitter), 1.1)


def asphalt(
    rng: Rng, size: int = 256, color=(0.33, 0.33, 0.35), jitter: float = 0.15
) -> np.ndarray:
    """Dark road surface: coarse mottling plus fine grain."""
    coarse = value_noise(rng, size, octaves=4, base=4)
    grain = rng.random((size, size)).astype(np.float32)
    g = 0.6 * coarse + 0.4 * cv2.GaussianBlur(grain, (3, 3), 0.7)
    return _tint(g, _color(rng, color, jitter), 0.9)


def bricks(rng: Rng, size: int = 256, color=(0.62, 0.30, 0.22), jitter: float = 0.25) -> np.ndarray:
    """Running-bond brick wall with mortar lines and per-brick shade."""
    rows = int(rng.integers(6, 10))
    cols = max(2, rows // 2)
    bh, bw = size / rows, size / cols
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    r = np.floor(y / bh)
    xs = x + (r % 2) * bw / 2
    c = np.floor(xs / bw) % cols
    shade = rng.uniform(0.55, 1.0, (rows, cols)).astype(np.float32)[
        r.astype(int) % rows, c.astype(int)
    ]
    mortar = ((y % bh) < 0.09 * bh) | ((xs % bw) < 0.06 * bw)
    g = np.where(mortar, 0.95, 0.3 * shade + 0.5 * value_noise(rng, size, octaves=4, base=8))
    img = _tint(g.astype(np.float32), _color(rng, color, jitter), 0.9)
    img[mortar] = np.uint8(200)
    return img


def wood(rng: Rng, size: int = 256, color=(0.55, 0.38, 0.22), jitter: float = 0.2) -> np.ndarray:
    """Wood grain: warped rings along one axis."""
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    warp = value_noise(rng, size, octaves=3, base=2)
    freq = rng.uniform(12, 24)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (freq * y + 3.0 * warp + 0.3 * np.sin(2 * np.pi * x)))
    g = 0.7 * rings**2 + 0.3 * value_noise(rng, size, octaves=5, base=8)
    return _tint(g.astype(np.float32), _color(rng, color, jitter), 0.8)


def tiles(rng: Rng, size: int = 256, color=(0.8, 0.8, 0.78), jitter: float = 0.2) -> np.ndarray:
    """Square floor or wall tiles with grout and per-tile variation."""
    n = int(rng.choice([4, 5, 6, 8]))
    t = size / n
    y, x = np.mgrid[0:size, 0:size].astype(np.float32)
    i, j = (y // t).astype(int) % n, (x // t).astype(int) % n
    shade = rng.uniform(0.7, 1.0, (n, n)).astype(np.float32)[i, j]
    grout = ((y % t) < 0.06 * t) | ((x % t) < 0.06 * t)
    g = np.where(grout, 0.25, 0.55 * shade + 0.45 * value_noise(rng, size, octaves=4, base=8))
    return _tint(g.astype(np.float32), _color(rng, color, jitter), 0.8)


def foliage(
    rng: Rng, size: int = 256, color=(0.25, 0.45, 0.18), jitter: float = 0.25
) -> np.ndarray:
    """Leafy canopy: high-contrast blotches."""
    g = value_noise(rng, size, octaves=6, base=8, persistence=0.7) ** 1.5
    return _tint(g, _color(rng, color, jitter), 1.2)


def car_paint(rng: Rng, size: int = 128, jitter: float = 0.0) -> np.ndarray:
    """Car body: a random saturated colour with soft streaks (windows are separate geoms)."""
    color = rng.uniform(0.1, 0.9, 3)
    g = 0.7 + 0.3 * value_noise(rng, size, octaves=3, base=2)
    return _tint(g, color, 0.5)


GENERATORS: dict[str, Callable[..., np.ndarray]] = {
    "noise": noise,
    "plaster": plaster,
    "asphalt": asphalt,
    "bricks": bricks,
    "wood": wood,
    "tiles": tiles,
    "foliage": foliage,
    "car_paint": car_paint,
}


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an RGB uint8 image."""
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
