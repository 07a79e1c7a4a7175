"""Checkpoints: round trips, the released BDEdepth layout, strict checks and safe loading."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from _depth_helpers import (
    hrnet_w18_shapes,
    random_state,
    released_grid_decoder_layout,
    spread_weights_,
    torchvision_resnet18_shapes,
)

from depth.checkpoint import (
    KITTI_STEREO_SCALE,
    CheckpointError,
    from_released,
    load_checkpoint,
    load_depth_net,
    save_checkpoint,
    to_released,
)
from depth.networks import PoseNet, build_depth_net

pytestmark = pytest.mark.usefixtures("inference_on_one_thread")


X = torch.rand(2, 3, 64, 96, generator=torch.Generator().manual_seed(0))

RESNET_ROWS, RESNET_ENC = [16, 32, 32, 64, 128, 256], [64, 64, 64, 128, 256, 512]
HRNET_ROWS, HRNET_ENC = [16, 32, 9, 18, 36, 72], [64, 64, 18, 36, 72, 144]


@dataclass
class TrainConfig:
    lr: float = 1e-4
    data: Path = Path("/data/run")
    scales: tuple[int, ...] = (0,)


def _save(path, net, **kw):
    kw.setdefault("height", 64)
    kw.setdefault("width", 96)
    kw.setdefault("use_stereo", False)
    return save_checkpoint(path, net, **kw)


# --------------------------------------------------------------------------------------------
# Round trips


@pytest.mark.parametrize(
    "variant", [("resnet18", "grid", True), ("hrnet18", "grid", True), ("resnet18", "unet", False)]
)
def test_save_load_round_trip(tmp_path, variant):
    torch.manual_seed(0)
    net = spread_weights_(build_depth_net(*variant)).eval()
    pose = PoseNet().eval()
    path = _save(
        tmp_path / "sub" / "ckpt.pth",
        net,
        pose_net=pose,
        use_stereo=True,
        depth_scale=2.0,
        max_depth=80.0,
        config=TrainConfig(),
        extra={
            "epoch": 3,
            "optimizer": {"state": {0: {"step": torch.tensor(5.0)}}, "param_groups": []},
        },
    )
    ckpt = load_checkpoint(path)
    meta = ckpt.meta
    assert meta.net == net.config and not meta.released
    assert (meta.height, meta.width, meta.use_stereo, meta.scale) == (64, 96, True, "metric")
    assert (meta.max_depth, meta.depth_scale) == (80.0, 2.0)
    assert meta.config == {"lr": 1e-4, "data": "/data/run", "scales": (0,)}
    assert ckpt.extra["epoch"] == 3 and ckpt.extra["optimizer"]["state"][0]["step"] == 5.0

    loaded = ckpt.build_depth_net()
    for s, d in net(X).items():
        assert torch.equal(d, loaded(X)[s])
    pose2 = ckpt.build_pose_net()
    for a, b in zip(pose(X, X.flip(0)), pose2(X, X.flip(0)), strict=True):
        assert torch.equal(a, b)
    # Atomic save leaves no temporary file behind.
    assert [p.name for p in path.parent.iterdir()] == ["ckpt.pth"]


def test_file_layout_is_the_released_one(tmp_path):
    net = build_depth_net("resnet18")
    path = _save(tmp_path / "c.pth", net, pose_net=PoseNet())
    raw = torch.load(path, weights_only=True)
    assert set(raw) == {
        "encoder",
        "depth",
        "pose_encoder",
        "pose",
        "height",
        "width",
        "use_stereo",
        "meta",
    }
    assert "encoder.layer4.1.bn2.running_var" in raw["encoder"] and "conv1.weight" in raw["encoder"]
    assert "decoder.6.conv.weight" in raw["depth"]
    assert set(raw["pose"]) == {f"net.{i}.{p}" for i in range(4) for p in ("weight", "bias")}
    assert raw["pose_encoder"]["encoder.conv1.weight"].shape == (64, 6, 7, 7)
    assert raw["meta"]["backbone"] == "resnet18" and raw["meta"]["scale"] == "relative"


def test_converter_both_ways_is_identity():
    net = build_depth_net("hrnet18")
    for module in (net.encoder, net.decoder):
        native = module.state_dict()
        released = to_released(module)
        assert len(released) == len(native)
        assert from_released(module, released).keys() == native.keys()


# --------------------------------------------------------------------------------------------
# The released layout: names and shapes written out independently, weights loaded both ways


def reference_grid_decoder(state, feats, rows_ch, columns=3):
    """BDEdepth's grid decoder written directly on the released ``decoder.{idx}`` weights."""
    _, lateral, upsample, disp = released_grid_decoder_layout(rows_ch, [f.shape[1] for f in feats])

    def conv(x, i, sub):
        return F.conv2d(
            x, state[f"decoder.{i}.{sub}.weight"], state[f"decoder.{i}.{sub}.bias"], padding=1
        )

    carry = [None] * columns
    rows = len(rows_ch)
    for i in range(rows - 1, -1, -1):
        x = feats[i]
        for j in range(columns):
            k = lateral[i, j]
            x = F.prelu(x, state[f"decoder.{k}.0.weight"])
            x = conv(F.prelu(conv(x, k, 1), state[f"decoder.{k}.2.weight"]), k, 3)
            if carry[j] is not None:
                x = x + carry[j]
            if i > 0:
                u = upsample[i - 1, j]
                up = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
                carry[j] = conv(F.prelu(up, state[f"decoder.{u}.1.weight"]), u, 2)
    w, b = state[f"decoder.{disp}.conv.weight"], state[f"decoder.{disp}.conv.bias"]
    return torch.sigmoid(F.conv2d(F.pad(x, (1, 1, 1, 1), mode="reflect"), w, b))


