"""How far the training step is from what this CPU can do: the convolutions' share of a step,
the rate they run at against the CPU's dense matrix-multiply rate, and the largest ratio to
the float32 eager step that faster kernels could give on this machine.

    python -m benchmarks.bench_train_ceiling [--size 96x320] [--batch 4] [--threads 2]
        [--configs "fp32 eager joint" default]

For each configuration of ``bench_train.py`` named (same networks, batch and step) it counts the
floating-point operations of every convolution in one step (forward: 2 x output elements x
input channels x kernel area; backward: twice that, less the input gradient of convolutions
whose input needs none, such as the first layer on the images), profiles one step with the
torch profiler (after two warm-up steps), and prints the time spent in convolution kernels
(``mkldnn_convolution`` and ``convolution_backward``), their share of the step, and their
rate. The reference rate is a 2048^3 matrix product in bf16 and in float32 with the same
threads: oneDNN's convolutions rarely beat it on a CPU.

The bounds printed for the default step: with its convolutions at the full bf16 matmul rate
and everything else as it is now; and with the convolutions at that rate and everything else
free (the ratio no kernel work on the rest can pass). ``--shapes`` also times each distinct
convolution of the default step on its own, in bf16 and float32, channels-last and NCHW. Profiled times carry the profiler's
overhead (a few per cent, most on the many small operations), so the shares are close, not
exact; ``bench_train.py`` is the benchmark of record for step times.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from benchmarks.bench_train import BASELINE, CONFIGS, StepOptions, make_step, street_batch
from simdepth.options import parse_dataclasses

CONV_OPS = ("aten::mkldnn_convolution", "aten::convolution_backward")


@dataclass
class CeilingOptions(StepOptions):
    """The size and configurations profiled."""

    size: str = "96x320"
    """HxW"""
    configs: list[str] = field(
        default_factory=lambda: [BASELINE, "default"],
        metadata={"nargs": "+", "choices": list(CONFIGS)},
    )
    """the configurations profiled (the baseline always)"""
    shapes: bool = field(default=False, metadata={"action": "store_true"})
    """also time each distinct convolution of the step alone"""


def matmul_rate(dtype, n: int = 2048, reps: int = 5) -> float:
    """GFLOP/s of an ``n`` x ``n`` by ``n`` x ``n`` product, the best of ``reps``."""
    import torch

    a = torch.randn(n, n).to(dtype)
    b = torch.randn(n, n).to(dtype)
    a @ b
    best = float("inf")
    for _ in range(reps):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9


def conv_calls(step) -> list[tuple[tuple, float]]:
    """Every convolution of one run of ``step``, recorded by a global forward hook: its key
    (input shape, out channels, kernel, stride, padding, groups, input needs a gradient) and its
    floating-point operations, forward and backward (the weight gradient always, the input
    gradient only where it is needed)."""
    from torch import nn
    from torch.nn.modules.module import register_module_forward_hook

    calls: list[tuple[tuple, float]] = []

    def record(module, inputs, output) -> None:
        if not isinstance(module, nn.Conv2d):
            return
        x = inputs[0]
        kh, kw = module.kernel_size
        fwd = 2.0 * output.numel() * (module.in_channels // module.groups) * kh * kw
        key = (tuple(x.shape), module.out_channels, module.kernel_size, module.stride,
               module.padding, module.groups, x.requires_grad)  # fmt: skip
        calls.append((key, fwd * (3 if x.requires_grad else 2)))

    handle = register_module_forward_hook(record)
    try:
        step()
    finally:
        handle.remove()
    return calls


def conv_flops(step) -> float:
    """Floating-point operations of the convolutions in one run of ``step``."""
    return sum(flops for _, flops in conv_calls(step))


def time_conv(key: tuple, dtype, channels_last: bool, reps: int = 15) -> float:
    """Seconds of one forward and backward of the convolution ``key`` (best of ``reps``)."""
    import torch
    import torch.nn.functional as F

    shape, out_channels, kernel, stride, padding, groups, needs_grad = key
    fmt = torch.channels_last if channels_last else torch.contiguous_format
    x = torch.randn(shape).to(dtype).contiguous(memory_format=fmt).requires_grad_(needs_grad)
    w = torch.randn(out_channels, shape[1] // groups, *kernel).to(dtype)
    w = w.contiguous(memory_format=fmt).requires_grad_()
    best = float("inf")
    for _ in range(reps + 1):
        t0 = time.perf_counter()
        y = F.conv2d(x, w, None, stride, padding, 1, groups)
        y.backward(torch.ones_like(y))
        best = min(best, time.perf_counter() - t0)
    return best


def print_shapes(calls: list[tuple[tuple, float]]) -> None:
    """Each distinct convolution of ``calls`` (:func:`conv_calls`): calls a step and its rate
    alone in the four layout x precision choices."""
    import torch

    choices = [(torch.bfloat16, True), (torch.bfloat16, False),
               (torch.float32, True), (torch.float32, False)]  # fmt: skip
    distinct: dict[tuple, tuple[int, float]] = {}
    for key, flops in calls:
        n, _ = distinct.get(key, (0, flops))
        distinct[key] = (n + 1, flops)
    print("\nconvolutions of the default step alone (forward + backward), GFLOP/s:")
    print(
        "  input (N, C, H, W) -> C_out, kernel, stride | calls | bf16 CL, bf16 NCHW, fp32 CL, fp32 NCHW"
    )
    for key, (n, flops) in sorted(distinct.items(), key=lambda kv: -kv[1][0]):
        shape, out_channels, kernel, stride = key[:4]
        rates = [flops / time_conv(key, dt, cl) / 1e9 for dt, cl in choices]
        print(
            f"  {str(shape):18s} -> {out_channels:3d}, {kernel[0]}x{kernel[1]}, /{stride[0]} | "
            f"{n:3d} | " + ", ".join(f"{r:5.0f}" for r in rates),
            flush=True,
        )


def profile_step(step) -> tuple[float, float]:
    """(seconds in convolution kernels, seconds in all operations) of one profiled step."""
    from torch.profiler import ProfilerActivity, profile

    with profile(activities=[ProfilerActivity.CPU]) as prof:
        step()
    events = prof.key_averages()
    conv = sum(e.self_cpu_time_total for e in events if e.key in CONV_OPS)
    total = sum(e.self_cpu_time_total for e in events)
    return conv / 1e6, total / 1e6


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    (a,) = parse_dataclasses(p, CeilingOptions, argv=argv)

    import torch

    from depth.hardware import native_bf16
    from depth.train import TrainConfig

    torch.set_num_threads(a.threads)
    h, w = (int(v) for v in a.size.split("x"))
    names = [BASELINE] + [n for n in a.configs if n != BASELINE]
    auto = TrainConfig(data="unused", out="unused", preset=a.preset).precision
    rates = {"bf16": matmul_rate(torch.bfloat16), "fp32": matmul_rate(torch.float32)}
    print(f"torch {torch.__version__}, {a.threads} threads, batch {a.batch}, {a.preset} {a.mode}")
    print(f"native bf16 on this CPU: {'yes' if native_bf16('cpu') else 'no'}; default = {auto}")
    print(
        f"2048^3 matmul: bf16 {rates['bf16']:.0f} GFLOP/s, float32 {rates['fp32']:.0f} GFLOP/s "
        f"(x{rates['bf16'] / rates['fp32']:.2f})"
    )
    with tempfile.TemporaryDirectory() as tmp:
        batch = street_batch(Path(tmp) / a.size, h, w, a.batch, a.mode)
        rows, calls = {}, {}
        for name in names:
            step = make_step(name, a.preset, batch)
            step()  # warm-up: allocator, oneDNN kernels
            calls[name] = conv_calls(step)
            flops = sum(f for _, f in calls[name])
            conv_s, total_s = profile_step(step)
            precision = auto if CONFIGS[name][1] == "auto" else CONFIGS[name][1]
            rate = rates["fp32" if precision == "fp32" else "bf16"]
            rows[name] = (flops, conv_s, total_s)
            print(
                f"\n{name} ({w}x{h}): step {total_s:.3f} s profiled, convolutions "
                f"{conv_s:.3f} s ({100 * conv_s / total_s:.0f} %), {flops / 1e9:.0f} GFLOP, "
                f"{flops / conv_s / 1e9:.0f} GFLOP/s = {100 * flops / conv_s / 1e9 / rate:.0f} % "
                f"of the {precision} matmul rate",
                flush=True,
            )
        if a.shapes and "default" in calls:
            print_shapes(calls["default"])
    base_total = rows[BASELINE][2]
    for name in names:
        if name == BASELINE:
            continue
        flops, conv_s, total_s = rows[name]
        best_conv = flops / (rates["bf16"] * 1e9)
        print(
            f"\n{name} / {BASELINE}: x{base_total / total_s:.2f} now (profiled); with its "
            f"convolutions at the bf16 matmul rate x{base_total / (best_conv + total_s - conv_s):.2f}"
            f", and with everything else free as well x{base_total / best_conv:.2f}"
        )


if __name__ == "__main__":
    main()
