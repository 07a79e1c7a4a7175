"""What the machine computes fast: whether bfloat16 is native on a device.

bf16 autocast pays only where the hardware multiplies in bf16: on a CPU with AMX or AVX512-BF16
(recent Xeons) it is the largest part of the BDEdepth training step's speed-up, while on an
AVX-512 CPU without either, oneDNN emulates bf16 and the same step runs far *slower* than in
float32 (docs/benchmarks.md has both machines). ``train-depth --precision auto`` and
``FastPath.recommended()`` ask this module rather than assume one machine.
"""

from __future__ import annotations

import functools
from pathlib import Path

import torch

#: CPU flags (``/proc/cpuinfo``) of native bf16 arithmetic.
BF16_CPU_FLAGS = ("amx_bf16", "avx512_bf16")


def cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str]:
    """The CPU's feature flags from a Linux ``cpuinfo`` file (empty where there is none)."""
    try:
        text = Path(cpuinfo).read_text(encoding="utf-8", errors="replace")
    except OSError:
        return set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in ("flags", "Features"):
            return set(value.split())
    return set()


@functools.cache
def _cpu_has_native_bf16() -> bool:
    flags = cpu_flags()
    if flags:
        return any(f in flags for f in BF16_CPU_FLAGS)
    init_amx = getattr(torch._C._cpu, "_init_amx", None)  # not Linux: ask oneDNN's AMX init
    return bool(init_amx and init_amx())


def native_bf16(device: str | torch.device = "cpu") -> bool:
    """Whether ``device`` computes in bf16 natively (so bf16 autocast speeds it up)."""
    dev = torch.device(device)
    if dev.type == "cuda":
        try:
            return torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        except (AssertionError, RuntimeError):  # no usable CUDA: the device check says so
            return False
    if dev.type == "cpu":
        return _cpu_has_native_bf16()
    return False


def cpu_description(cpuinfo: str | Path = "/proc/cpuinfo") -> str:
    """The CPU's model name and the instruction sets that decide its speed paths, for printing
    beside a measured figure: e.g. ``"AMD EPYC (AVX-512, AVX512-BF16)"``."""
    try:
        text = Path(cpuinfo).read_text(encoding="utf-8", errors="replace")
    except OSError:
        text = ""
    name = next(
        (line.partition(":")[2].strip() for line in text.splitlines()
         if line.startswith("model name")),
        "unknown CPU",
    )  # fmt: skip
    flags = cpu_flags(cpuinfo)
    sets = [label for flag, label in (("amx_bf16", "AMX"), ("avx512f", "AVX-512"),
            ("avx512_bf16", "AVX512-BF16")) if flag in flags]  # fmt: skip
    if not sets:
        sets = ["AVX2 only, no native bf16"] if "avx2" in flags else []
    return f"{name} ({', '.join(sets)})" if sets else name