@pytest.mark.parametrize("backbone", ["resnet18", "hrnet18"])
def test_released_file_loads_and_matches_native(tmp_path, backbone):
    if backbone == "resnet18":
        trunk = torchvision_resnet18_shapes()
        branch = {"conv1.weight": (64, 3, 7, 7), "bn1": 64}
        rows, enc_ch = RESNET_ROWS, RESNET_ENC
    else:
        trunk = hrnet_w18_shapes(with_head=False)
        branch = {"context_conv.weight": (64, 3, 3, 3), "context_bn": 64}
        rows, enc_ch = HRNET_ROWS, HRNET_ENC
    enc_shapes = {f"encoder.{k}": v for k, v in trunk.items()}
    (conv_key, conv_shape), (bn_name, bn_ch) = branch.items()
    enc_shapes[conv_key] = conv_shape
    for s in ("weight", "bias", "running_mean", "running_var"):
        enc_shapes[f"{bn_name}.{s}"] = (bn_ch,)
    enc_shapes[f"{bn_name}.num_batches_tracked"] = ()
    dec_shapes, _, _, disp_index = released_grid_decoder_layout(rows, enc_ch)
    assert disp_index == 6 and len({k.split(".")[1] for k in dec_shapes}) == 34

    pose_shapes = {f"encoder.{k}": v for k, v in torchvision_resnet18_shapes(in_channels=6).items()}
    pose_dec = {
        "net.0": (256, 512, 1, 1),
        "net.1": (256, 256, 3, 3),
        "net.2": (256, 256, 3, 3),
        "net.3": (12, 256, 1, 1),
    }
    pose_dec_shapes = {f"{k}.weight": v for k, v in pose_dec.items()} | {
        f"{k}.bias": (v[0],) for k, v in pose_dec.items()
    }

    released = {
        "encoder": random_state(enc_shapes, seed=1),
        "depth": random_state(dec_shapes, seed=2),
        "pose_encoder": random_state(pose_shapes, seed=3),
        "pose": random_state(pose_dec_shapes, seed=4),
        "height": 64,
        "width": 96,
        "use_stereo": True,
        "epoch": 20,
        "step_in_total": 12345,
    }
    path = tmp_path / f"kitti_{backbone}_640x192.pth"
    torch.save(released, path)

    ckpt = load_checkpoint(path)
    assert ckpt.meta.released and ckpt.meta.net.backbone == backbone
    assert ckpt.meta.net.decoder == "grid" and ckpt.meta.net.full_scale
    assert ckpt.meta.scale == "metric" and ckpt.meta.depth_scale == KITTI_STEREO_SCALE
    assert ckpt.meta.pose_predictions == 2
    assert set(ckpt.extra) == {"epoch", "step_in_total"}
    net = ckpt.build_depth_net()
    pose = ckpt.build_pose_net()
    if backbone == "resnet18":
        assert ckpt.ignored["encoder"] == ["encoder.fc.bias", "encoder.fc.weight"]
    assert ckpt.ignored["pose_encoder"] == ["encoder.fc.bias", "encoder.fc.weight"]

    # The same weights loaded natively, by hand: trunk, full-scale branch, decoder by reference.
    native = build_depth_net(backbone).eval()
    enc_state = released["encoder"]
    trunk_state = {
        k[8:]: v for k, v in enc_state.items() if k.startswith("encoder.") and ".fc." not in k
    }
    native.encoder.backbone.load_state_dict(
        {k: v for k, v in trunk_state.items() if not k.startswith("fc.")}
    )
    native.encoder.full_scale.conv.weight.copy_(enc_state[conv_key])
    native.encoder.full_scale.bn.load_state_dict(
        {k[len(bn_name) + 1 :]: v for k, v in enc_state.items() if k.startswith(bn_name + ".")}
    )
    feats = native.encoder(X)
    for a, b in zip(feats, net.encoder(X), strict=True):
        assert torch.equal(a, b)
    expected = reference_grid_decoder(released["depth"], feats, rows)
    torch.testing.assert_close(net(X)[0], expected, rtol=1e-5, atol=1e-6)

    # The released pose decoder: 12 outputs, the first 6 used, scaled by 0.01.
    feat = pose.encoder(torch.cat([X, X], 1))[-1]
    p = released["pose"]
    y = F.relu(F.conv2d(feat, p["net.0.weight"], p["net.0.bias"]))
    y = F.relu(F.conv2d(y, p["net.1.weight"], p["net.1.bias"], padding=1))
    y = F.relu(F.conv2d(y, p["net.2.weight"], p["net.2.bias"], padding=1))
    y = 0.01 * F.conv2d(y, p["net.3.weight"], p["net.3.bias"]).mean((2, 3))[:, :6]
    axis_angle, translation = pose(X, X)
    torch.testing.assert_close(torch.cat([axis_angle, translation], 1), y)


