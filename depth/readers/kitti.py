"""KITTI raw data: calibration, velodyne scans, Monodepth2 split files, projected ground truth.

On-disk layout of the raw data (``<root>`` is what the user downloaded and unpacked)::

    <root>/<date>/calib_cam_to_cam.txt              P_rect_0X, R_rect_00, S_rect_0X, ...
    <root>/<date>/calib_velo_to_cam.txt             R, T (velodyne -> camera 0)
    <root>/<date>/<drive>_sync/image_02/data/0000000069.png   (or .jpg, Monodepth2's conversion)
    <root>/<date>/<drive>_sync/image_03/data/...
    <root>/<date>/<drive>_sync/velodyne_points/data/0000000069.bin   float32 (N, 4): x y z refl.

The improved ground truth (KITTI depth benchmark, Uhrig et al. 2017) is a uint16 PNG, depth =
value / 256 m, 0 = no depth, under ``<drive>_sync/proj_depth/groundtruth/image_02/<frame>.png``.

A split-file line (Monodepth2 format) reads ``<date>/<drive>_sync <frame> l|r``.

Velodyne -> depth follows Monodepth2's ``generate_depth_map`` so that exported ground truth gives
the published numbers: points with velodyne ``x < 0`` are dropped (the approximation of "behind
the camera" it uses), points are projected with ``P_rect . R_rect . T_velo_to_cam``, pixel
coordinates are ``round(u) - 1`` (the KITTI MATLAB devkit's 1-based legacy, kept on purpose),
the depth value is the velodyne ``x`` (forward) coordinate by default, the nearest depth is kept
where several points hit one pixel, and negative depths become 0.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from depth.readers.common import RealSample, first_existing, read_png16
from simdepth.io import read_rgb

DepthSource = Literal["velodyne-x", "camera-z"]

IMPROVED_GT_SCALE: float = 256.0
"""The improved ground-truth PNGs store depth x 256 [m]."""

_SIDE_TO_CAM = {"l": 2, "r": 3}


# --------------------------------------------------------------------------------------------
# Calibration


def read_calib_file(path: str | Path) -> dict[str, np.ndarray]:
    """``key: numbers`` lines of a KITTI calibration file; non-numeric values (``calib_time``)
    are skipped. Every value is a 1-D float64 array."""
    out: dict[str, np.ndarray] = {}
    for line in Path(path).read_text().splitlines():
        if ":" not in line:
            continue
        key, value = line.split(":", 1)
        try:
            out[key.strip()] = np.array([float(v) for v in value.split()], dtype=np.float64)
        except ValueError:
            continue
    return out


@dataclass
class KittiCalib:
    """Calibration of one recording day for one rectified colour camera (2 = left, 3 = right)."""

    cam: int
    P_rect: np.ndarray
    """``(3, 4)`` projection of rectified camera 0 coordinates into this camera's image [px]."""
    R_rect: np.ndarray
    """``(4, 4)`` rectifying rotation of camera 0 (``R_rect_00``), homogeneous."""
    T_velo_to_cam: np.ndarray
    """``(4, 4)`` velodyne -> (unrectified) camera 0 transform [m]."""
    image_hw: tuple[int, int]
    """Rectified image size ``(H, W)`` [px] (``S_rect_0X``)."""
    baseline: float
    """Distance between the rectified cameras 2 and 3 [m] (about 0.54)."""

    @property
    def K(self) -> np.ndarray:
        """``(3, 3)`` intrinsics of the rectified image [px]."""
        return self.P_rect[:, :3].copy()

    @property
    def P_velo_to_image(self) -> np.ndarray:
        """``(3, 4)`` projection of homogeneous velodyne points to homogeneous pixels."""
        return self.P_rect @ self.R_rect @ self.T_velo_to_cam


