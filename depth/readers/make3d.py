"""Make3D test set (Saxena et al. 2009): 134 images with laser depth grids.

On-disk layout, as distributed (``Test134.tar.gz`` and ``Test134Depth.tar.gz``)::

    <root>/Test134/img-<name>.jpg                       2272 x 1704 (H x W) colour image
    <root>/Gridlaserdata/depth_sph_corr-<name>.mat      Position3DGrid: 55 x 305 x 4 doubles

Channel 3 (0-based) of ``Position3DGrid`` is the depth [m]. The ``.mat`` files are MATLAB level 5
and are read by :mod:`depth.readers.matfile` (no SciPy). The cropping of paper Table II's
protocol lives in ``depth.protocols`` ("make3d").
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from depth.readers.common import RealSample
from depth.readers.matfile import read_mat
from simdepth.io import read_rgb

MAKE3D_DEPTH_CHANNEL: int = 3
MAKE3D_N_TEST: int = 134


def read_make3d_depth(path: str | Path) -> np.ndarray:
    """``(55, 305)`` float64 depth [m] from a ``depth_sph_corr-*.mat`` file."""
    grid = read_mat(path, ["Position3DGrid"])["Position3DGrid"]
    if not isinstance(grid, np.ndarray) or grid.ndim != 3 or grid.shape[2] <= MAKE3D_DEPTH_CHANNEL:
        raise ValueError(f"{path}: Position3DGrid should be (rows, cols, 4)")
    return grid[:, :, MAKE3D_DEPTH_CHANNEL].astype(np.float64)


def make3d_names(root: str | Path, split_file: str | Path | None = None) -> list[str]:
    """Image names: lines of ``split_file`` (``<name>`` or ``img-<name>.jpg``), or every
    ``Test134/img-*.jpg`` in sorted order."""
    if split_file is not None:
        names = []
        for line in Path(split_file).read_text().splitlines():
            line = line.strip()
            if not line:
                continue
            if line.startswith("img-"):
                line = line[len("img-") :]
            names.append(line.removesuffix(".jpg"))
        return names
    return sorted(
        p.name[len("img-") : -len(".jpg")] for p in (Path(root) / "Test134").glob("img-*.jpg")
    )


def iter_make3d(
    root: str | Path, split_file: str | Path | None = None, with_rgb: bool = True
) -> Iterator[RealSample]:
    """Make3D test samples: full image and full ``(55, 305)`` depth grid."""
    root = Path(root)
    for name in make3d_names(root, split_file):
        depth = read_make3d_depth(root / "Gridlaserdata" / f"depth_sph_corr-{name}.mat")
        rgb = read_rgb(root / "Test134" / f"img-{name}.jpg") if with_rgb else None
        yield RealSample(name, rgb, depth)
