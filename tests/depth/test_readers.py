"""Real-dataset readers on tiny files written here in each dataset's exact on-disk format."""

from __future__ import annotations

import argparse
import json
import struct
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from depth import export_kitti_gt
from depth.readers.cityscapes import disparity_png_to_depth, iter_cityscapes, read_cityscapes_camera
from depth.readers.kitti import (
    improved_gt_path,
    iter_kitti,
    load_gt_depths,
    read_calib_file,
    read_improved_gt,
    read_kitti_calib,
    read_split_file,
    read_velodyne,
    velodyne_to_depth,
)
from depth.readers.make3d import iter_make3d, make3d_names
from depth.readers.matfile import MatFileError, read_mat
from depth.readers.nyuv2 import iter_nyuv2, iter_nyuv2_png_folder, nyu_test_indices
from simdepth.errors import UserError

# --------------------------------------------------------------------------------------------
# MAT v5, written byte by byte from the format description

_MI = {"i1": 1, "u1": 2, "i2": 3, "u2": 4, "i4": 5, "u4": 6, "f4": 7, "f8": 9}
_MX = {"f8": 6, "f4": 7, "i1": 8, "u1": 9, "i2": 10, "u2": 11, "i4": 12, "u4": 13}


def _element(mi_type: int, payload: bytes, e: str) -> bytes:
    if len(payload) <= 4:  # small data element format
        return struct.pack(e + "I", (len(payload) << 16) | mi_type) + payload.ljust(4, b"\0")
    pad = (-len(payload)) % 8
    return struct.pack(e + "II", mi_type, len(payload)) + payload + b"\0" * pad


def _matrix(name: str, arr: np.ndarray, e: str, stored: str | None = None) -> bytes:
    cls = arr.dtype.str[1:]
    stored = stored or cls
    body = _element(_MI["u4"], struct.pack(e + "II", _MX[cls], 0), e)
    body += _element(_MI["i4"], struct.pack(e + "i" * arr.ndim, *arr.shape), e)
    body += _element(_MI["i1"], name.encode(), e)
    data = arr.ravel(order="F").astype(e + stored).tobytes()
    body += _element(_MI[stored], data, e)
    return struct.pack(e + "II", 14, len(body)) + body  # miMATRIX: body is 8-aligned already


def write_mat(path: Path, variables: dict, *, compress: bool = False, big_endian: bool = False):
    """A level-5 MAT-file. ``variables``: name -> array or (array, stored dtype)."""
    e = ">" if big_endian else "<"
    text = b"MATLAB 5.0 MAT-file, written by simdepth tests".ljust(116, b" ")
    out = text + b"\0" * 8 + struct.pack(e + "H", 0x0100) + (b"MI" if big_endian else b"IM")
    for name, value in variables.items():
        arr, stored = value if isinstance(value, tuple) else (value, None)
        m = _matrix(name, np.asarray(arr), e, stored)
        if compress:
            z = zlib.compress(m)
            m = struct.pack(e + "II", 15, len(z)) + z
        out += m
    path.write_bytes(out)


@pytest.mark.parametrize("compress", [False, True])
@pytest.mark.parametrize("big_endian", [False, True])
def test_mat_v5_numeric_arrays(tmp_path: Path, compress: bool, big_endian: bool) -> None:
    grid = np.arange(3 * 5 * 4, dtype=np.float64).reshape(3, 5, 4) / 7.0
    ints = np.array([[1.0, 2.0, 200.0]])  # MATLAB stores such doubles as uint8
    f = tmp_path / "a.mat"
    write_mat(
        f,
        {"Position3DGrid": grid, "ab": (ints, "u1"), "i16": np.array([[-3, 4]], dtype=np.int16)},
        compress=compress,
        big_endian=big_endian,
    )
    out = read_mat(f)
    np.testing.assert_array_equal(out["Position3DGrid"], grid)
    assert out["ab"].dtype == np.float64 and out["ab"].tolist() == ints.tolist()
    assert out["i16"].dtype == np.int16 and out["i16"].tolist() == [[-3, 4]]
    assert set(read_mat(f, ["ab"])) == {"ab"}


