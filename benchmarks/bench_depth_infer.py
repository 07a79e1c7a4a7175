"""Inference speed of the ResNet18 and HRNet18 DepthNets: plain eager float32 against each
fast-path option of ``depth.DepthEstimator`` (channels-last, bf16 autocast, torch.compile).

Timings go through ``DepthEstimator.predict`` on uint8 images already at the network size (no
resizing), so they include the uint8 -> float conversion and ``disp_to_depth``. Modes are
interleaved round by round, so that load from other processes affects them alike; the median
of the rounds is reported. Peak memory is the growth of the process's peak resident set
(``VmHWM``, reset after ``malloc_trim`` before the measured call) during one call.

Depth differences are relative to the eager float32 depth of the same images. By default the
weights are random, scaled so that disparities span (0, 1) (the default initialisation gives
a flat 0.5, which would hide rounding); how much bf16 rounding moves the depth depends on the
weights, so measure trained ones with ``--checkpoint`` (and a real ``--image``).

    .venv/bin/python -m benchmarks.bench_depth_infer --threads 1        # ~20 min on 2 cores
    .venv/bin/python -m benchmarks.bench_depth_infer --no-compile       # a few minutes
    .venv/bin/python -m benchmarks.bench_depth_infer --checkpoint kitti_resnet18_640x192.pth \\
        --image street.png --no-compile     # bf16 error of trained weights on a real image
"""

from __future__ import annotations

import argparse
import ctypes
import os
import platform
import statistics
import time
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import torch
from torch import nn

from depth.checkpoint import CheckpointMeta, load_checkpoint
from depth.estimator import DepthEstimator, FastPath
from depth.networks import build_depth_net, depth_net_from_config
from depth.networks.spread import spread_weights_
from simdepth.options import parse_dataclasses

SIZES = ((192, 640), (96, 320))  # (H, W): KITTI training size and a quarter of it
BATCHES = (1, 8)
MODES: dict[str, FastPath] = {
    "eager fp32": FastPath(),
    "channels-last": FastPath(channels_last=True),
    "bf16": FastPath(bf16=True),
    "channels-last + bf16": FastPath(channels_last=True, bf16=True),
    "compile": FastPath(compile=True),
    "compile + channels-last + bf16": FastPath(channels_last=True, bf16=True, compile=True),
}


