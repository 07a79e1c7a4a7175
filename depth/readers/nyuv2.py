"""NYU Depth v2 test set (Silberman et al. 2012): the 654 labelled test images, 480 x 640.

Three layouts are read:

1. The official labelled file ``nyu_depth_v2_labeled.mat`` (MATLAB 7.3, i.e. HDF5: needs the
   optional ``h5py``) with ``splits.mat`` (level 5, read without SciPy) whose ``testNdxs`` are the
   654 1-based test indices. In the HDF5 file ``images`` is ``(1449, 3, 640, 480)`` uint8 and
   ``depths`` is ``(1449, 640, 480)`` float [m] (MATLAB's column-major arrays seen transposed).
2. A folder of per-image ``.h5`` files with ``rgb`` ``(3, 480, 640)`` and ``depth`` ``(480, 640)``
   [m], the layout BDEdepth's evaluation reads (``nyudepthv2/val/official/*.h5``; needs h5py).
3. Without h5py: a folder with ``rgb/<name>.png|jpg`` and ``depth/<name>.png`` (uint16, depth in
   millimetres, 0 = no depth), e.g. exported once from layout 1 on a machine with h5py.

The crop of the Eigen protocol lives in ``depth.protocols`` ("nyuv2").
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from depth.readers.common import RealSample, read_png16
from depth.readers.matfile import read_mat
from simdepth.io import read_rgb

NYU_N_TEST: int = 654
NYU_DEPTH_PNG_SCALE: float = 1000.0
"""Depth PNGs of layout 3 store millimetres."""

NYU_K: np.ndarray = np.array(
    [
        [5.1885790117450188e02, 0.0, 3.2558244941119034e02],
        [0.0, 5.1946961112127485e02, 2.5373616633400465e02],
        [0.0, 0.0, 1.0],
    ]
)
"""Intrinsics of the Kinect colour camera of the 480 x 640 images [px] (NYU toolbox)."""


def _require_h5py() -> Any:
    try:
        import h5py  # optional extra: the official .mat is HDF5
    except ImportError as err:
        raise ImportError(
            "reading NYUv2's HDF5 files needs the optional h5py (pip install h5py), or convert "
            "them to the PNG layout (rgb/, depth/ in mm) described in docs/evaluation.md"
        ) from err
    return h5py


def nyu_test_indices(splits_mat: str | Path) -> np.ndarray:
    """0-based indices of the test images, from ``testNdxs`` of the official ``splits.mat``."""
    idx = read_mat(splits_mat, ["testNdxs"])["testNdxs"]
    return np.asarray(idx, dtype=np.int64).ravel() - 1


def iter_nyuv2_labeled(
    labeled_mat: str | Path, splits_mat: str | Path, with_rgb: bool = True
) -> Iterator[RealSample]:
    """Test samples of the official labelled file (layout 1; needs h5py)."""
    h5py = _require_h5py()
    with h5py.File(str(labeled_mat), "r") as f:
        images, depths = f["images"], f["depths"]
        for i in nyu_test_indices(splits_mat):
            depth = np.asarray(depths[i], dtype=np.float64).T
            rgb = (
                np.ascontiguousarray(np.asarray(images[i]).transpose(2, 1, 0)) if with_rgb else None
            )
            yield RealSample(f"{i + 1:04d}", rgb, depth, NYU_K.copy())


def iter_nyuv2_h5_folder(folder: str | Path, with_rgb: bool = True) -> Iterator[RealSample]:
    """Samples of a folder of per-image ``.h5`` files (layout 2; needs h5py), sorted by name."""
    h5py = _require_h5py()
    for path in sorted(Path(folder).glob("*.h5")):
        with h5py.File(str(path), "r") as f:
            depth = np.asarray(f["depth"], dtype=np.float64)
            rgb = (
                np.ascontiguousarray(np.asarray(f["rgb"]).transpose(1, 2, 0)) if with_rgb else None
            )
        yield RealSample(path.stem, rgb, depth, NYU_K.copy())


def iter_nyuv2_png_folder(root: str | Path, with_rgb: bool = True) -> Iterator[RealSample]:
    """Samples of ``root/depth/<name>.png`` (uint16 mm) with ``root/rgb/<name>.png|jpg``
    (layout 3), sorted by name."""
    root = Path(root)
    depth_files = sorted((root / "depth").glob("*.png"))
    if not depth_files:
        raise FileNotFoundError(f"no depth PNG under {root / 'depth'}")
    for dpath in depth_files:
        depth = read_png16(dpath).astype(np.float64) / NYU_DEPTH_PNG_SCALE
        rgb = None
        if with_rgb:
            candidates = [root / "rgb" / f"{dpath.stem}{ext}" for ext in (".png", ".jpg")]
            rgb_path = next((c for c in candidates if c.exists()), None)
            if rgb_path is None:
                raise FileNotFoundError(f"no RGB image for {dpath.name} under {root / 'rgb'}")
            rgb = read_rgb(rgb_path)
        yield RealSample(dpath.stem, rgb, depth, NYU_K.copy())


def iter_nyuv2(path: str | Path, splits_mat: str | Path | None = None) -> Iterator[RealSample]:
    """Samples of whichever layout ``path`` is: a ``.mat`` file (with ``splits_mat``), a folder
    of ``.h5`` files, or a folder with ``rgb/`` and ``depth/``."""
    path = Path(path)
    if path.is_file():
        if splits_mat is None:
            raise ValueError("the labelled .mat needs splits.mat for the test indices")
        return iter_nyuv2_labeled(path, splits_mat)
    if (path / "depth").is_dir():
        return iter_nyuv2_png_folder(path)
    if any(path.glob("*.h5")):
        return iter_nyuv2_h5_folder(path)
    raise FileNotFoundError(f"{path}: not a NYUv2 .mat, .h5 folder or rgb/ + depth/ folder")