def test_mat_errors(tmp_path: Path) -> None:
    f = tmp_path / "a.mat"
    write_mat(f, {"x": np.ones((2, 2))})
    with pytest.raises(MatFileError, match="missing"):
        read_mat(f, ["y"])
    v73 = tmp_path / "v73.mat"
    v73.write_bytes(b"MATLAB 7.3 MAT-file, Platform: GLNXA64".ljust(512, b" "))
    with pytest.raises(MatFileError, match="h5py"):
        read_mat(v73)
    junk = tmp_path / "junk.mat"
    junk.write_bytes(b"\0" * 200)
    with pytest.raises(MatFileError):
        read_mat(junk)


# --------------------------------------------------------------------------------------------
# Make3D


def test_make3d_tree(tmp_path: Path) -> None:
    (tmp_path / "Test134").mkdir()
    (tmp_path / "Gridlaserdata").mkdir()
    grid = np.zeros((55, 305, 4))
    grid[:, :, 3] = np.arange(55)[:, None] + 1.0  # depth = row + 1 [m]
    grid[:, :, 0] = -7.0  # other channels are positions, not depth
    for name in ("10.21op2-p-139t0", "img-dummy"):
        write_mat(
            tmp_path / "Gridlaserdata" / f"depth_sph_corr-{name}.mat",
            {"Position3DGrid": grid},
            compress=True,
        )
        cv2.imwrite(
            str(tmp_path / "Test134" / f"img-{name}.jpg"), np.zeros((2272, 1704, 3), np.uint8)
        )
    assert make3d_names(tmp_path) == ["10.21op2-p-139t0", "img-dummy"]
    split = tmp_path / "test_files.txt"
    split.write_text("img-10.21op2-p-139t0.jpg\n")
    (sample,) = list(iter_make3d(tmp_path, split))
    assert sample.name == "10.21op2-p-139t0"
    assert sample.depth.shape == (55, 305) and sample.depth[17, 0] == 18.0
    assert sample.rgb.shape == (2272, 1704, 3)


# --------------------------------------------------------------------------------------------
# KITTI

DATE, DRIVE = "2011_09_26", "2011_09_26_drive_0002_sync"
FX, CX, CY, W, H, BASELINE, TZ = 100.0, 50.0, 20.0, 100, 40, 0.54, -0.27


def _fmt(a) -> str:
    return " ".join(f"{v:.12e}" for v in np.ravel(a))


def make_kitti_tree(root: Path) -> None:
    """A two-frame raw tree whose velodyne axes map to the camera's by a pure rotation and a
    0.27 m shift along the optical axis, so the expected pixels and depths are hand-computable."""
    date = root / DATE
    P2 = np.array([[FX, 0, CX, 0], [0, FX, CY, 0], [0, 0, 1, 0]])
    P3 = P2.copy()
    P3[0, 3] = -FX * BASELINE
    (date).mkdir(parents=True)
    (date / "calib_cam_to_cam.txt").write_text(
        "calib_time: 09-Jan-2012 13:57:47\ncorner_dist: 9.950000e-02\n"
        f"S_rect_02: {W} {H}\nR_rect_00: {_fmt(np.eye(3))}\nP_rect_02: {_fmt(P2)}\n"
        f"S_rect_03: {W} {H}\nP_rect_03: {_fmt(P3)}\n"
    )
    R = np.array([[0, -1, 0], [0, 0, -1], [1, 0, 0]])  # velodyne (fwd, left, up) -> camera
    (date / "calib_velo_to_cam.txt").write_text(
        f"calib_time: 15-Mar-2012 11:37:16\nR: {_fmt(R)}\nT: {_fmt([0, 0, TZ])}\n"
    )
    scans = {
        0: [
            [10.27, 0, 0, 0.5],  # cam z 10 -> u 50, v 20 -> pixel (row 19, col 49)
            [12.27, 0, 0, 0.5],  # same pixel, farther: the nearest is kept
            [20.27, -1, 0.4, 0.1],  # cam (1, -0.4, 20) -> u 55, v 18 -> (17, 54)
            [-5.0, 0, 0, 0.1],  # behind: dropped
            [10.27, -20, 0, 0.1],  # u = 250: outside the image
        ],
        1: [[5.27, 0.25, 0, 0.3]],  # cam (-0.25, 0, 5) -> u 45, v 20 -> (19, 44)
    }
    drive = date / DRIVE
    for frame, pts in scans.items():
        for cam in (2, 3):
            d = drive / f"image_0{cam}" / "data"
            d.mkdir(parents=True, exist_ok=True)
            cv2.imwrite(str(d / f"{frame:010d}.png"), np.full((H, W, 3), 40 * cam, np.uint8))
        v = drive / "velodyne_points" / "data"
        v.mkdir(parents=True, exist_ok=True)
        np.asarray(pts, dtype=np.float32).tofile(v / f"{frame:010d}.bin")
    gt = drive / "proj_depth" / "groundtruth" / "image_02"
    gt.mkdir(parents=True)
    raw = np.zeros((H, W), np.uint16)
    raw[5, 6] = 3200  # 12.5 m
    cv2.imwrite(str(gt / f"{0:010d}.png"), raw)
    (root / "test_files.txt").write_text(f"{DATE}/{DRIVE} 0000000000 l\n{DATE}/{DRIVE} 1 l\n")