def read_kitti_calib(date_dir: str | Path, cam: int = 2) -> KittiCalib:
    """Calibration from ``<date_dir>/calib_cam_to_cam.txt`` and ``calib_velo_to_cam.txt``."""
    date_dir = Path(date_dir)
    c2c = read_calib_file(date_dir / "calib_cam_to_cam.txt")
    v2c = read_calib_file(date_dir / "calib_velo_to_cam.txt")
    T = np.eye(4)
    T[:3, :3] = v2c["R"].reshape(3, 3)
    T[:3, 3] = v2c["T"]
    R_rect = np.eye(4)
    R_rect[:3, :3] = c2c["R_rect_00"].reshape(3, 3)
    P = c2c[f"P_rect_0{cam}"].reshape(3, 4)
    # P_rect_0X[0, 3] = -fx * b_X, with b_X the camera's offset along x from rectified camera 0.
    P2, P3 = c2c["P_rect_02"].reshape(3, 4), c2c["P_rect_03"].reshape(3, 4)
    baseline = float(abs(P2[0, 3] / P2[0, 0] - P3[0, 3] / P3[0, 0]))
    w, h = c2c[f"S_rect_0{cam}"]
    return KittiCalib(
        cam=cam,
        P_rect=P,
        R_rect=R_rect,
        T_velo_to_cam=T,
        image_hw=(int(h), int(w)),
        baseline=baseline,
    )


# --------------------------------------------------------------------------------------------
# Velodyne


def read_velodyne(path: str | Path) -> np.ndarray:
    """``(N, 4)`` float32 velodyne points: x forward, y left, z up [m], reflectance."""
    pts = np.fromfile(str(path), dtype=np.float32)
    if pts.size % 4:
        raise ValueError(f"{path}: size is not a multiple of 4 float32 values")
    return pts.reshape(-1, 4)


def velodyne_to_depth(
    points: np.ndarray, calib: KittiCalib, depth_source: DepthSource = "velodyne-x"
) -> np.ndarray:
    """Sparse ``(H, W)`` float64 depth map [m] of a velodyne scan, Monodepth2's protocol (see the
    module docstring). ``depth_source="camera-z"`` stores the projective depth instead of the
    velodyne x coordinate."""
    pts = np.asarray(points, dtype=np.float64)
    pts = pts[pts[:, 0] >= 0]
    homo = np.concatenate([pts[:, :3], np.ones((len(pts), 1))], axis=1)
    proj = homo @ calib.P_velo_to_image.T
    with np.errstate(divide="ignore", invalid="ignore"):
        u = np.round(proj[:, 0] / proj[:, 2]) - 1
        v = np.round(proj[:, 1] / proj[:, 2]) - 1
    z = pts[:, 0] if depth_source == "velodyne-x" else proj[:, 2]
    h, w = calib.image_hw
    ok = np.isfinite(u) & np.isfinite(v) & (u >= 0) & (v >= 0) & (u < w) & (v < h)
    u, v, z = u[ok].astype(np.int64), v[ok].astype(np.int64), z[ok]
    depth = np.full((h, w), np.inf)
    np.minimum.at(depth, (v, u), z)  # nearest point per pixel
    depth[~np.isfinite(depth)] = 0.0
    depth[depth < 0] = 0.0
    return depth


# --------------------------------------------------------------------------------------------
# Split files and paths


@dataclass(frozen=True)
class SplitEntry:
    """One line of a Monodepth2 split file."""

    folder: str
    """``<date>/<drive>_sync``."""
    frame: int
    side: str = "l"
    """``l`` (camera 2) or ``r`` (camera 3)."""

    @property
    def date(self) -> str:
        return self.folder.split("/")[0]

    @property
    def cam(self) -> int:
        return _SIDE_TO_CAM[self.side]

    @property
    def name(self) -> str:
        return f"{self.folder} {self.frame:010d} {self.side}"


def read_split_file(path: str | Path) -> list[SplitEntry]:
    """Entries of a split file of ``<date>/<drive>_sync <frame> [l|r]`` lines (blank lines are
    ignored). Raises ValueError naming the first malformed line."""
    entries = []
    for i, line in enumerate(Path(path).read_text().splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) not in (2, 3) or not parts[1].isdigit():
            raise ValueError(
                f"{path}:{i}: expected '<date>/<drive>_sync <frame> l|r', got {line!r}"
            )
        side = parts[2] if len(parts) == 3 else "l"
        if side not in _SIDE_TO_CAM:
            raise ValueError(f"{path}:{i}: side must be 'l' or 'r', got {side!r}")
        entries.append(SplitEntry(parts[0], int(parts[1]), side))
    return entries


def image_path(root: str | Path, entry: SplitEntry) -> Path:
    """The colour image of a split entry, ``.png`` or Monodepth2's ``.jpg`` conversion."""
    base = Path(root) / entry.folder / f"image_0{entry.cam}" / "data" / f"{entry.frame:010d}"
    return first_existing([base.with_suffix(".png"), base.with_suffix(".jpg")])


