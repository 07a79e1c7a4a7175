"""Shipped depth models: export, load by name, and clear errors for unknown or damaged files."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest
import torch

from depth import pretrained as P
from depth.checkpoint import save_checkpoint
from depth.estimator import DepthEstimator
from depth.networks import build_depth_net


@pytest.fixture()
def model_dir(tmp_path, monkeypatch):
    """A model folder in place of the package's, holding one exported model ``tiny``."""
    torch.manual_seed(0)
    net = build_depth_net()
    with torch.no_grad():  # a decoder whose output varies (the released init's is nearly flat)
        for p in net.decoder.parameters():
            if p.dim() >= 2:
                torch.nn.init.kaiming_normal_(p)
        net.decoder.disp_conv.weight.mul_(0.05)
    run = tmp_path / "run" / "best.pth"
    save_checkpoint(run, net, height=64, width=96, use_stereo=True, max_depth=80.0,
                    extra={"step": 7, "val": {"abs_rel": 0.5}})  # fmt: skip
    d = tmp_path / "models"
    monkeypatch.setenv("SIMDEPTH_MODEL_DIR", str(d))
    P.export_model(run, "tiny", description="a test model")
    return d


def test_export_writes_the_depth_net_in_eight_bits(model_dir, tmp_path):
    raw = torch.load(model_dir / "tiny.pth", map_location="cpu", weights_only=True)
    assert "pose_encoder" not in raw and "optimizer" not in raw
    tensors = [(k, v) for part in ("encoder", "depth") for k, v in raw[part].items()]
    int8 = {k for k, v in tensors if v.dtype == torch.int8}
    assert int8 and all(v.dim() >= 2 for k, v in tensors if k in int8)
    assert all(
        v.dtype == torch.float16 for k, v in tensors if k not in int8 and v.is_floating_point()
    )
    assert set(raw["quantized"]["encoder"]) | set(raw["quantized"]["depth"]) == int8
    assert raw["step"] == 7 and raw["meta"]["max_depth"] == 80.0
    entry = P.known_models()["tiny"]
    assert entry["bytes"] == (model_dir / "tiny.pth").stat().st_size
    assert (entry["scale"], entry["input_size"], entry["description"], entry["storage"]) == (
        "metric",
        [96, 64],
        "a test model",
        "int8",
    )
    # A quarter of the float32 networks' size, give or take the scales and the file's framing.
    full = (tmp_path / "run" / "best.pth").stat().st_size
    assert 0.24 < entry["bytes"] / full < 0.30
    # The full BDEdepth DepthNet (17.96 M parameters) fits the 25 MB a shipped model may have.
    assert entry["bytes"] < 25e6


def test_int8_weights_read_back_within_half_a_step_of_the_originals(model_dir, tmp_path):
    from depth.checkpoint import load_checkpoint

    original = load_checkpoint(tmp_path / "run" / "best.pth").states
    shipped = load_checkpoint(model_dir / "tiny.pth")
    raw = torch.load(model_dir / "tiny.pth", map_location="cpu", weights_only=True)
    for part in ("encoder", "depth"):
        for k, w in original[part].items():
            back = shipped.states[part][k]
            assert back.shape == w.shape and back.is_floating_point() == w.is_floating_point()
            if k in raw["quantized"][part]:
                step = raw["quantized"][part][k].view(-1, *[1] * (w.dim() - 1))
                r = ((back - w).abs() / step).max().item()
                assert r <= 0.5 + 1e-4, (part, k, r)
            elif w.is_floating_point():
                assert torch.equal(back, w.half())


def test_float16_storage_halves_the_file(model_dir, tmp_path):
    P.export_model(tmp_path / "run" / "best.pth", "half", storage="float16")
    raw = torch.load(model_dir / "half.pth", map_location="cpu", weights_only=True)
    floats = [v for k in ("encoder", "depth") for v in raw[k].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats) and "quantized" not in raw
    full = (tmp_path / "run" / "best.pth").stat().st_size
    assert 0.45 < P.known_models()["half"]["bytes"] / full < 0.55


def test_a_damaged_scale_table_is_refused(model_dir):
    from depth.checkpoint import CheckpointError, load_checkpoint

    raw = torch.load(model_dir / "tiny.pth", map_location="cpu", weights_only=True)
    key = next(iter(raw["quantized"]["depth"]))
    raw["quantized"]["depth"][key] = raw["quantized"]["depth"][key][:-1]
    bad = model_dir / "bad.pth"
    torch.save(raw, bad)
    with pytest.raises(CheckpointError, match="do not match"):
        load_checkpoint(bad)


