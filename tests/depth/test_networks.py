"""DepthNet, encoders, decoders and PoseNet: shapes, parameter counts, ImageNet-name
compatibility, the full-scale branch, eval determinism."""

from __future__ import annotations

import pytest
import torch
from _depth_helpers import (
    hrnet_w18_shapes,
    random_state,
    torchvision_resnet18_shapes,
)

from depth.geometry import pose_vec_to_matrix
from depth.networks import DepthNetConfig, PoseNet, build_depth_net, count_parameters
from depth.networks.grid_decoder import row_channels
from depth.networks.hrnet_encoder import HRNetEncoder, load_hrnet18_imagenet
from depth.networks.resnet_encoder import ResNet18, ResNetEncoder, load_resnet18_imagenet
from depth.networks.unet_decoder import scale_sizes
from depth.networks.weights import CheckpointError

pytestmark = pytest.mark.usefixtures("inference_on_one_thread")


# (H, W): multiples of 32, and sizes that are not (odd, and off by a few pixels).
SIZES = [(64, 96), (96, 320), (65, 97), (70, 100)]
VARIANTS = [
    ("resnet18", "grid", True),
    ("resnet18", "grid", False),
    ("resnet18", "unet", False),
    ("resnet18", "unet", True),
    ("hrnet18", "grid", True),
    ("hrnet18", "unet", False),
]


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    return {v: build_depth_net(*v).eval() for v in VARIANTS}


