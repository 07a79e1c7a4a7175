"""Training-step speed: the default BDEdepth step against the float32 eager step, in one process.

    python -m benchmarks.bench_train [--sizes 96x320 192x640] [--steps 3] [--rounds 3]
        [--batch 4] [--threads 2] [--preset bdedepth]

A training step is what ``train-depth`` does per batch: the objective (every view through the
DepthNet, PoseNet, warps, the three losses), backward and the AdamW update; data loading is
left out (one fixed batch of generated street frames, the loader runs in other processes).
Each configuration below gets its own networks and optimizer; the configurations take turns
for ``--rounds`` rounds of ``--steps`` timed steps each (after one warm-up step), so that a
machine whose speed drifts treats them alike, and the fastest round of each is compared.
Peak memory is measured apart, one configuration per child process (its peak RSS over a step).

| configuration        | views (DepthNet passes) | precision          | layout        | AdamW   | kernels |
|----------------------|-------------------------|--------------------|---------------|---------|---------|
| ``fp32 eager joint`` | one concatenated pass   | float32            | NCHW          | foreach | native  |
| ``fp32 per-view``    | one pass per view       | float32            | NCHW          | foreach | native  |
| ``bf16 per-view``    | one pass per view       | bf16 autocast      | NCHW          | foreach | native  |
| ``default native``   | one pass per view       | ``auto``           | channels-last | fused   | native  |
| ``default``          | one pass per view       | ``auto``           | channels-last | fused   | ours    |
| ``fast fp32``        | one pass per view       | float32            | channels-last | fused   | ours    |
| ``fast bf16``        | one pass per view       | bf16 autocast      | channels-last | fused   | ours    |
| ``bf16-encoder``     | one pass per view       | bf16, fp32 decoder | channels-last | fused   | ours    |

``fp32 eager joint`` is the project's step before issue 11 (the baseline of the ratios);
``default`` is what ``train-depth`` runs with its default options: ``--precision auto`` is
bf16 autocast with the grid decoder on a CPU with native bf16 (AMX or AVX512-BF16) and float32
elsewhere (``depth.hardware``); the first lines printed say which this machine is. Kernels: ``native`` is
``nn.PReLU`` and SSIM's 3x3 means by ``F.avg_pool2d``, as before issue 11; ``ours`` is
``depth.networks.blocks.PReLU`` (a two-pass backward) and ``depth.losses.box_mean3``
(shifted sums): the same values and gradients, faster on this CPU. Targets (issue 11): default
/ baseline >= 2.2 at 320x96 and >= 1.5 at 640x192; per-view / joint within 10 %.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from simdepth.options import add_dataclass_arguments, dataclass_from_args

os.environ.setdefault("MUJOCO_GL", "egl")
REPO = Path(__file__).resolve().parents[1]

# name -> (views_forward, precision, channels_last, fused AdamW, native kernels); "auto" is
# train-depth's default precision on this machine (bf16 only where it is native).
CONFIGS = {
    "fp32 eager joint": ("joint", "fp32", False, False, True),
    "fp32 per-view": ("separate", "fp32", False, False, True),
    "bf16 per-view": ("separate", "bf16", False, False, True),
    "default native": ("separate", "auto", True, True, True),
    "default": ("separate", "auto", True, True, False),
    "fast fp32": ("separate", "fp32", True, True, False),
    "fast bf16": ("separate", "bf16", True, True, False),
    "bf16-encoder": ("separate", "bf16-encoder", True, True, False),
}
BASELINE = "fp32 eager joint"


@dataclass
class StepOptions:
    """The training step measured (this benchmark's and ``bench_train_ceiling``'s)."""

    batch: int = 4
    """images per step"""
    threads: int = 2
    """torch threads"""
    preset: str = field(default="bdedepth", metadata={"choices": ("bdedepth", "monodepth2")})
    """train-depth's preset"""
    mode: str = field(default="M", metadata={"choices": ("M", "MS")})
    """M (monocular) or MS (with the stereo partner)"""


@dataclass
class TrainBenchOptions(StepOptions):
    """The sizes and configurations timed, and for how long."""

    sizes: list[str] = field(default_factory=lambda: ["96x320", "192x640"], metadata={"nargs": "+"})
    """HxW"""
    steps: int = 3
    """timed steps per round"""
    rounds: int = 3
    """rounds, the configurations taking turns (the fastest counts)"""
    configs: list[str] = field(
        default_factory=lambda: list(CONFIGS), metadata={"nargs": "+", "choices": list(CONFIGS)}
    )
    """the configurations timed (the baseline always)"""
    memory: bool = True
    """the peak-memory processes (--no-memory: skip them)"""


def fixed_batch(data: Path, h: int, w: int, batch: int, mode: str) -> dict:
    """``batch`` training items of the generated street data, collated."""
    from depth.data import SimTripletDataset, collate

    frame_ids = (0, -1, 1, "s") if mode == "MS" else (0, -1, 1)
    ds = SimTripletDataset(data, "train", h, w, frame_ids=frame_ids, train=True)
    return collate([ds[i] for i in range(batch)])


def street_batch(data: Path, h: int, w: int, batch: int, mode: str) -> dict:
    """A street sequence generated into ``data`` (8 stereo frames at ``h`` x ``w``) and
    ``batch`` training items of it, collated."""
    from envs.generate import GenerateConfig, generate

    generate(
        GenerateConfig(
            scene="street", sequences=1, frames=8, height=h, width=w, stereo=True,
            val_sequences=0, test_sequences=0,
        ),
        data,
        workers=1,
        progress=False,
    )  # fmt: skip
    return fixed_batch(data, h, w, batch, mode)


