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
    run = tmp_path / "run" / "best.pth"
    save_checkpoint(run, net, height=64, width=96, use_stereo=True, max_depth=80.0,
                    extra={"step": 7, "val": {"abs_rel": 0.5}})  # fmt: skip
    d = tmp_path / "models"
    monkeypatch.setattr(P, "MODEL_DIR", d)
    P.export_model(run, "tiny", description="a test model")
    return d


def test_export_writes_the_depth_net_in_half_precision(model_dir, tmp_path):
    raw = torch.load(model_dir / "tiny.pth", map_location="cpu", weights_only=True)
    assert "pose_encoder" not in raw and "optimizer" not in raw
    floats = [v for k in ("encoder", "depth") for v in raw[k].values() if v.is_floating_point()]
    assert floats and all(v.dtype == torch.float16 for v in floats)
    assert raw["step"] == 7 and raw["meta"]["max_depth"] == 80.0
    entry = P.known_models()["tiny"]
    assert entry["bytes"] == (model_dir / "tiny.pth").stat().st_size
    assert (entry["scale"], entry["input_size"], entry["description"]) == (
        "metric",
        [96, 64],
        "a test model",
    )
    # Half the float32 networks' size, give or take the file's framing.
    full = (tmp_path / "run" / "best.pth").stat().st_size
    assert 0.45 < entry["bytes"] / full < 0.55


def test_a_shipped_model_loads_by_name_and_predicts_as_the_float32_one(model_dir, tmp_path):
    rgb = np.random.default_rng(0).integers(0, 255, (64, 96, 3), dtype=np.uint8)
    named = DepthEstimator.from_pretrained("tiny").predict(rgb)
    same = DepthEstimator.from_checkpoint("tiny").predict(rgb)  # names work wherever paths do
    full = DepthEstimator.from_checkpoint(tmp_path / "run" / "best.pth").predict(rgb)
    assert np.array_equal(named, same)
    assert np.abs(named / full - 1).max() < 0.01  # half-precision weights, float32 compute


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
    from agents.features import ObsConfig
    from envs.cli import main
    from envs.clitools import add_dataclass_arguments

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
    assert "tiny" in capsys.readouterr().out
    assert json.loads((model_dir / P.MANIFEST).read_text())["models"]["tiny"]["file"] == "tiny.pth"