def _status_kib(field: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def _peak_growth_mib(fn) -> float:
    """Growth of the peak resident set during ``fn()`` (Linux; 0 where unsupported)."""
    try:
        # Return freed heap pages first, or a call reusing them would show no growth.
        ctypes.CDLL("libc.so.6").malloc_trim(0)
        Path("/proc/self/clear_refs").write_text("5")  # resets VmHWM to the current RSS
    except OSError:
        return float("nan")
    before = _status_kib("VmRSS")
    fn()
    return (_status_kib("VmHWM") - before) / 1024.0


@dataclass
class Row:
    mode: str
    first_s: float
    ms: float
    ratio: float
    images_per_s: float
    peak_mib: float
    rel_mean: float
    rel_p99: float
    rel_max: float


def bench_config(
    net: nn.Module,
    hw: tuple[int, int],
    batch: int,
    modes: list[str],
    rounds: int,
    image: np.ndarray | None = None,
) -> list[Row]:
    h, w = hw
    meta = CheckpointMeta(net.config, h, w, use_stereo=False)
    if image is not None:
        resized = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
        images = np.repeat(resized[None], batch, axis=0)
    else:
        rng = np.random.default_rng(0)
        images = rng.integers(0, 256, (batch, h // 8, w // 8, 3), dtype=np.uint8)
        images = np.repeat(np.repeat(images, 8, axis=1), 8, axis=2)  # blocky, not pure noise

    estimators, first, peak, depth = {}, {}, {}, {}
    for mode in modes:
        # Each estimator gets its own copy: channels-last converts the module in place.
        est = DepthEstimator(_copy(net), meta, fast=MODES[mode], batch_size=batch)
        t = time.perf_counter()
        est.predict(images)  # warm-up; compiles for compiled modes
        first[mode] = time.perf_counter() - t
        out: dict[str, np.ndarray] = {}
        peak[mode] = _peak_growth_mib(
            lambda est=est, out=out: out.setdefault("d", est.predict(images))
        )
        depth[mode] = out["d"]
        estimators[mode] = est

    times: dict[str, list[float]] = {m: [] for m in modes}
    for _ in range(rounds):
        for mode in modes:
            t = time.perf_counter()
            estimators[mode].predict(images)
            times[mode].append(time.perf_counter() - t)

    ref_ms = 1000 * statistics.median(times[modes[0]])
    ref = depth[modes[0]]
    rows = []
    for mode in modes:
        ms = 1000 * statistics.median(times[mode])
        rel = np.abs(depth[mode] - ref) / ref
        rows.append(
            Row(
                mode, first[mode], ms, ref_ms / ms, 1000 * batch / ms, peak[mode],
                float(rel.mean()), float(np.quantile(rel, 0.99)), float(rel.max()),
            )
        )  # fmt: skip
    return rows


def _copy(net: nn.Module) -> nn.Module:
    clone = depth_net_from_config(net.config)
    clone.load_state_dict(net.state_dict())
    return clone.eval()


def markdown(backbone: str, hw: tuple[int, int], batch: int, rows: list[Row]) -> str:
    lines = [
        f"**{backbone}, {hw[1]}x{hw[0]}, batch {batch}**",
        "",
        "| mode | ms / batch | speed-up | images / s | first call s | peak MiB | "
        "depth rel. err. mean / p99 / max |",
        "|---|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        err = "0 (reference)" if r.mode == rows[0].mode else (
            f"{r.rel_mean:.1e} / {r.rel_p99:.1e} / {r.rel_max:.1e}"
        )  # fmt: skip
        lines.append(
            f"| {r.mode} | {r.ms:.1f} | {r.ratio:.2f}x | {r.images_per_s:.1f} | {r.first_s:.1f} | "
            f"{r.peak_mib:.0f} | {err} |"
        )
    return "\n".join(lines) + "\n"


@dataclass
class InferBenchOptions:
    """The networks measured, the modes and rounds, and the images fed."""

    rounds: int = 5
    """timed rounds per mode"""
    threads: int | None = None
    """torch threads (default: torch's)"""
    compile: bool = True
    """the torch.compile modes (--no-compile: skip them)"""
    compile_all: bool = field(default=False, metadata={"action": "store_true"})
    """compile at every size (default: 640x192 only)"""
    backbones: list[str] = field(
        default_factory=lambda: ["resnet18", "hrnet18"], metadata={"nargs": "+"}
    )
    """the DepthNets' encoders"""
    checkpoint: Path | None = None
    """measure this checkpoint's (trained) network instead of random weights"""
    image: Path | None = None
    """an RGB image to feed (default: random)"""
    out: Path | None = None
    """also write the markdown here"""


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    (args,) = parse_dataclasses(parser, InferBenchOptions, argv=argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    header = (
        f"CPU: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"torch {torch.__version__}, {torch.get_num_threads()} threads, "
        f"load average at start {os.getloadavg()[0]:.2f}\n"
    )
    print(header)
    text = [header]
    image = None
    if args.image is not None:
        bgr = cv2.imread(str(args.image), cv2.IMREAD_COLOR)
        if bgr is None:
            parser.error(f"cannot read {args.image}")
        image = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if args.checkpoint is not None:
        trained = load_checkpoint(args.checkpoint).build_depth_net()
        nets = {f"{trained.config.backbone} ({args.checkpoint.name})": trained}
    else:
        torch.manual_seed(0)
        nets = {
            b: spread_weights_(build_depth_net(b), probe_size=(96, 320)) for b in args.backbones
        }
    for name, net in nets.items():
        for hw in SIZES:
            for batch in BATCHES:
                modes = [m for m in MODES if not MODES[m].compile]
                if args.compile and (args.compile_all or hw == SIZES[0]):
                    modes += [m for m in MODES if MODES[m].compile]
                rows = bench_config(net, hw, batch, modes, args.rounds, image)
                block = markdown(name, hw, batch, rows)
                print(block, flush=True)
                text.append(block)
    text.append(f"load average at end {os.getloadavg()[0]:.2f}\n")
    if args.out:
        args.out.write_text("\n".join(text))


if __name__ == "__main__":
    main()
