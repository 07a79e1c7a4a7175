"""DepthEstimator: sizes, batches, scale, input validation, the fast path against the plain
float32 path, and colorize_depth."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from _depth_helpers import one_torch_thread, spread_weights_

import depth
from depth.checkpoint import CheckpointMeta, save_checkpoint
from depth.colormap import colorize_depth
from depth.estimator import DepthEstimator, FastPath, ImageInputError
from depth.networks import build_depth_net

NET_H, NET_W = 64, 96
RNG = np.random.default_rng(0)


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with one_torch_thread():
        yield


def _images(n: int, h: int, w: int) -> np.ndarray:
    # Smooth random images (a network sees structure, not only noise).
    base = RNG.integers(0, 256, (n, max(h // 8, 1), max(w // 8, 1), 3)).astype(np.float32)
    up = torch.nn.functional.interpolate(
        torch.from_numpy(base).permute(0, 3, 1, 2), size=(h, w), mode="bilinear"
    )
    return up.permute(0, 2, 3, 1).round().clamp(0, 255).to(torch.uint8).numpy()


@pytest.fixture(scope="module")
def nets():
    torch.manual_seed(0)
    return {b: spread_weights_(build_depth_net(b)).eval() for b in ("resnet18", "hrnet18")}


def _estimator(net, fast=None, batch_size=8, use_stereo=False, depth_scale=1.0):
    meta = CheckpointMeta(net.config, NET_H, NET_W, use_stereo, depth_scale=depth_scale)
    return DepthEstimator(net, meta, fast=fast, batch_size=batch_size)


def test_lazy_export_from_package():
    assert depth.DepthEstimator is DepthEstimator


def test_from_checkpoint_and_scale(tmp_path, nets):
    net = nets["resnet18"]
    path = save_checkpoint(
        tmp_path / "c.pth", net, height=NET_H, width=NET_W, use_stereo=True, depth_scale=2.0
    )
    est = depth.DepthEstimator.from_checkpoint(path, device="cpu")
    assert est.scale == "metric" and est.input_size == (NET_H, NET_W)
    img = _images(1, NET_H, NET_W)
    plain = _estimator(net).predict(img)
    np.testing.assert_allclose(est.predict(img), 2.0 * plain, rtol=1e-6)
    assert _estimator(net).scale == "relative"


@pytest.mark.parametrize("size", [(NET_H, NET_W), (50, 71), (121, 199), (37, 300)])
def test_any_size_comes_back_at_input_size(nets, size):
    est = _estimator(nets["resnet18"])
    img = _images(1, *size)[0]
    d = est.predict(img)
    assert d.shape == (1, *size) and d.dtype == np.float32
    assert np.isfinite(d).all() and d.min() >= 0.1 - 1e-5 and d.max() <= 100.0 + 1e-3


def test_batches_and_chunks_match_single_images(nets):
    est = _estimator(nets["hrnet18"], batch_size=2)
    imgs = _images(5, 45, 77)
    batch = est.predict(imgs)
    assert batch.shape == (5, 45, 77)
    for i in (0, 4):
        np.testing.assert_allclose(batch[i], est.predict(imgs[i])[0], rtol=1e-4)


def test_torch_and_float_inputs(nets):
    est = _estimator(nets["resnet18"])
    img = _images(2, 40, 60)
    ref = est.predict(img)
    t = est.predict(torch.from_numpy(img))
    assert isinstance(t, torch.Tensor) and t.dtype == torch.float32
    np.testing.assert_array_equal(t.numpy(), ref)
    np.testing.assert_allclose(est.predict(img.astype(np.float32) / 255.0), ref, rtol=1e-5)


def test_eval_determinism(nets):
    est = _estimator(nets["hrnet18"])
    img = _images(2, NET_H, NET_W)
    np.testing.assert_array_equal(est.predict(img), est.predict(img))


@pytest.mark.parametrize(
    "bad, message",
    [
        (np.zeros((20, 30), np.uint8), "grayscale"),
        (np.zeros((20, 30, 1), np.uint8), "grayscale"),
        (np.zeros((2, 20, 30, 1), np.uint8), "grayscale"),
        (np.zeros((20, 30, 4), np.uint8), "RGBA"),
        (np.zeros((3, 20, 30), np.uint8), "channels first"),
        (np.zeros((0, 20, 30, 3), np.uint8), "empty"),
        (np.zeros((20, 0, 3), np.uint8), "empty"),
        (np.zeros((20, 30, 3), np.int64), "uint8"),
        (np.zeros((20, 30, 3), bool), "uint8"),
        (np.full((20, 30, 3), np.nan, np.float32), "NaN"),
        (np.full((20, 30, 3), 255.0, np.float32), r"\[0, 1\]"),
        ([[1, 2, 3]], "NumPy array or a torch tensor"),
    ],
)
def test_bad_input_gives_clear_errors(nets, bad, message):
    with pytest.raises(ImageInputError, match=message):
        _estimator(nets["resnet18"]).predict(bad)


def _relative_error(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) / b


@pytest.mark.parametrize("backbone", ["resnet18", "hrnet18"])
def test_fast_path_against_plain_float32(nets, backbone):
    net = nets[backbone]
    img = _images(2, 80, 120)
    ref = _estimator(net).predict(img)
    # Float32 options: the same computation in another memory layout.
    cl = _estimator(net, fast=FastPath(channels_last=True)).predict(img)
    assert _relative_error(cl, ref).max() < 1e-4
    # bf16 autocast: a bound on the depth error of these random networks at this size (it depends
    # on the weights; FastPath.bf16 and docs/benchmarks.md give the measured figures).
    bf = _estimator(net, fast=FastPath(channels_last=True, bf16=True)).predict(img)
    rel = _relative_error(bf, ref)
    assert rel.mean() < 0.02 and np.quantile(rel, 0.99) < 0.10, (rel.mean(), np.quantile(rel, 0.99))
    assert ref.std() > 0.1 * ref.mean()  # the outputs compared are not flat


@pytest.mark.parametrize("native", [True, False])
def test_recommended_fast_path_uses_bf16_only_where_it_is_native(monkeypatch, native):
    from depth import hardware

    monkeypatch.setattr(hardware, "_cpu_has_native_bf16", lambda: native)
    assert FastPath.recommended("cpu") == FastPath(channels_last=True, bf16=native)


@pytest.mark.slow
def test_compiled_path_against_plain_float32(nets):
    net = build_depth_net("resnet18", "unet", False).eval()
    img = _images(1, NET_H, NET_W)
    ref = _estimator(net).predict(img)
    out = _estimator(net, fast=FastPath(compile=True)).predict(img)
    assert _relative_error(out, ref).max() < 1e-4


def test_colorize_depth():
    d = np.array([[1.0, 2.0, 0.0], [np.nan, 100.0, -1.0]])
    rgb = colorize_depth(d)
    assert rgb.shape == (2, 3, 3) and rgb.dtype == np.uint8
    assert (rgb[0, 2] == 0).all() and (rgb[1, 0] == 0).all() and (rgb[1, 2] == 0).all()
    # Near is bright, far is dark (magma on inverse depth).
    assert rgb[0, 0].sum() > rgb[0, 1].sum() > rgb[1, 1].sum()
    assert not colorize_depth(np.zeros((4, 5))).any()
    # Explicit limits clip: everything beyond vmax looks like vmax.
    clipped = colorize_depth(np.array([[50.0, 100.0]]), vmin=1.0, vmax=10.0)
    assert (clipped[0, 0] == clipped[0, 1]).all()
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        colorize_depth(np.zeros((2, 2, 3)))