def ceil_div(n: int, s: int) -> int:
    return -(-n // s)


@pytest.mark.parametrize("variant", VARIANTS, ids=lambda v: "-".join(map(str, v)))
@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_depth_net_output_shapes(nets, variant, size):
    h, w = size
    out = nets[variant](torch.rand(2, 3, h, w))
    expected_scales = {0} if variant[1] == "grid" else {0, 1, 2, 3}
    assert set(out) == expected_scales
    for s, disp in out.items():
        assert disp.shape == (2, 1, ceil_div(h, 2**s), ceil_div(w, 2**s))
        assert disp.dtype == torch.float32
        assert bool(((disp >= 0) & (disp <= 1)).all())  # sigmoid (saturates in float32)


@pytest.mark.parametrize(
    "encoder, channels",
    [
        (lambda: ResNetEncoder(full_scale=True), [64, 64, 64, 128, 256, 512]),
        (lambda: ResNetEncoder(full_scale=False), [64, 64, 128, 256, 512]),
        (lambda: HRNetEncoder(full_scale=True), [64, 64, 18, 36, 72, 144]),
        (lambda: HRNetEncoder(full_scale=False), [64, 18, 36, 72, 144]),
    ],
)
def test_encoder_pyramid(encoder, channels):
    enc = encoder().eval()
    h, w = 65, 98
    feats = enc(torch.rand(1, 3, h, w))
    assert enc.channels == channels
    assert [f.shape[1] for f in feats] == channels
    for f, s in zip(feats, enc.strides, strict=True):
        assert f.shape[-2:] == (ceil_div(h, s), ceil_div(w, s))


def test_scale_sizes_round_up_like_stride_two_layers():
    assert scale_sizes((192, 640)) == [
        (192, 640),
        (96, 320),
        (48, 160),
        (24, 80),
        (12, 40),
        (6, 20),
    ]
    assert scale_sizes((65, 97))[1:3] == [(33, 49), (17, 25)]


def test_parameter_counts_match_paper():
    # Paper Table I: 18 M (ResNet18) and 10.2 M (HRNet18); the classifiers are not built.
    assert count_parameters(build_depth_net("resnet18")) / 1e6 == pytest.approx(17.96, abs=0.005)
    assert count_parameters(build_depth_net("hrnet18")) / 1e6 == pytest.approx(10.20, abs=0.005)
    # Monodepth2 (ResNet18 + U-Net): 14.3 M.
    assert count_parameters(build_depth_net("resnet18", "unet", False)) / 1e6 == pytest.approx(
        14.33, abs=0.005
    )


def test_grid_row_channels():
    res = ResNetEncoder()
    hr = HRNetEncoder()
    assert row_channels(res.channels, res.strides) == [16, 32, 32, 64, 128, 256]
    assert row_channels(hr.channels, hr.strides) == [16, 32, 9, 18, 36, 72]


@pytest.mark.parametrize("make", [ResNetEncoder, HRNetEncoder])
def test_full_scale_branch_copies_stem(make):
    enc = make()
    stem_conv, stem_bn = enc.backbone.conv1, enc.backbone.bn1
    branch = enc.full_scale
    assert branch.conv.stride == (1, 1) and stem_conv.stride == (2, 2)
    assert branch.conv.bias is None
    assert torch.equal(branch.conv.weight, stem_conv.weight)
    assert torch.equal(branch.bn.weight, stem_bn.weight)
    assert torch.equal(branch.bn.bias, stem_bn.bias)
    # Separate parameters: training one does not move the other.
    assert branch.conv.weight.data_ptr() != stem_conv.weight.data_ptr()


def test_full_scale_branch_switch_off():
    assert ResNetEncoder(full_scale=False).full_scale is None
    net = build_depth_net("resnet18", "grid", full_scale=False)
    assert net.decoder.rows == 5


def test_torchvision_resnet18_names_load_strictly(tmp_path):
    shapes = torchvision_resnet18_shapes()
    state = random_state(shapes, seed=1)
    path = tmp_path / "resnet18-imagenet.pth"
    torch.save(state, path)

    trunk = ResNet18()
    ignored = load_resnet18_imagenet(trunk, path)
    assert ignored == ["fc.bias", "fc.weight"]
    own = trunk.state_dict()
    assert set(own) == set(shapes) - {"fc.weight", "fc.bias"}
    for k, v in own.items():
        assert torch.equal(v, state[k]), k

    enc = ResNetEncoder(pretrained=path)  # the full-scale branch copies the pretrained stem
    assert torch.equal(enc.full_scale.conv.weight, state["conv1.weight"])
    assert torch.equal(enc.full_scale.bn.bias, state["bn1.bias"])
    assert enc.ignored_pretrained_keys == ["fc.bias", "fc.weight"]


def test_posenet_stem_duplicated_and_halved(tmp_path):
    state = random_state(torchvision_resnet18_shapes(), seed=2)
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    pose = PoseNet(pretrained=path)
    w = pose.encoder.backbone.conv1.weight
    assert w.shape == (64, 6, 7, 7)
    assert torch.allclose(w[:, :3], state["conv1.weight"] / 2)
    assert torch.allclose(w[:, 3:], state["conv1.weight"] / 2)
    assert pose.encoder.full_scale is None


def test_hrnet_official_names_load_strictly(tmp_path):
    shapes = hrnet_w18_shapes(with_head=True)
    state = random_state(shapes, seed=3)
    path = tmp_path / "hrnet_w18_small.pth"
    torch.save({"state_dict": {"module." + k: v for k, v in state.items()}}, path)

    enc = HRNetEncoder(pretrained=path)
    own = enc.backbone.state_dict()
    head = {
        k
        for k in shapes
        if k.split(".")[0] in ("incre_modules", "downsamp_modules", "final_layer", "classifier")
    }
    assert set(own) == set(shapes) - head
    assert sorted(head) == enc.ignored_pretrained_keys
    for k, v in own.items():
        assert torch.equal(v, state[k]), k
    assert torch.equal(enc.full_scale.conv.weight, state["conv1.weight"])


def test_imagenet_file_with_wrong_shapes_is_refused(tmp_path):
    state = random_state(hrnet_w18_shapes(with_head=False))
    state["stage3.0.branches.2.0.conv1.weight"] = torch.zeros(72, 36, 3, 3)
    del state["transition2.2.0.1.weight"]
    state["something.else"] = torch.zeros(1)
    torch.save(state, tmp_path / "bad.pth")
    with pytest.raises(CheckpointError) as err:
        load_hrnet18_imagenet(HRNetEncoder(full_scale=False).backbone, tmp_path / "bad.pth")
    msg = str(err.value)
    assert "stage3.0.branches.2.0.conv1.weight" in msg and "(72, 36, 3, 3)" in msg
    assert "missing 1: transition2.2.0.1.weight" in msg
    assert "unexpected 1: something.else" in msg


@pytest.mark.parametrize("variant", [VARIANTS[0], VARIANTS[4]], ids=["resnet18", "hrnet18"])
def test_eval_mode_is_deterministic(nets, variant):
    x = torch.rand(2, 3, 64, 96)
    a, b = nets[variant](x)[0], nets[variant](x)[0]
    assert torch.equal(a, b)
    # And a batch gives each image's own result.
    single = nets[variant](x[1:])[0]
    torch.testing.assert_close(a[1:], single, rtol=1e-4, atol=1e-5)


def test_too_small_or_wrong_input_is_refused(nets):
    net = nets[VARIANTS[0]]
    with pytest.raises(ValueError, match="at least 32x32"):
        net(torch.rand(1, 3, 16, 64))
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        net(torch.rand(1, 4, 64, 64))


def test_config_validation():
    with pytest.raises(ValueError, match="backbone"):
        DepthNetConfig(backbone="resnet50")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="full scale only"):
        DepthNetConfig(decoder="grid", scales=(0, 1))


