"""Inference engines for a shipped DepthNet: torch (float32, channels-last + bf16 autocast)
against OpenVINO (float32, bf16, and int8 where NNCF is installed) and ONNX Runtime (float32,
where it is installed), at batch 1 and 8, in one process, as ratios against torch float32.

The network alone is timed (float32 images in [0, 1] at the network's size -> disparity), on
robot-rig frames rendered from the model's world (unseen scenes 100-115); the depth difference
is the median and 99th percentile of ``|d - d_torch| / d_torch`` over those frames, with
``d = disp_to_depth(disparity)`` and the checkpoint's depth range. int8 is calibrated (NNCF
post-training quantisation) on other frames of other scenes (200-215) than it is scored on.
Engines are timed round by round, interleaved, and the median of the rounds is reported.

    .venv/bin/python -m benchmarks.bench_engines                  # street, 1 thread, ~3 min
    .venv/bin/python -m benchmarks.bench_engines --model indoor --threads 2
"""

from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simdepth.options import parse_dataclasses

os.environ.setdefault("MUJOCO_GL", "egl")

BATCHES = (1, 8)


@dataclass
class EnginesOptions:
    """The shipped model, the threads, and how much is measured."""

    model: str = "street"
    """shipped model (its world's frames)"""
    json: Path | None = None
    """also write the table here (JSON)"""
    threads: int = 1
    """CPU threads of every engine"""
    frames: int = 32
    """frames scored for the depth difference"""
    rounds: int = 7
    """timing rounds (median reported)"""


def render_frames(world: str, scene_seeds: range, n: int, h: int, w: int) -> np.ndarray:
    """``n`` robot-rig RGB frames (float32 NCHW in [0, 1]) of ``world``, a few per scene, the
    robot turning on the spot between them."""
    import gymnasium as gym

    import envs  # noqa: F401

    env_id = f"SimDepth/PointNav-{world.capitalize()}-v0"
    env = gym.make(env_id, height=h, width=w, obs_keys=("rgb",), scene_seeds=tuple(scene_seeds))
    frames = []
    seed = 0
    while len(frames) < n:
        obs, _ = env.reset(seed=seed)
        frames.append(obs["rgb"])
        for _ in range(3):
            obs, *_ = env.step(np.array([0.0, 1.0], dtype=np.float32))  # turn on the spot
            frames.append(obs["rgb"])
        seed += 1
    env.close()
    return np.stack(frames[:n]).astype(np.float32).transpose(0, 3, 1, 2) / 255.0


def time_ms(fn: Callable, x: np.ndarray) -> float:
    t0 = time.perf_counter()
    fn(x)
    return (time.perf_counter() - t0) * 1000.0


