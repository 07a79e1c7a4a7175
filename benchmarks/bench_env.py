"""PointNav throughput: the raw environment, PredictedDepth per environment, and the batched
wrapper at 1, 4 and 8 environments (sync and subprocess vector envs).

    python -m benchmarks.bench_env [--scene indoor] [--steps 40] [--envs 1 4 8]

Prints environment steps per second (summed over environments) for
  (a) the raw environment, one env;
  (b) PredictedDepth around one env (one forward pass per env per step);
  (c) n envs, each with its own PredictedDepth (n forward passes of one image per step), in a
      SyncVectorEnv and in an AsyncVectorEnv (inference in the worker processes);
  (d) PredictedDepthVector around the same vector env (one forward pass of n images),
and the ratio (d)/(c) per n and kind (target at 8 envs: >= 2). The estimator is an untrained
DepthNet of the paper's architecture (ResNet-18, grid decoder, full-scale branch): speed does
not depend on the weights.
"""

from __future__ import annotations

import argparse
import functools
import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
# Idle OpenMP threads sleep instead of spinning, so that torch threads in a process that also
# renders (software EGL) do not steal the renderer's cores between forward passes.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402

import envs  # noqa: E402, F401  (registers the ids)
from depth.checkpoint import save_checkpoint  # noqa: E402
from depth.estimator import DepthEstimator  # noqa: E402
from depth.networks import build_depth_net  # noqa: E402
from envs.wrappers import PredictedDepth, PredictedDepthVector  # noqa: E402
from simdepth.options import parse_dataclasses  # noqa: E402


@dataclass
class EnvBenchOptions:
    """The world, the environment counts and camera size, and the estimators' threads."""

    scene: str = field(default="indoor", metadata={"choices": ("indoor", "street")})
    """the world"""
    steps: int = 40
    """timed steps per measurement"""
    envs: list[int] = field(default_factory=lambda: [1, 4, 8], metadata={"nargs": "+"})
    """environment counts of (c) and (d)"""
    height: int = 96
    """camera height, pixels"""
    width: int = 320
    """camera width, pixels"""
    measure_async: bool = field(
        default=True, metadata={"flag": "--no-async", "action": "store_false"}
    )
    """skip the subprocess measurements"""
    threads: int = 1
    """torch threads of each per-env estimator (and of everything in (a)-(c))"""
    batched_threads: int | None = None
    """torch threads of the batched wrapper's forward pass (default: --threads)"""
    fast: bool = field(default=False, metadata={"action": "store_true"})
    """every estimator (per-env and batched) on the fast path: channels-last + bf16"""


def _env_kwargs(a: EnvBenchOptions) -> dict:
    return dict(height=a.height, width=a.width, scene_seeds=(0,), max_episode_steps=10_000)


def _env_id(a: EnvBenchOptions) -> str:
    return f"SimDepth/PointNav-{a.scene.capitalize()}-v0"


def _single_rate(env: gym.Env, steps: int) -> float:
    env.reset(seed=0)
    env.action_space.seed(0)
    for _ in range(3):  # warm-up
        env.step(env.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        if term or trunc:
            env.reset()
    rate = steps / (time.perf_counter() - t0)
    env.close()
    return rate


def _vector_rate(venv: gym.vector.VectorEnv, steps: int) -> float:
    venv.reset(seed=0)
    venv.action_space.seed(0)
    for _ in range(3):
        venv.step(venv.action_space.sample())
    t0 = time.perf_counter()
    for _ in range(steps):
        venv.step(venv.action_space.sample())
    rate = steps * venv.num_envs / (time.perf_counter() - t0)
    venv.close()
    return rate


class _PerEnvFactory:
    """Picklable env factory for the worker processes: each loads the checkpoint itself."""

    def __init__(
        self, env_id: str, kwargs: dict, ckpt: str | None, threads: int, fast: bool
    ) -> None:
        self.env_id, self.kwargs, self.ckpt = env_id, kwargs, ckpt
        self.threads, self.fast = threads, fast

    def __call__(self) -> gym.Env:
        torch.set_num_threads(self.threads)
        env = gym.make(self.env_id, **self.kwargs)
        if self.ckpt is None:
            return env
        return PredictedDepth(env, DepthEstimator.from_checkpoint(self.ckpt, fast=self.fast))


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    (a,) = parse_dataclasses(p, EnvBenchOptions, argv=argv)
    env_id, kw = _env_id(a), _env_kwargs(a)
    threads = a.threads
    batched_threads = a.batched_threads or threads
    torch.set_num_threads(threads)
    print(
        f"{env_id} at {a.height}x{a.width}, {os.cpu_count()} CPUs, torch threads {threads} "
        f"(batched: {batched_threads}), estimator {'bf16 + channels-last' if a.fast else 'fp32'}, "
        f"MUJOCO_GL={os.environ['MUJOCO_GL']}, OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        torch.manual_seed(0)
        ckpt = str(
            save_checkpoint(
                Path(tmp) / "bench.pth",
                build_depth_net("resnet18"),
                height=a.height,
                width=a.width,
                use_stereo=True,
            )
        )
        est = DepthEstimator.from_checkpoint(ckpt, fast=a.fast)
        raw = _single_rate(gym.make(env_id, **kw), a.steps)
        print(f"(a) raw env                        : {raw:7.1f} steps/s")
        wrapped = _single_rate(PredictedDepth(gym.make(env_id, **kw), est), a.steps)
        print(
            f"(b) PredictedDepth, 1 env          : {wrapped:7.1f} steps/s  ({wrapped / raw:.2f} of raw)"
        )
        kinds = [("sync", gym.vector.SyncVectorEnv)]
        if a.measure_async:
            # Forked workers inherit this process's EGL state and hang: spawn them.
            kinds.append(
                ("subprocess", functools.partial(gym.vector.AsyncVectorEnv, context="spawn"))
            )
        for n in a.envs:
            for name, cls in kinds:
                steps = max(6, a.steps // n)
                factories = [_PerEnvFactory(env_id, kw, ckpt, threads, a.fast) for _ in range(n)]
                per = _vector_rate(cls(factories), steps)
                bare = [_PerEnvFactory(env_id, kw, None, threads, a.fast) for _ in range(n)]
                batched = _vector_rate(
                    PredictedDepthVector(cls(bare), est, threads=batched_threads), steps
                )
                print(
                    f"n={n} {name:10s} per-env {per:7.1f} steps/s | batched {batched:7.1f} "
                    f"steps/s | batched/per-env {batched / per:5.2f}"
                )


if __name__ == "__main__":
    main()