def velodyne_path(root: str | Path, entry: SplitEntry) -> Path:
    return Path(root) / entry.folder / "velodyne_points" / "data" / f"{entry.frame:010d}.bin"


def improved_gt_path(root: str | Path, entry: SplitEntry) -> Path:
    """The improved ground-truth PNG of a split entry. ``root`` may be the raw-data root (the
    annotations unpacked into the drives, as Monodepth2 expects) or the unpacked
    ``data_depth_annotated`` folder (``train/`` and ``val/`` of drive folders)."""
    root = Path(root)
    drive = entry.folder.split("/")[-1]
    tail = Path("proj_depth") / "groundtruth" / f"image_0{entry.cam}" / f"{entry.frame:010d}.png"
    return first_existing(
        [root / entry.folder / tail, root / drive / tail]
        + [root / part / drive / tail for part in ("train", "val")]
    )


def read_improved_gt(path: str | Path) -> np.ndarray:
    """``(H, W)`` float64 depth [m] of an improved ground-truth PNG (uint16 / 256, 0 invalid)."""
    return read_png16(path).astype(np.float64) / IMPROVED_GT_SCALE


# --------------------------------------------------------------------------------------------
# Exported ground truth (gt_depths.npz)


def save_gt_depths(path: str | Path, depths: list[np.ndarray], names: list[str]) -> None:
    """Write ``depths`` (float32, each its own size) to a compressed ``.npz``: one array per
    image under ``depth_00000``, ``depth_00001``, ... and the split lines under ``names``. No
    pickled objects, so reading needs no ``allow_pickle``."""
    arrays = {f"depth_{i:05d}": np.asarray(d, dtype=np.float32) for i, d in enumerate(depths)}
    np.savez_compressed(str(path), names=np.array(names, dtype=np.str_), **arrays)


def load_gt_depths(path: str | Path, allow_pickle: bool = False) -> list[np.ndarray]:
    """Depth maps [m] of a ``gt_depths.npz``, in split order, as float64 arrays.

    Reads this project's layout (:func:`save_gt_depths`) and Monodepth2's (one object array under
    ``data``; that one needs ``allow_pickle=True``, only for files you trust)."""
    with np.load(str(path), allow_pickle=allow_pickle) as f:
        keys = sorted(k for k in f.files if k.startswith("depth_"))
        if keys:
            return [f[k].astype(np.float64) for k in keys]
        if "data" in f.files:
            try:
                data = f["data"]
            except ValueError as err:
                raise ValueError(
                    f"{path} is Monodepth2's pickled layout; pass allow_pickle=True if you trust it"
                ) from err
            return [np.asarray(d, dtype=np.float64) for d in data]
    raise ValueError(f"{path}: no depth arrays (expected depth_00000... or data)")


# --------------------------------------------------------------------------------------------
# Samples


def iter_kitti(
    root: str | Path,
    split_file: str | Path,
    *,
    gt: Literal["velodyne", "improved", "npz"] = "npz",
    gt_path: str | Path | None = None,
    with_rgb: bool = True,
) -> Iterator[RealSample]:
    """Test samples of a KITTI split.

    Args:
        root: the raw-data root.
        split_file: a Monodepth2 split file (e.g. ``splits/eigen/test_files.txt``, 697 lines).
        gt: "npz" reads an exported ``gt_depths.npz`` (``gt_path``, see ``simdepth
            export-kitti-gt``); "velodyne" projects the scans on the fly; "improved" reads the
            benchmark PNGs under ``gt_path`` (default ``root``).
        with_rgb: read the colour images too.
    """
    entries = read_split_file(split_file)
    stored = None
    if gt == "npz":
        if gt_path is None:
            raise ValueError("gt='npz' needs gt_path, the exported gt_depths.npz")
        stored = load_gt_depths(gt_path)
        if len(stored) != len(entries):
            raise ValueError(
                f"{gt_path} holds {len(stored)} maps, {split_file} {len(entries)} lines"
            )
    for i, entry in enumerate(entries):
        calib = read_kitti_calib(Path(root) / entry.date, entry.cam)
        if stored is not None:
            depth = stored[i]
        elif gt == "velodyne":
            depth = velodyne_to_depth(read_velodyne(velodyne_path(root, entry)), calib)
        else:
            depth = read_improved_gt(improved_gt_path(gt_path or root, entry))
        rgb = read_rgb(image_path(root, entry)) if with_rgb else None
        yield RealSample(entry.name, rgb, depth, calib.K, calib.baseline)
