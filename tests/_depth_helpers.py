"""Shared helpers of the depth-network tests: state-dict layouts written out independently
of ``depth.networks`` (from torchvision's and the official HRNet's naming, and BDEdepth's
numbering as issue 3 describes it), and weights that make a random net's output vary."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch

from depth.networks.spread import spread_weights_  # noqa: F401  (used by the tests)

Shapes = dict[str, tuple[int, ...]]


def _conv(keys: Shapes, name: str, cout: int, cin: int, k: int, bias: bool = False) -> None:
    keys[f"{name}.weight"] = (cout, cin, k, k)
    if bias:
        keys[f"{name}.bias"] = (cout,)


def _bn(keys: Shapes, name: str, c: int) -> None:
    for s in ("weight", "bias", "running_mean", "running_var"):
        keys[f"{name}.{s}"] = (c,)
    keys[f"{name}.num_batches_tracked"] = ()


def torchvision_resnet18_shapes(in_channels: int = 3) -> Shapes:
    """Keys and shapes of ``torchvision.models.resnet18().state_dict()``, classifier included."""
    keys: Shapes = {}
    _conv(keys, "conv1", 64, in_channels, 7)
    _bn(keys, "bn1", 64)
    cin = 64
    for layer, width in enumerate((64, 128, 256, 512), start=1):
        for b in range(2):
            p = f"layer{layer}.{b}"
            _conv(keys, f"{p}.conv1", width, cin if b == 0 else width, 3)
            _bn(keys, f"{p}.bn1", width)
            _conv(keys, f"{p}.conv2", width, width, 3)
            _bn(keys, f"{p}.bn2", width)
            if b == 0 and cin != width:
                _conv(keys, f"{p}.downsample.0", width, cin, 1)
                _bn(keys, f"{p}.downsample.1", width)
        cin = width
    keys["fc.weight"] = (1000, 512)
    keys["fc.bias"] = (1000,)
    return keys


def hrnet_w18_shapes(with_head: bool = True) -> Shapes:
    """Keys and shapes of an official HRNet-W18-C ImageNet checkpoint (HRNet-Image-
    Classification's ``cls_hrnet``); ``with_head`` adds a sample of its classification head."""
    keys: Shapes = {}
    _conv(keys, "conv1", 64, 3, 3)
    _bn(keys, "bn1", 64)
    _conv(keys, "conv2", 64, 64, 3)
    _bn(keys, "bn2", 64)
    for b in range(4):
        p = f"layer1.{b}"
        _conv(keys, f"{p}.conv1", 64, 64 if b == 0 else 256, 1)
        _bn(keys, f"{p}.bn1", 64)
        _conv(keys, f"{p}.conv2", 64, 64, 3)
        _bn(keys, f"{p}.bn2", 64)
        _conv(keys, f"{p}.conv3", 256, 64, 1)
        _bn(keys, f"{p}.bn3", 256)
    _conv(keys, "layer1.0.downsample.0", 256, 64, 1)
    _bn(keys, "layer1.0.downsample.1", 256)
    for name, cout, cin in (
        ("transition1.0", 18, 256),
        ("transition1.1.0", 36, 256),
        ("transition2.2.0", 72, 36),
        ("transition3.3.0", 144, 72),
    ):
        _conv(keys, f"{name}.0", cout, cin, 3)
        _bn(keys, f"{name}.1", cout)
    for stage, modules, widths in (
        (2, 1, (18, 36)),
        (3, 4, (18, 36, 72)),
        (4, 3, (18, 36, 72, 144)),
    ):
        for m in range(modules):
            p = f"stage{stage}.{m}"
            for br, c in enumerate(widths):
                for b in range(4):
                    q = f"{p}.branches.{br}.{b}"
                    _conv(keys, f"{q}.conv1", c, c, 3)
                    _bn(keys, f"{q}.bn1", c)
                    _conv(keys, f"{q}.conv2", c, c, 3)
                    _bn(keys, f"{q}.bn2", c)
            for i, ci in enumerate(widths):
                for j, cj in enumerate(widths):
                    if j > i:
                        _conv(keys, f"{p}.fuse_layers.{i}.{j}.0", ci, cj, 1)
                        _bn(keys, f"{p}.fuse_layers.{i}.{j}.1", ci)
                    for k in range(i - j):
                        cout = ci if k == i - j - 1 else cj
                        _conv(keys, f"{p}.fuse_layers.{i}.{j}.{k}.0", cout, cj, 3)
                        _bn(keys, f"{p}.fuse_layers.{i}.{j}.{k}.1", cout)
    if with_head:
        _conv(keys, "incre_modules.0.0.conv1", 32, 18, 1)
        _conv(keys, "downsamp_modules.0.0", 256, 128, 3, bias=True)
        _conv(keys, "final_layer.0", 2048, 1024, 1, bias=True)
        keys["classifier.weight"] = (1000, 2048)
        keys["classifier.bias"] = (1000,)
    return keys


def released_grid_decoder_layout(row_ch: list[int], enc_ch: list[int], columns: int = 3):
    """``(shapes, lateral_index, upsample_index, disp_index)`` of BDEdepth's released decoder:
    modules ``decoder.{idx}`` numbered row by row (i = 0..), lateral(i, j) then upsample(i, j)
    for each column, the disparity conv after row 0."""
    keys: Shapes = {}
    lateral, upsample = {}, {}
    disp = -1
    idx = 0
    rows = len(row_ch)
    for i in range(rows):
        for j in range(columns):
            lateral[i, j] = idx
            keys[f"decoder.{idx}.0.weight"] = (1,)
            _conv(keys, f"decoder.{idx}.1", row_ch[i], enc_ch[i] if j == 0 else row_ch[i], 3, True)
            keys[f"decoder.{idx}.2.weight"] = (1,)
            _conv(keys, f"decoder.{idx}.3", row_ch[i], row_ch[i], 3, True)
            idx += 1
            if i < rows - 1:
                upsample[i, j] = idx
                keys[f"decoder.{idx}.1.weight"] = (1,)
                _conv(keys, f"decoder.{idx}.2", row_ch[i], row_ch[i + 1], 3, True)
                idx += 1
        if i == 0:
            disp = idx
            _conv(keys, f"decoder.{idx}.conv", 1, row_ch[0], 3, True)
            idx += 1
    return keys, lateral, upsample, disp


def random_state(shapes: Shapes, seed: int = 0) -> dict[str, torch.Tensor]:
    """Random tensors of the given shapes: positive variances, PReLU slopes near 0.25, small
    convolutions (so activations stay finite through deep stacks)."""
    g = torch.Generator().manual_seed(seed)
    out: dict[str, torch.Tensor] = {}
    for k, shape in shapes.items():
        if k.endswith("num_batches_tracked"):
            out[k] = torch.tensor(7)
        elif k.endswith("running_var"):
            out[k] = 0.5 + torch.rand(shape, generator=g)
        elif len(shape) == 1 and shape[0] == 1:
            out[k] = 0.25 + 0.1 * torch.rand(shape, generator=g)
        elif len(shape) == 4:
            fan_in = shape[1] * shape[2] * shape[3]
            out[k] = torch.randn(shape, generator=g) * (1.0 / fan_in) ** 0.5
        else:
            out[k] = 0.1 * torch.randn(shape, generator=g)
    return out


@contextlib.contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run torch on one thread, then restore. With two OpenMP threads on a 2-core machine that
    other processes also use, spinning threads slowed these tests tenfold and more."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)
