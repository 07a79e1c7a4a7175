"""The OpenVINO depth engine against torch: the shipped model's depth within the stated
tolerances, the converted graph cached and reused, a graph that disagrees refused, the fallback
where OpenVINO is missing, and clear errors for unknown or missing engines."""

from __future__ import annotations

import importlib.util
import shutil

import numpy as np
import pytest
import torch

from depth import engine as engine_mod
from depth.engine import (
    TOLERANCES,
    EngineError,
    EngineMismatchError,
    OpenVINODisparity,
    resolve_engine,
)
from depth.estimator import DepthEstimator, FastPath
from depth.networks import build_depth_net

pytestmark = pytest.mark.usefixtures("one_torch_thread")
needs_openvino = pytest.mark.skipif(
    importlib.util.find_spec("openvino") is None, reason='needs the "fast" extra (OpenVINO)'
)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("SIMDEPTH_CACHE", str(tmp_path))
    return tmp_path / "engines"


def _frames(n: int = 4) -> np.ndarray:
    """Street-like uint8 frames: a sky-to-road gradient with blocks and noise."""
    rng = np.random.default_rng(1)
    h, w = 96, 320
    rows = np.linspace(0, 1, h)[None, :, None, None]
    img = 0.3 + 0.5 * rows * np.ones((n, h, w, 3))
    for i in range(n):
        for _ in range(6):
            y, x = rng.integers(0, h - 20), rng.integers(0, w - 40)
            img[i, y : y + 20, x : x + 40] = rng.random(3)
    img += 0.03 * rng.standard_normal(img.shape)
    return (np.clip(img, 0, 1) * 255).astype(np.uint8)


def _rel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a - b) / b


@needs_openvino
def test_openvino_depth_of_a_shipped_model_matches_torch(cache):
    frames = _frames()
    ref = DepthEstimator.from_pretrained("street").predict(frames)
    f32 = DepthEstimator.from_pretrained("street", engine="openvino")
    assert f32.engine == "openvino" and f32._engine.precision == "f32"
    assert f32._engine.check.median_rel <= TOLERANCES["f32"]
    assert np.median(_rel(f32.predict(frames), ref)) < 1e-4  # stated: docs/benchmarks.md
    bf16 = DepthEstimator.from_pretrained(
        "street", engine="openvino", fast=FastPath(channels_last=True, bf16=True)
    )
    assert bf16._engine.precision == "bf16"
    rel = _rel(bf16.predict(frames), ref)
    assert np.median(rel) < 2e-2 and np.percentile(rel, 99) < 0.1
    # one converted graph serves both precisions and every batch size
    assert len(list(cache.glob("*.xml"))) == 1
    assert bf16.predict(frames[:1]).shape == (1, 96, 320)


@needs_openvino
def test_the_converted_graph_is_cached_and_reused(cache, monkeypatch):
    torch.manual_seed(0)
    net = build_depth_net("resnet18", decoder="unet", full_scale=False).eval()
    first = OpenVINODisparity(net, (64, 96))
    stamp = first.path.stat().st_mtime_ns

    def no_conversion(*args, **kwargs):
        raise AssertionError("converted again")

    import openvino

    monkeypatch.setattr(openvino, "convert_model", no_conversion)
    again = OpenVINODisparity(net, (64, 96))
    assert again.path == first.path and again.path.stat().st_mtime_ns == stamp
    assert not list(cache.glob(".convert-*"))  # no temporary left behind
    # other weights or another input size: another graph
    with torch.no_grad():
        net.decoder.parameters().__next__().add_(0.1)
    monkeypatch.undo()
    monkeypatch.setenv("SIMDEPTH_CACHE", str(cache.parent))
    assert OpenVINODisparity(net, (64, 96)).path != first.path
    assert OpenVINODisparity(net, (64, 128)).path != first.path


@needs_openvino
def test_an_engine_that_disagrees_with_torch_is_refused(cache):
    torch.manual_seed(0)
    a = build_depth_net("resnet18", decoder="unet", full_scale=False).eval()
    b = build_depth_net("resnet18", decoder="unet", full_scale=False).eval()
    b.load_state_dict(a.state_dict())
    with torch.no_grad():  # b's disparity heads: sigmoid(x + 1) where a's give sigmoid(x)
        for m in b.modules():
            if isinstance(m, torch.nn.Conv2d) and m.out_channels == 1:
                m.bias.add_(1.0)
    graph_a = OpenVINODisparity(a, (64, 96)).path
    # b's cache entry made to hold a's graph (a stale or corrupted cache)
    key_b = OpenVINODisparity(b, (64, 96)).path
    for suffix in (".xml", ".bin"):
        shutil.copyfile(graph_a.with_suffix(suffix), key_b.with_suffix(suffix))
    with pytest.raises(EngineMismatchError, match=r"median .* over the tolerance 1e-04"):
        OpenVINODisparity(b, (64, 96))
    OpenVINODisparity(b, (64, 96), check=False)  # unchecked, it loads (and is wrong)


def test_without_openvino_auto_falls_back_to_torch_and_openvino_says_what_to_install(
    monkeypatch,
):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        engine_mod.importlib.util,
        "find_spec",
        lambda name, *a: None if name == "openvino" else real(name, *a),
    )
    assert resolve_engine("auto") == "torch"
    assert DepthEstimator.from_pretrained("street", engine="auto").engine == "torch"
    with pytest.raises(EngineError, match=r'pip install -e "\.\[fast\]"'):
        DepthEstimator.from_pretrained("street", engine="openvino")


def test_unknown_engine_names_the_known_ones():
    with pytest.raises(EngineError, match="known engines: auto, torch, openvino"):
        resolve_engine("tensorrt")
    with pytest.raises(EngineError, match="known engines"):
        DepthEstimator.from_pretrained("street", engine="onnx")
    assert resolve_engine("auto", "cuda") == "torch"  # OpenVINO is the CPU's engine


@needs_openvino
def test_an_openvino_estimator_copies_and_pickles(cache):
    import copy
    import pickle

    est = DepthEstimator.from_pretrained("street", engine="openvino")
    frames = _frames(2)
    want = est.predict(frames)
    assert np.array_equal(copy.deepcopy(est).predict(frames), want)  # wrappers deep-copy it
    assert np.array_equal(pickle.loads(pickle.dumps(est)).predict(frames), want)


@needs_openvino
def test_building_an_engine_leaves_the_threads_signal_stack_as_it_was(cache):
    """OpenVINO's compile registers an alternate signal stack of its own; one left behind
    and freed made a later SIGTERM crash the process (depth.engine.kept_signal_stack)."""
    import ctypes

    from depth.engine import _SignalStack

    def current():
        s = _SignalStack()
        assert ctypes.CDLL(None).sigaltstack(None, ctypes.byref(s)) == 0
        return s.ss_sp, s.ss_size

    before = current()
    torch.manual_seed(0)
    net = build_depth_net("resnet18", decoder="unet", full_scale=False).eval()
    engine = OpenVINODisparity(net, (64, 96))
    engine(np.random.default_rng(0).random((1, 3, 64, 96), dtype=np.float32))
    assert current() == before