def test_posenet_outputs_small_pose():
    torch.manual_seed(0)
    pose = PoseNet().eval()
    a, b = torch.rand(2, 3, 64, 96), torch.rand(2, 3, 64, 96)
    axis_angle, translation = pose(a, b)
    assert axis_angle.shape == (2, 3) and translation.shape == (2, 3)
    # x 0.01 output scaling: near-identity transforms at initialisation.
    T = pose_vec_to_matrix(axis_angle, translation)
    torch.testing.assert_close(T, torch.eye(4).expand(2, 4, 4), atol=0.05, rtol=0)
    assert (
        count_parameters(pose.decoder) == 256 * 512 + 256 + 2 * (256 * 256 * 9 + 256) + 6 * 256 + 6
    )


@pytest.mark.parametrize(
    ("dtype", "autocast"), [(torch.float64, False), (torch.float32, False), (torch.float32, True)]
)
def test_prelu_matches_torch_in_values_and_gradients(dtype, autocast):
    """The grid decoder's PReLU (a faster backward on the CPU) gives nn.PReLU's output, input
    gradient and slope gradient, in float64, float32 and under bf16 autocast."""
    from torch import nn

    from depth.networks.blocks import PReLU

    torch.set_grad_enabled(True)  # this file's fixture turns it off
    torch.manual_seed(0)
    x = torch.randn(2, 5, 7, 9, dtype=dtype)
    ours, ref = PReLU().to(dtype), nn.PReLU().to(dtype)
    assert list(ours.state_dict()) == ["weight"] and ours.weight.item() == 0.25
    outs = []
    for m in (ours, ref):
        m.weight.data.fill_(0.3)
        xi = x.clone().requires_grad_()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast):
            y = m(xi)
        y.backward(torch.linspace(-1, 1, y.numel(), dtype=dtype).reshape(y.shape))
        outs.append((y, xi.grad, m.weight.grad))
        if m is ours:  # the fast backward is the one that ran, not nn.PReLU's
            assert type(y.grad_fn).__name__ == "_PReLUFunctionBackward", y.grad_fn
    for a, b in zip(*outs, strict=True):
        assert a.dtype == b.dtype
        torch.testing.assert_close(a, b, rtol=1e-12 if dtype == torch.float64 else 1e-6, atol=0)


def test_prelu_gradcheck():
    from depth.networks.blocks import _PReLUFunction

    torch.set_grad_enabled(True)
    x = torch.randn(3, 4, 5, 6, dtype=torch.float64, requires_grad=True)
    w = torch.tensor([0.2], dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(_PReLUFunction.apply, (x, w))


@pytest.mark.parametrize("backbone", ["resnet18", "hrnet18"])
def test_a_float64_network_runs_in_float64_and_matches_float32(backbone):
    import copy

    torch.manual_seed(0)
    net = build_depth_net(backbone).eval()
    x = torch.rand(1, 3, 64, 96)
    want = net(x)[0]
    got = copy.deepcopy(net).double()(x.double())[0]
    assert got.dtype == torch.float64  # the disparity head no longer lowers it to float32
    torch.testing.assert_close(got.float(), want, rtol=0, atol=1e-4)