def test_a_shipped_model_loads_by_name_and_predicts_as_the_float32_one(model_dir, tmp_path):
    rgb = np.random.default_rng(0).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    named = DepthEstimator.from_pretrained("tiny").predict(rgb)
    same = DepthEstimator.from_checkpoint("tiny").predict(rgb)  # names work wherever paths do
    full = DepthEstimator.from_checkpoint(tmp_path / "run" / "best.pth").predict(rgb)
    assert np.array_equal(named, same)
    assert full.std() / full.mean() > 0.2  # a depth map with structure, not a flat one
    err = np.abs(named / full - 1)
    # 8-bit weights, float32 compute. This random decoder amplifies weight noise more than a
    # trained one (measured 1.3 % median, 9 % at worst); docs/models.md has a trained model's.
    assert np.median(err) < 0.02 and err.max() < 0.15


def test_unknown_name_lists_the_known_ones(model_dir):
    with pytest.raises(P.PretrainedModelError, match=r"unknown depth model 'outdoor'.*tiny"):
        DepthEstimator.from_pretrained("outdoor")


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete"])
def test_a_damaged_shipped_file_is_named_with_how_to_restore_it(model_dir, damage):
    path = model_dir / "tiny.pth"
    data = bytearray(path.read_bytes())
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "flip":
        data[len(data) // 2] ^= 0xFF
        path.write_bytes(bytes(data))
    else:
        path.unlink()
    with pytest.raises(P.PretrainedModelError) as err:
        DepthEstimator.from_checkpoint("tiny")
    assert str(path) in str(err.value) and "git checkout" in str(err.value)


def test_export_does_not_replace_a_file_it_did_not_write(model_dir, tmp_path):
    foreign = model_dir / "mine.pth"
    foreign.write_bytes(b"the user's file")
    with pytest.raises(P.PretrainedModelError, match="not a model simdepth exported"):
        P.export_model(tmp_path / "run" / "best.pth", "mine")
    assert foreign.read_bytes() == b"the user's file"
    P.export_model(tmp_path / "run" / "best.pth", "tiny")  # its own file: replaced


def test_names_and_paths():
    assert P.looks_like_a_name("indoor")
    for path in ("runs/x/best.pth", "best.pth", "model.pt", "./indoor"):
        assert not P.looks_like_a_name(path), path


def test_the_command_line_takes_model_names(model_dir, tmp_path, capsys):
    from agents.observations import ObsConfig
    from simdepth.cli import main
    from simdepth.options import add_dataclass_arguments

    p = argparse.ArgumentParser()
    add_dataclass_arguments(p, ObsConfig)
    assert p.parse_args(["--depth-model", "tiny"]).depth_checkpoint == "tiny"
    img = tmp_path / "frame.png"
    import cv2

    cv2.imwrite(str(img), np.full((64, 96, 3), 120, np.uint8))
    out = tmp_path / "pred"
    assert main(["predict", str(img), "--model", "tiny", "--out", str(out)]) == 0
    assert list(out.rglob("*.npy"))
    assert main(["predict", str(img), "--model", "nope", "--out", str(out)]) == 2
    assert "unknown depth model 'nope'" in capsys.readouterr().err
    assert main(["export-model", "--list"]) == 0
    listed = capsys.readouterr().out
    assert "tiny" in listed and "rig: not recorded (the checkpoint's training config" in listed
    assert json.loads((model_dir / P.MANIFEST).read_text())["models"]["tiny"]["file"] == "tiny.pth"


def test_export_calibrates_the_scale_on_a_val_split(model_dir, tmp_path, street_data):
    from depth.evaluation import calibrate_scale

    run = tmp_path / "run" / "best.pth"
    raw = DepthEstimator.from_checkpoint(run)
    factor = calibrate_scale(raw, street_data)
    assert not 0.9 < factor < 1.1  # an untrained net's scale is not the street's
    P.export_model(run, "calibrated", calibrate=street_data, storage="float32")
    entry = P.known_models()["calibrated"]
    assert entry["calibration"]["split"] == "val"
    assert entry["calibration"]["factor"] == pytest.approx(factor, rel=1e-6)
    est = DepthEstimator.from_pretrained("calibrated")
    assert est.meta.depth_scale == pytest.approx(raw.meta.depth_scale * factor, rel=1e-6)
    # The calibrated file's own median ratio on the same split is one.
    assert calibrate_scale(est, street_data) == pytest.approx(1.0, rel=1e-4)