@contextlib.contextmanager
def native_kernels(on: bool):
    """SSIM's 3x3 means by ``F.avg_pool2d`` while ``on`` (the step before issue 11)."""
    import torch.nn.functional as F

    from depth import losses

    fast = losses.box_mean3
    if on:
        losses.box_mean3 = lambda x: F.avg_pool2d(x, 3, 1)
    try:
        yield
    finally:
        losses.box_mean3 = fast


def with_native_prelu(net):
    """``net`` with each ``depth.networks.blocks.PReLU`` replaced by an ``nn.PReLU`` of the same
    slope."""
    from torch import nn

    from depth.networks.blocks import PReLU

    for module in list(net.modules()):
        for key, child in module.named_children():
            if isinstance(child, PReLU):
                native = nn.PReLU()
                native.weight.data.copy_(child.weight.data)
                setattr(module, key, native)
    return net


def make_step(name: str, preset: str, batch: dict):
    """A closure running one training step of configuration ``name``."""
    import torch

    from depth.networks import PoseNet, build_depth_net
    from depth.objective import BDEdepthObjective
    from depth.train import TrainConfig, objective_config, step_generator

    views, precision, channels_last, fused, native = CONFIGS[name]
    cfg = TrainConfig(data="unused", out="unused", preset=preset, views_forward=views)
    if precision == "auto":
        precision = cfg.precision
    torch.manual_seed(0)
    depth_net = build_depth_net(cfg.backbone, cfg.decoder, cfg.full_scale)
    if native:
        depth_net = with_native_prelu(depth_net)
    pose_net = PoseNet()
    if channels_last:
        depth_net = depth_net.to(memory_format=torch.channels_last)
        pose_net = pose_net.to(memory_format=torch.channels_last)
    params = list(depth_net.parameters()) + list(pose_net.parameters())
    opt = torch.optim.AdamW(params, lr=1e-4, fused=fused or None, foreach=None if fused else True)
    objective = BDEdepthObjective(depth_net, pose_net, objective_config(cfg))
    depth_net.float32_decoder = precision == "bf16-encoder"
    autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision != "fp32")
    counter = [0]

    def step() -> None:
        with native_kernels(native), autocast:
            loss = objective(batch, step_generator(cfg, counter[0], 0))["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        counter[0] += 1

    return step


def peak_memory(spec: dict) -> float:
    """Peak RSS (GB) of a child process that runs two steps of one configuration."""
    r = subprocess.run(
        [sys.executable, "-m", "benchmarks.bench_train", "--memory-of", json.dumps(spec)],
        capture_output=True,
        text=True,
        check=True,
        cwd=REPO,
    )
    return float(r.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_dataclass_arguments(p, TrainBenchOptions)
    # Not an option for users: the child process of peak_memory, one configuration's steps.
    p.add_argument("--memory-of", default=None, help=argparse.SUPPRESS)
    parsed = p.parse_args(argv)
    a = dataclass_from_args(TrainBenchOptions, parsed)

    import torch

    torch.set_num_threads(a.threads)
    if parsed.memory_of:
        spec = json.loads(parsed.memory_of)
        step = make_step(
            spec["name"],
            spec["preset"],
            fixed_batch(Path(spec["data"]), spec["h"], spec["w"], spec["batch"], spec["mode"]),
        )
        step()
        step()
        # VmHWM, not getrusage's ru_maxrss: a process started by fork + exec inherits its
        # parent's ru_maxrss, while VmHWM belongs to the new address space.
        hwm = next(
            ln
            for ln in Path("/proc/self/status").read_text().splitlines()
            if ln.startswith("VmHWM")
        )
        print(int(hwm.split()[1]) / 1e6)
        return

    from depth.hardware import native_bf16
    from depth.train import TrainConfig

    names = [BASELINE] + [n for n in a.configs if n != BASELINE]
    auto = TrainConfig(data="unused", out="unused", preset=a.preset).precision
    print(f"torch {torch.__version__}, {a.threads} threads, batch {a.batch}, {a.preset} {a.mode}")
    print(f"native bf16 on this CPU: {'yes' if native_bf16('cpu') else 'no'}; default = {auto}")
    with tempfile.TemporaryDirectory() as tmp:
        for size in a.sizes:
            h, w = (int(v) for v in size.split("x"))
            data = Path(tmp) / size
            batch = street_batch(data, h, w, a.batch, a.mode)
            steps = {n: make_step(n, a.preset, batch) for n in names}
            for step in steps.values():
                step()  # warm-up: allocator, oneDNN kernels
            best = {n: float("inf") for n in names}
            for _ in range(a.rounds):
                for n in names:
                    t0 = time.perf_counter()
                    for _ in range(a.steps):
                        steps[n]()
                    best[n] = min(best[n], (time.perf_counter() - t0) / a.steps)
            del steps
            print(f"\n{w}x{h}")
            for n in names:
                mem = ""
                if a.memory:
                    spec = dict(name=n, preset=a.preset, data=str(data), h=h, w=w,
                                batch=a.batch, mode=a.mode)  # fmt: skip
                    mem = f", peak RSS {peak_memory(spec):.2f} GB"
                print(
                    f"  {n:18s} {best[n]:6.3f} s/step  {a.batch / best[n]:5.2f} samples/s  "
                    f"x{best[BASELINE] / best[n]:.2f} vs {BASELINE}{mem}",
                    flush=True,
                )
            if "fp32 per-view" in best:
                print(
                    f"  per-view / joint step time (fp32): "
                    f"{best['fp32 per-view'] / best[BASELINE]:.2f}"
                )


if __name__ == "__main__":
    main()