def test_monodepth2_layout_inside_encoder_and_unet_inferred(tmp_path):
    net = build_depth_net("resnet18", "unet", full_scale=False)
    enc = to_released(net.encoder) | {"height": 64, "width": 96, "use_stereo": False}
    torch.save({"encoder": enc, "depth": to_released(net.decoder)}, tmp_path / "md2.pth")
    ckpt = load_checkpoint(tmp_path / "md2.pth")
    assert ckpt.meta.net.decoder == "unet" and ckpt.meta.net.scales == (0, 1, 2, 3)
    assert not ckpt.meta.net.full_scale and ckpt.meta.scale == "relative"
    assert torch.equal(ckpt.build_depth_net()(X)[1], net.eval()(X)[1])


# --------------------------------------------------------------------------------------------
# Errors


def test_mismatching_keys_are_listed(tmp_path):
    net = build_depth_net("resnet18")
    path = _save(tmp_path / "c.pth", net)
    raw = torch.load(path, weights_only=True)
    del raw["depth"]["decoder.13.1.weight"]
    raw["depth"]["decoder.99.0.weight"] = torch.zeros(1)
    raw["encoder"]["encoder.layer2.0.conv1.weight"] = torch.zeros(128, 64, 1, 1)
    torch.save(raw, path)
    ckpt = load_checkpoint(path)
    with pytest.raises(CheckpointError) as err:
        ckpt.build_depth_net()
    assert "encoder.layer2.0.conv1.weight (file (128, 64, 1, 1), network (128, 64, 3, 3))" in str(
        err.value
    )
    raw["encoder"]["encoder.layer2.0.conv1.weight"] = torch.zeros(128, 64, 3, 3)
    torch.save(raw, path)
    with pytest.raises(CheckpointError) as err:
        load_depth_net(path)
    msg = str(err.value)
    assert "depth decoder" in msg and "missing 1: decoder.13.1.weight" in msg
    assert "unexpected 1: decoder.99.0.weight" in msg


def test_wrong_backbone_is_refused(tmp_path):
    path = _save(tmp_path / "c.pth", build_depth_net("resnet18"))
    with pytest.raises(CheckpointError, match="holds a resnet18 DepthNet, not hrnet18"):
        load_depth_net(path, backbone="hrnet18")
    # Metadata that lies about the architecture fails on the keys, not silently.
    raw = torch.load(path, weights_only=True)
    raw["meta"]["backbone"] = "hrnet18"
    torch.save(raw, path)
    with pytest.raises(CheckpointError, match="encoder weights do not fit"):
        load_depth_net(path)


class NotPlainData:
    """A class a checkpoint must never need (loading it would mean running pickled code)."""

    def __init__(self) -> None:
        self.x = 1


def test_unsafe_missing_and_corrupt_files(tmp_path):
    with pytest.raises(CheckpointError, match="not found"):
        load_checkpoint(tmp_path / "nope.pth")
    unsafe = tmp_path / "unsafe.pth"
    torch.save({"encoder": {}, "depth": {}, "thing": NotPlainData()}, unsafe)
    with pytest.raises(CheckpointError, match="refusing to load"):
        load_checkpoint(unsafe)
    garbage = tmp_path / "garbage.pth"
    garbage.write_bytes(b"\x00not a checkpoint" * 10)
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(garbage)
    good = _save(tmp_path / "good.pth", build_depth_net("resnet18", "unet", False))
    truncated = tmp_path / "truncated.pth"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="not a readable"):
        load_checkpoint(truncated)
    torch.save({"depth": {}}, tmp_path / "noenc.pth")
    with pytest.raises(CheckpointError, match="no 'encoder'"):
        load_checkpoint(tmp_path / "noenc.pth")
    torch.save([1, 2], tmp_path / "list.pth")
    with pytest.raises(CheckpointError, match="is a dict"):
        load_checkpoint(tmp_path / "list.pth")