def test_kitti_calibration(tmp_path: Path) -> None:
    make_kitti_tree(tmp_path)
    c2c = read_calib_file(tmp_path / DATE / "calib_cam_to_cam.txt")
    assert "calib_time" not in c2c and c2c["corner_dist"][0] == pytest.approx(0.0995)
    calib = read_kitti_calib(tmp_path / DATE, 2)
    np.testing.assert_allclose(calib.K, [[FX, 0, CX], [0, FX, CY], [0, 0, 1]])
    assert calib.baseline == pytest.approx(BASELINE)
    assert calib.image_hw == (H, W)
    assert read_velodyne(tmp_path / DATE / DRIVE / "velodyne_points/data/0000000000.bin").shape == (
        5,
        4,
    )


def test_velodyne_projection_matches_hand_computed_pixels(tmp_path: Path) -> None:
    make_kitti_tree(tmp_path)
    calib = read_kitti_calib(tmp_path / DATE, 2)
    pts = read_velodyne(tmp_path / DATE / DRIVE / "velodyne_points/data/0000000000.bin")
    depth = velodyne_to_depth(pts, calib)
    assert depth.shape == (H, W)
    assert np.count_nonzero(depth) == 2
    assert depth[19, 49] == pytest.approx(10.27, rel=1e-6)  # velodyne x, nearest of two
    assert depth[17, 54] == pytest.approx(20.27, rel=1e-6)
    z = velodyne_to_depth(pts, calib, depth_source="camera-z")
    assert z[19, 49] == pytest.approx(10.0, rel=1e-6) and z[17, 54] == pytest.approx(20.0, rel=1e-6)


def test_split_file_format(tmp_path: Path) -> None:
    f = tmp_path / "s.txt"
    f.write_text("2011_09_26/2011_09_26_drive_0002_sync 0000000069 l\n\na/b_sync 5 r\n")
    a, b = read_split_file(f)
    assert (a.date, a.frame, a.cam) == ("2011_09_26", 69, 2)
    assert (b.folder, b.cam) == ("a/b_sync", 3)
    f.write_text("a/b_sync five l\n")
    with pytest.raises(ValueError, match="s.txt:1"):
        read_split_file(f)


def test_improved_ground_truth_png(tmp_path: Path) -> None:
    make_kitti_tree(tmp_path)
    (entry, _) = read_split_file(tmp_path / "test_files.txt")
    depth = read_improved_gt(improved_gt_path(tmp_path, entry))
    assert depth[5, 6] == 12.5 and np.count_nonzero(depth) == 1
    # the data_depth_annotated layout: train/<drive>/proj_depth/...
    ann = tmp_path / "annotated" / "val" / DRIVE / "proj_depth" / "groundtruth" / "image_02"
    ann.mkdir(parents=True)
    cv2.imwrite(str(ann / "0000000000.png"), np.full((2, 2), 512, np.uint16))
    assert read_improved_gt(improved_gt_path(tmp_path / "annotated", entry)).max() == 2.0


