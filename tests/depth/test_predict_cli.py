"""``simdepth predict``: a subprocess smoke run on an image, a folder and a video, and its
error messages for bad input."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from _depth_helpers import one_torch_thread

from depth.checkpoint import save_checkpoint
from depth.networks import build_depth_net
from simdepth.cli import main

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with one_torch_thread():
        yield


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("predict")
    torch.manual_seed(0)
    net = build_depth_net("resnet18", "unet", full_scale=False)
    ckpt = save_checkpoint(root / "tiny.pth", net, height=64, width=96, use_stereo=False)
    rng = np.random.default_rng(0)
    cv2.imwrite(str(root / "single.png"), rng.integers(0, 256, (50, 70, 3), np.uint8))
    (root / "folder").mkdir()
    for name in ("a.jpg", "b.png"):
        cv2.imwrite(str(root / "folder" / name), rng.integers(0, 256, (40, 64, 3), np.uint8))
    (root / "folder" / "notes.txt").write_text("not an image")
    video = root / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (80, 48))
    assert writer.isOpened()
    for _ in range(5):
        writer.write(rng.integers(0, 256, (48, 80, 3), np.uint8))
    writer.release()
    return root, ckpt


def test_predict_smoke_subprocess(inputs):
    root, ckpt = inputs
    out = root / "out"
    cmd = [
        sys.executable,
        "-m",
        "simdepth.cli",
        "predict",
        "--checkpoint",
        str(ckpt),
        "--out",
        str(out),
    ]
    cmd += [
        "--batch-size",
        "2",
        "--every",
        "2",
        str(root / "single.png"),
        str(root / "folder"),
        str(root / "clip.avi"),
    ]
    env = dict(os.environ, OMP_NUM_THREADS="1")  # see one_torch_thread
    res = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 0, res.stderr
    assert "wrote depth for 6 frame(s)" in res.stdout and "scale: relative" in res.stdout

    d = np.load(out / "single_depth.npy")
    assert d.shape == (50, 70) and d.dtype == np.float32 and (d > 0).all()
    png = cv2.imread(str(out / "single_depth.png"))
    assert png.shape == (50, 70, 3)
    for name in ("a", "b"):
        assert np.load(out / "folder" / f"{name}_depth.npy").shape == (40, 64)
        assert (out / "folder" / f"{name}_depth.png").is_file()
    frames = sorted(p.name for p in (out / "clip").glob("*_depth.npy"))
    assert frames == ["000000_depth.npy", "000002_depth.npy", "000004_depth.npy"]
    assert np.load(out / "clip" / frames[0]).shape == (48, 80)


def _run(argv):
    return main(["predict", *map(str, argv)])


def test_predict_errors(inputs, tmp_path, capsys):
    root, ckpt = inputs
    img = root / "single.png"
    assert _run(["--checkpoint", tmp_path / "missing.pth", img]) == 2
    assert "not found" in capsys.readouterr().err
    corrupt = tmp_path / "corrupt.pth"
    corrupt.write_bytes(b"garbage" * 50)
    assert _run(["--checkpoint", corrupt, img]) == 2
    assert "not a readable PyTorch file" in capsys.readouterr().err
    assert _run(["--checkpoint", ckpt, "--backbone", "hrnet18", img]) == 2
    assert "holds a resnet18 DepthNet, not hrnet18" in capsys.readouterr().err
    assert _run(["--checkpoint", ckpt, tmp_path / "nothing_here.png"]) == 2
    assert "no such file or folder" in capsys.readouterr().err
    broken = tmp_path / "broken.png"
    broken.write_bytes(b"\x89PNG broken")
    assert _run(["--checkpoint", ckpt, "--out", tmp_path / "o", broken]) == 2
    assert "cannot read image" in capsys.readouterr().err
    assert _run(["--checkpoint", ckpt, "--device", "bogus", img]) == 2
    assert "not a torch device" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert _run(["--checkpoint", ckpt, tmp_path / "empty"]) == 2
    assert "holds no images or videos" in capsys.readouterr().err


def test_predict_refuses_a_name_clash_before_writing_anything(inputs, tmp_path, capsys):
    root, ckpt = inputs
    rng = np.random.default_rng(1)
    for seq in ("a", "b"):  # frames of two sequences, as a new user would pass them
        (tmp_path / seq).mkdir()
        cv2.imwrite(str(tmp_path / seq / "0000.png"), rng.integers(0, 256, (40, 64, 3), np.uint8))
    out = tmp_path / "D"
    args = ["--checkpoint", ckpt, "--out", out, tmp_path / "a" / "0000.png"]
    assert _run([*args, tmp_path / "b" / "0000.png"]) == 2
    assert "would both write" in capsys.readouterr().err
    assert not out.exists() or not any(out.rglob("*_depth.*"))  # nothing was written
    assert _run(["--checkpoint", ckpt, "--out", out, tmp_path / "a", tmp_path / "b"]) == 0
    assert {p.relative_to(out).as_posix() for p in out.rglob("*_depth.npy")} == {
        "a/0000_depth.npy",
        "b/0000_depth.npy",
    }
    capsys.readouterr()