def test_newer_format_version_refused(tmp_path):
    path = _save(tmp_path / "c.pth", build_depth_net("resnet18", "unet", False))
    raw = torch.load(path, weights_only=True)
    raw["meta"]["version"] = 99
    torch.save(raw, path)
    with pytest.raises(CheckpointError, match="version 99"):
        load_checkpoint(path)


def test_save_refuses_non_plain_data_and_keeps_old_file(tmp_path, monkeypatch):
    net = build_depth_net("resnet18", "unet", False)
    path = _save(tmp_path / "c.pth", net)
    before = path.read_bytes()
    with pytest.raises(TypeError, match=r"config\.obj is a NotPlainData"):
        _save(path, net, config={"obj": NotPlainData()})
    with pytest.raises(ValueError, match="reserved"):
        _save(path, net, extra={"meta": 1})

    def failing_save(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", failing_save)
    with pytest.raises(OSError, match="disk full"):
        _save(path, net)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["c.pth"]


# --------------------------------------------------------------------------------------------
# A training run's two files


def test_run_best_holds_the_networks_only_and_last_resumes(street_data, tmp_path):
    """``best.pth`` carries the networks and what the loaders need, no optimizer state (about
    a third of ``last.pth``), and loads for inference; ``last.pth`` keeps the resume state,
    and ``--resume`` refuses a networks-only file."""
    import dataclasses
    import shutil

    from depth import DepthEstimator
    from depth.readers.sim import SimDataset
    from depth.train import TrainConfig, train

    cfg = TrainConfig(
        data=str(street_data), out=str(tmp_path / "run"), height=64, width=96, batch_size=2,
        max_steps=1, val_images=2, workers=0, preload=False, progress=False, threads=1,
    )  # fmt: skip
    with torch.enable_grad():  # the module's autouse fixture turns autograd off
        train(cfg)
    last, best = tmp_path / "run" / "last.pth", tmp_path / "run" / "best.pth"
    raw_last = torch.load(last, map_location="cpu", weights_only=True)
    raw_best = torch.load(best, map_location="cpu", weights_only=True)
    resume_keys = {"optimizer", "epoch", "best_abs_rel"}
    assert resume_keys <= set(raw_last) and raw_last["optimizer"]["state"]
    assert not resume_keys & set(raw_best), sorted(raw_best)
    assert raw_best["step"] == raw_last["step"] == 1
    assert raw_best["val"]["abs_rel"] == raw_last["best_abs_rel"]
    # AdamW keeps two moments per parameter: the networks are about a third of last.pth.
    mb_last, mb_best = last.stat().st_size / 2**20, best.stat().st_size / 2**20
    print(f"last.pth {mb_last:.1f} MiB, best.pth {mb_best:.1f} MiB")
    assert mb_best < 0.4 * mb_last, (mb_best, mb_last)

    ck_last, ck_best = load_checkpoint(last), load_checkpoint(best)
    assert ck_best.meta == ck_last.meta and ck_best.meta.config["max_steps"] == 1
    assert (ck_best.meta.height, ck_best.meta.width, ck_best.meta.scale) == (64, 96, "relative")
    assert set(ck_best.states) == {"encoder", "depth", "pose_encoder", "pose"}
    for key, state in ck_last.states.items():  # one step: both hold the same weights
        assert all(torch.equal(v, ck_best.states[key][k]) for k, v in state.items()), key
    assert ck_best.build_pose_net() is not None
    ds = SimDataset(street_data)
    rgb = ds.rgb(ds.sequences[0], 0)
    depth = DepthEstimator.from_checkpoint(best).predict(rgb)
    assert depth.shape == (1, *rgb.shape[:2]) and np.isfinite(depth).all()

    # A time-budgeted run resumes with what is left of its budget: none here, no more steps.
    trained = raw_last["train_seconds"]
    assert trained > 0
    budget = dataclasses.replace(cfg, max_steps=50, time_budget_min=trained / 2 / 60)
    with torch.enable_grad():
        again = train(budget, resume=True)
    assert again["step"] == 1 and again["train_seconds"] >= trained

    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(best, other / "last.pth")
    shutil.copy(last.parent / "config.json", other / "config.json")
    with pytest.raises(ValueError, match="networks only"):
        train(dataclasses.replace(cfg, out=str(other)), resume=True)