def engines(est, calib: np.ndarray) -> dict[str, Callable[[np.ndarray], np.ndarray]]:
    """Disparity functions ``(n, 3, H, W) -> (n, 1, H, W)`` by engine name."""
    import torch

    from depth.engine import OpenVINODisparity, _Disparity

    net = est.net.eval()
    disp = _Disparity(net)
    # a copy: .to(memory_format=...) converts a module in place, and torch float32 must stay
    cl_net = _Disparity(copy.deepcopy(net).to(memory_format=torch.channels_last))

    def torch_f32(x):
        with torch.inference_mode():
            return disp(torch.from_numpy(x)).numpy()

    def torch_bf16(x):
        t = torch.from_numpy(x).contiguous(memory_format=torch.channels_last)
        with torch.inference_mode(), torch.autocast("cpu", dtype=torch.bfloat16):
            return cl_net(t).float().numpy()

    out = {"torch float32": torch_f32, "torch channels-last + bf16": torch_bf16}
    ov_f32 = OpenVINODisparity(net, est.input_size, "f32")
    out["OpenVINO float32"] = ov_f32
    out["OpenVINO bf16"] = OpenVINODisparity(net, est.input_size, "bf16")
    try:
        import nncf
        import openvino as ov

        model = ov.Core().read_model(str(ov_f32.path))
        data = nncf.Dataset([calib[i : i + 1] for i in range(len(calib))])
        q = nncf.quantize(model, data, subset_size=len(calib))
        request = ov.Core().compile_model(
            q, "CPU", {"INFERENCE_NUM_THREADS": torch.get_num_threads(),
                       "PERFORMANCE_HINT": "LATENCY"},
        ).create_infer_request()  # fmt: skip
        out["OpenVINO int8 (NNCF)"] = lambda x: np.array(request.infer({0: x})[0])
    except ImportError:
        print("nncf not installed: no int8 row", file=sys.stderr)
    try:
        import onnxruntime as ort

        path = ov_f32.path.with_suffix(".onnx")
        if not path.exists():
            # on a copy: the TorchScript exporter's passes changed the module's weights in place
            with torch.no_grad():
                torch.onnx.export(copy.deepcopy(disp), (torch.from_numpy(calib[:1]),), str(path), dynamo=False,
                                  input_names=["image"], dynamic_axes={"image": {0: "n"}})  # fmt: skip
        so = ort.SessionOptions()
        so.intra_op_num_threads = torch.get_num_threads()
        so.inter_op_num_threads = 1
        session = ort.InferenceSession(str(path), so, providers=["CPUExecutionProvider"])
        out["ONNX Runtime float32"] = lambda x: session.run(None, {"image": x})[0]
    except ImportError:
        print("onnxruntime not installed: no ONNX Runtime row", file=sys.stderr)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    (args,) = parse_dataclasses(p, EnginesOptions, argv=argv)
    import torch

    from depth.estimator import DepthEstimator
    from depth.geometry import disp_to_depth
    from depth.hardware import cpu_description

    torch.set_num_threads(args.threads)
    est = DepthEstimator.from_pretrained(args.model)
    h, w = est.input_size
    test = render_frames(args.model, range(100, 116), args.frames, h, w)
    calib = render_frames(args.model, range(200, 216), 64, h, w)
    fns = engines(est, calib)

    def depth(disp: np.ndarray) -> np.ndarray:
        return disp_to_depth(torch.from_numpy(disp), est.meta.min_depth, est.meta.max_depth)[1]

    ref = depth(fns["torch float32"](test)).numpy()
    diff = {}
    for name, fn in fns.items():
        rel = np.abs(depth(fn(test)).numpy() - ref) / ref
        diff[name] = (float(np.median(rel)), float(np.percentile(rel, 99)))
    times: dict[tuple[str, int], list[float]] = {}
    for batch in BATCHES:
        x = np.ascontiguousarray(test[:batch])
        for fn in fns.values():
            fn(x)  # warm-up: first-call allocations and primitive creation
        for _ in range(args.rounds):
            for name, fn in fns.items():
                times.setdefault((name, batch), []).append(time_ms(fn, x))
    med = {k: statistics.median(v) for k, v in times.items()}
    base = {b: med[("torch float32", b)] for b in BATCHES}
    print(
        f"DepthNet `{args.model}` at {w}x{h}, {args.threads} thread(s), {cpu_description()}; "
        f"depth difference on {args.frames} rendered frames of unseen scenes:\n"
    )
    print(
        "| engine | batch 1 ms | × torch | batch 8 ms/image | × torch | depth diff median | p99 |"
    )
    print("|---|---|---|---|---|---|---|")
    rows = []
    for name in fns:
        b1, b8 = med[(name, 1)], med[(name, 8)]
        m, p99 = diff[name]
        print(
            f"| {name} | {b1:.1f} | {base[1] / b1:.2f} | {b8 / 8:.1f} | {base[8] / b8:.2f} "
            f"| {m:.1e} | {p99:.1e} |"
        )
        rows.append({"engine": name, "batch1_ms": b1, "batch1_x": base[1] / b1,
                     "batch8_ms_per_image": b8 / 8, "batch8_x": base[8] / b8,
                     "depth_diff_median": m, "depth_diff_p99": p99})  # fmt: skip
    if args.json:
        from simdepth.io import atomic_write_json

        command = "python -m benchmarks.bench_engines " + " ".join(argv or sys.argv[1:])
        atomic_write_json(args.json, {
            "what": f"DepthNet {args.model!r} alone at {w}x{h}, {args.threads} thread(s)",
            "command": command.strip(), "cpu": cpu_description(), "rows": rows,
        })  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
