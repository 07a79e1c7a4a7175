"""Training data: triplets, K at the training size, colour jitter only on network inputs,
flips with K and the stereo sign, missing and corrupt files."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import torch

from depth.data import ColorJitter, SimTripletDataset, adjust_hue, apply_color_jitter, collate
from depth.geometry import warp


def test_items_and_intrinsics(street_data):
    ds = SimTripletDataset(street_data, "train", 64, 160, frame_ids=(0, -1, 1, "s"))
    item = ds[0]
    assert set(item["color"]) == {0, -1, 1, "s"} and item["color"][0].shape == (3, 64, 160)
    K_full = ds.ds.intrinsics(ds.entries[0].sequence)
    assert item["K"][0, 0] == pytest.approx(K_full[0, 0] / 2, rel=1e-6)
    assert item["K"][0, 2] == pytest.approx((K_full[0, 2] + 0.5) / 2 - 0.5, rel=1e-6)
    batch = collate([ds[0], ds[1]])
    assert batch["color"]["s"].shape == (2, 3, 64, 160) and batch["stereo_T"].shape == (2, 4, 4)


def test_jitter_touches_network_inputs_only(street_data):
    ds = SimTripletDataset(street_data, "train", 96, 320, jitter=ColorJitter(p=1.0), flip_p=0.0)
    item = ds[0]
    raw = torch.from_numpy(
        ds.ds.rgb(*map(lambda x: x, (ds.entries[0].sequence, ds.entries[0].frame, "l")))
    )
    assert torch.allclose(item["color"][0], raw.permute(2, 0, 1).float() / 255)
    assert not torch.allclose(item["color_aug"][0], item["color"][0])
    # the same jitter on every frame of the item
    d0 = item["color_aug"][0] - item["color"][0]
    d1 = item["color_aug"][1] - item["color"][1]
    assert abs(d0.mean() - d1.mean()) < 0.05


def test_hue_rotation_known_values():
    red = torch.tensor([1.0, 0.0, 0.0]).reshape(3, 1, 1)
    assert torch.allclose(
        adjust_hue(red, 1 / 3), torch.tensor([0.0, 1.0, 0.0]).reshape(3, 1, 1), atol=1e-5
    )
    img = torch.rand(3, 8, 8)
    assert torch.allclose(adjust_hue(img, 0.0), img, atol=1e-5)
    assert torch.allclose(apply_color_jitter(img, (1.0, 1.0, 1.0, 0.0)), img, atol=1e-6)


def test_item_is_pure_function_of_seed_epoch_index(street_data):
    ds = SimTripletDataset(street_data, "train", 96, 320)
    a, b = ds[3], ds[3]
    assert torch.equal(a["color_aug"][0], b["color_aug"][0])
    ds.set_epoch(1)
    c = ds[3]
    assert not torch.equal(a["color_aug"][0], c["color_aug"][0]) or not torch.equal(a["K"], c["K"])


def _stereo_error(item, depth):
    warped = warp(item["color"]["s"][None], depth, item["stereo_T"][None], item["K"][None])
    valid = depth[0, 0] > 0
    return (warped[0] - item["color"][0]).abs().mean(0)[valid].mean().item()


@pytest.mark.parametrize("flip", [False, True])
def test_flip_keeps_stereo_geometry_exact(street_data, flip):
    """Flipped or not, the item's K and stereo_T warp the partner onto the target with the
    (equally flipped) exact depth; the wrong stereo sign does not."""
    ds = SimTripletDataset(
        street_data,
        "train",
        96,
        320,
        frame_ids=(0, "s"),
        flip_p=1.0 if flip else 0.0,
        with_depth=True,
        jitter=None,
    )
    item = ds[0]
    depth = item["depth_gt"][None, None].float()
    good = _stereo_error(item, depth)
    item["stereo_T"][0, 3] *= -1
    bad = _stereo_error(item, depth)
    assert good < 0.03 and bad > 2 * good, (good, bad)


def test_missing_files_are_listed_at_start(street_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(street_data, copy)
    ds = SimTripletDataset(copy, "train", 96, 320)
    victim = ds.ds.image_path(ds.entries[0].sequence, ds.entries[0].frame, "l")
    victim.unlink()
    with pytest.raises(FileNotFoundError, match="missing files") as err:
        SimTripletDataset(copy, "train", 96, 320)
    assert str(victim) in str(err.value)


def test_corrupt_image_names_its_path(street_data, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(street_data, copy)
    ds = SimTripletDataset(copy, "train", 96, 320)
    victim = ds.ds.image_path(ds.entries[0].sequence, ds.entries[0].frame, "l")
    victim.write_bytes(b"not a png")
    with pytest.raises(OSError, match=str(victim)):
        ds[0]


def test_ms_needs_stereo(indoor_data, tmp_path):
    from envs.generate import GenerateConfig, generate

    generate(
        GenerateConfig(
            scene="indoor",
            sequences=1,
            frames=4,
            height=32,
            width=32,
            val_sequences=0,
            test_sequences=0,
        ),
        tmp_path / "mono",
        progress=False,
    )
    with pytest.raises(ValueError, match="--stereo"):
        SimTripletDataset(tmp_path / "mono", "train", 32, 32, frame_ids=(0, -1, 1, "s"))
    assert np.isfinite(SimTripletDataset(indoor_data, "train", 32, 32)[0]["K"].numpy()).all()


def _kitti_tree(root, frames=3, h=80, w=120, fx=100.0, baseline=0.54):
    import cv2

    date, drive = "2011_09_26", "2011_09_26_drive_0001_sync"
    (root / date).mkdir(parents=True)
    P2 = np.array([[fx, 0, 59.5, 0], [0, fx, 39.5, 0], [0, 0, 1, 0]])
    P3 = P2.copy()
    P3[0, 3] = -fx * baseline
    fmt = lambda a: " ".join(f"{v:.9e}" for v in np.ravel(a))  # noqa: E731
    (root / date / "calib_cam_to_cam.txt").write_text(
        f"S_rect_02: {w} {h}\nR_rect_00: {fmt(np.eye(3))}\nP_rect_02: {fmt(P2)}\n"
        f"S_rect_03: {w} {h}\nP_rect_03: {fmt(P3)}\n"
    )
    (root / date / "calib_velo_to_cam.txt").write_text(
        f"R: {fmt(np.eye(3))}\nT: {fmt([0, 0, 0])}\n"
    )
    rng = np.random.default_rng(0)
    for cam in ("02", "03"):
        d = root / date / drive / f"image_{cam}" / "data"
        d.mkdir(parents=True)
        for i in range(frames):
            cv2.imwrite(str(d / f"{i:010d}.png"), rng.integers(0, 255, (h, w, 3), dtype=np.uint8))
    split = root / "train_files.txt"
    split.write_text(f"{date}/{drive} 1 l\n{date}/{drive} 1 r\n")
    return split


def test_kitti_raw_triplets(tmp_path):
    from depth.data import KittiTripletDataset

    split = _kitti_tree(tmp_path)
    ds = KittiTripletDataset(tmp_path, split, 64, 96, frame_ids=(0, -1, 1, "s"), flip_p=0.0)
    left, right = ds[0], ds[1]
    assert left["color"][0].shape == (3, 64, 96)
    assert left["K"][0, 0] == pytest.approx(100.0 * 96 / 120, rel=1e-6)
    assert left["K"][1, 2] == pytest.approx((39.5 + 0.5) * 64 / 80 - 0.5, rel=1e-6)
    assert left["stereo_T"][0, 3] == pytest.approx(-0.54, abs=1e-6)
    assert right["stereo_T"][0, 3] == pytest.approx(0.54, abs=1e-6)
    (tmp_path / "bad.txt").write_text("2011_09_26/2011_09_26_drive_0001_sync 7 l\n")
    with pytest.raises(FileNotFoundError, match="0000000008.png"):
        KittiTripletDataset(tmp_path, tmp_path / "bad.txt", 64, 96)
    (tmp_path / "worse.txt").write_text("just one field\n")
    with pytest.raises(ValueError, match="worse.txt:1"):
        KittiTripletDataset(tmp_path, tmp_path / "worse.txt", 64, 96)


def test_train_depth_on_kitti_layout(tmp_path):
    import json

    from _cli import run_cli

    split = _kitti_tree(tmp_path / "kitti")
    r = run_cli(
        "train-depth",
        "--dataset",
        "kitti",
        "--data",
        str(tmp_path / "kitti"),
        "--train-split",
        str(split),
        "--val-split",
        "",
        "--mode",
        "MS",
        "--height",
        "64",
        "--width",
        "96",
        "--batch-size",
        "2",
        "--max-steps",
        "1",
        "--workers",
        "0",
        "--no-progress",
        "--out",
        str(tmp_path / "run"),
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert json.loads(r.stdout.strip().splitlines()[-1])["step"] == 1