def _export(tmp_path: Path, *extra: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    export_kitti_gt.add_arguments(parser)
    base = ["--data", str(tmp_path), "--split-file", str(tmp_path / "test_files.txt")]
    return parser.parse_args([*base, "--out", str(tmp_path / "out" / "gt_depths.npz"), *extra])


def test_export_kitti_gt_writes_the_projected_depths(tmp_path: Path) -> None:
    make_kitti_tree(tmp_path)
    assert export_kitti_gt.run(_export(tmp_path)) == 0
    d0, d1 = load_gt_depths(tmp_path / "out" / "gt_depths.npz")
    assert d0[19, 49] == pytest.approx(10.27, rel=1e-6) and d1[19, 44] == pytest.approx(
        5.27, rel=1e-6
    )
    assert np.count_nonzero(d1) == 1
    with np.load(tmp_path / "out" / "gt_depths.npz") as f:  # no pickle needed
        assert f["names"][0] == f"{DATE}/{DRIVE} 0000000000 l"
    samples = list(
        iter_kitti(
            tmp_path, tmp_path / "test_files.txt", gt_path=tmp_path / "out" / "gt_depths.npz"
        )
    )
    assert len(samples) == 2 and samples[0].rgb.shape == (H, W, 3)
    assert samples[0].baseline == pytest.approx(BASELINE)
    np.testing.assert_array_equal(samples[1].depth, d1)
    live = list(iter_kitti(tmp_path, tmp_path / "test_files.txt", gt="velodyne", with_rgb=False))
    np.testing.assert_allclose(live[0].depth, d0, rtol=1e-6)


def test_export_kitti_gt_user_errors(tmp_path: Path) -> None:
    make_kitti_tree(tmp_path)
    args = _export(tmp_path)
    args.split_file = tmp_path / "missing.txt"
    with pytest.raises(UserError):
        export_kitti_gt.run(args)
    (tmp_path / "test_files.txt").write_text(f"{DATE}/{DRIVE} 7 l\n")  # no such scan
    with pytest.raises(UserError, match="0000000007"):
        export_kitti_gt.run(_export(tmp_path))
    # improved ground truth: frame 1 has no PNG
    (tmp_path / "test_files.txt").write_text(f"{DATE}/{DRIVE} 0 l\n")
    assert export_kitti_gt.run(_export(tmp_path, "--ground-truth", "improved")) == 0
    assert load_gt_depths(tmp_path / "out" / "gt_depths.npz")[0][5, 6] == 12.5


def test_monodepth2_npz_layout(tmp_path: Path) -> None:
    f = tmp_path / "gt_depths.npz"
    data = np.empty(2, dtype=object)
    data[0], data[1] = np.ones((2, 3), np.float32), np.zeros((4, 5), np.float32)
    np.savez_compressed(f, data=data)
    with pytest.raises(ValueError, match="allow_pickle"):
        load_gt_depths(f)
    a, b = load_gt_depths(f, allow_pickle=True)
    assert a.shape == (2, 3) and b.shape == (4, 5)


# --------------------------------------------------------------------------------------------
# NYUv2


def test_nyuv2_png_folder(tmp_path: Path) -> None:
    (tmp_path / "rgb").mkdir()
    (tmp_path / "depth").mkdir()
    depth = np.zeros((480, 640), np.uint16)
    depth[100, 200] = 1500  # 1.5 m in millimetres
    cv2.imwrite(str(tmp_path / "depth" / "0001.png"), depth)
    cv2.imwrite(str(tmp_path / "rgb" / "0001.png"), np.full((480, 640, 3), (0, 0, 255), np.uint8))
    (s,) = list(iter_nyuv2(tmp_path))
    assert s.depth[100, 200] == 1.5 and np.count_nonzero(s.depth) == 1
    assert s.rgb[0, 0].tolist() == [255, 0, 0]  # BGR red on disk -> RGB
    assert s.K[0, 0] == pytest.approx(518.8579, rel=1e-6)
    (tmp_path / "rgb" / "0001.png").unlink()
    with pytest.raises(FileNotFoundError):
        list(iter_nyuv2_png_folder(tmp_path))


def test_nyuv2_splits_mat(tmp_path: Path) -> None:
    f = tmp_path / "splits.mat"
    write_mat(
        f, {"trainNdxs": np.array([[2.0]]), "testNdxs": (np.array([[1.0], [3.0], [654.0]]), "u2")}
    )
    assert nyu_test_indices(f).tolist() == [0, 2, 653]


def test_nyuv2_hdf5_layouts(tmp_path: Path) -> None:
    h5py = pytest.importorskip("h5py")
    depths = np.random.default_rng(0).uniform(1, 5, (3, 640, 480)).astype(np.float32)
    images = np.zeros((3, 3, 640, 480), np.uint8)
    images[:, 0, 10, 20] = 9  # red channel at (row 20, col 10) in image terms
    with h5py.File(tmp_path / "labeled.mat", "w") as f:
        f["depths"], f["images"] = depths, images
    write_mat(tmp_path / "splits.mat", {"testNdxs": np.array([[2.0], [3.0]])})
    a, b = list(iter_nyuv2(tmp_path / "labeled.mat", tmp_path / "splits.mat"))
    np.testing.assert_allclose(a.depth, depths[1].T)
    assert a.rgb.shape == (480, 640, 3) and a.rgb[20, 10, 0] == 9
    folder = tmp_path / "official"
    folder.mkdir()
    with h5py.File(folder / "00001.h5", "w") as f:
        f["rgb"], f["depth"] = images[0].transpose(0, 2, 1), depths[0].T
    (s,) = list(iter_nyuv2(folder))
    assert s.rgb.shape == (480, 640, 3) and s.rgb[20, 10, 0] == 9


# --------------------------------------------------------------------------------------------
# Cityscapes


def test_cityscapes_disparity_and_camera(tmp_path: Path) -> None:
    city, frame = "berlin", "berlin_000000_000019"
    cam = {
        "extrinsic": {"baseline": 0.2, "pitch": 0.05},
        "intrinsic": {"fx": 2000.0, "fy": 2001.0, "u0": 1000.0, "v0": 500.0},
    }
    for sub in ("camera", "disparity", "leftImg8bit"):
        (tmp_path / sub / "test" / city).mkdir(parents=True)
    (tmp_path / "camera" / "test" / city / f"{frame}_camera.json").write_text(json.dumps(cam))
    raw = np.zeros((8, 16), np.uint16)
    raw[1, 1] = 1 + 256 * 20  # disparity 20 px -> 0.2 * 2000 / 20 = 20 m
    raw[2, 2] = 1  # disparity 0: invalid
    cv2.imwrite(str(tmp_path / "disparity" / "test" / city / f"{frame}_disparity.png"), raw)
    cv2.imwrite(
        str(tmp_path / "leftImg8bit" / "test" / city / f"{frame}_leftImg8bit.png"),
        np.zeros((8, 16, 3), np.uint8),
    )
    split = tmp_path / "test_files.txt"
    split.write_text(f"{city} {frame}\n")
    K, b = read_cityscapes_camera(tmp_path / "camera" / "test" / city / f"{frame}_camera.json")
    assert b == 0.2 and K[0, 0] == 2000.0 and K[1, 2] == 500.0
    (s,) = list(iter_cityscapes(tmp_path, split))
    assert s.depth[1, 1] == pytest.approx(20.0) and np.count_nonzero(s.depth) == 1
    assert s.rgb.shape == (8, 16, 3)
    np.testing.assert_allclose(disparity_png_to_depth(raw, 2000.0, 0.2), s.depth)
    gt_dir = tmp_path / "gt_depths"
    gt_dir.mkdir()
    np.save(gt_dir / "000_depth.npy", np.full((8, 16), 7.0, np.float32))
    (s,) = list(iter_cityscapes(tmp_path, split, gt_dir=gt_dir, with_rgb=False))
    assert s.depth.max() == 7.0 and s.rgb is None


def test_exported_kitti_gt_through_the_eigen_protocol(tmp_path: Path) -> None:
    from depth.protocols import get_protocol

    make_kitti_tree(tmp_path)
    export_kitti_gt.run(_export(tmp_path))
    d0 = load_gt_depths(tmp_path / "out" / "gt_depths.npz")[0]
    p = get_protocol("kitti-eigen")
    # Garg crop of 40 x 100: rows 16:39, cols 3:96, so both points are scored
    r = p.evaluate(d0, np.full((20, 64), 3.0), p.metric_config("M"))
    gt = np.array([10.27, 20.27])
    med = np.median(gt)
    assert r.n_pixels == 2
    assert r.ratio == pytest.approx(med / 3.0, rel=1e-6)
    assert r.metrics["abs_rel"] == pytest.approx(np.mean(np.abs(gt - med) / gt), rel=1e-6)
