"""PointNav throughput: the raw environment, PredictedDepth per environment, and the batched
wrapper at 1, 4 and 8 environments (sync and subprocess vector envs).

    python benchmarks/bench_env.py [--scene indoor] [--steps 40] [--envs 1 4 8]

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
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym  # noqa: E402
import torch  # noqa: E402

import envs  # noqa: E402, F401  (registers the ids)
from depth.checkpoint import save_checkpoint  # noqa: E402
from depth.estimator import DepthEstimator  # noqa: E402
from depth.networks import build_depth_net  # noqa: E402
from envs.wrappers import PredictedDepth, PredictedDepthVector  # noqa: E402


def _env_kwargs(a: argparse.Namespace) -> dict:
    return dict(height=a.height, width=a.width, scene_seeds=(0,), max_episode_steps=10_000)


def _env_id(a: argparse.Namespace) -> str:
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

    def __init__(self, env_id: str, kwargs: dict, ckpt: str | None, threads: int) -> None:
        self.env_id, self.kwargs, self.ckpt, self.threads = env_id, kwargs, ckpt, threads

    def __call__(self) -> gym.Env:
        torch.set_num_threads(self.threads)
        env = gym.make(self.env_id, **self.kwargs)
        return env if self.ckpt is None else PredictedDepth(env, self.ckpt)


def main() -> None:
    p = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    p.add_argument("--scene", default="indoor", choices=["indoor", "street"])
    p.add_argument("--steps", type=int, default=40, help="timed steps per measurement")
    p.add_argument("--envs", type=int, nargs="+", default=[1, 4, 8])
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--no-async", action="store_true", help="skip the subprocess measurements")
    p.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch threads per process (more fight the software GL renderer, see docs)",
    )
    a = p.parse_args()
    env_id, kw = _env_id(a), _env_kwargs(a)
    threads = a.threads
    torch.set_num_threads(threads)
    print(
        f"{env_id} at {a.height}x{a.width}, {os.cpu_count()} CPUs, torch threads {threads}, "
        f"MUJOCO_GL={os.environ['MUJOCO_GL']}"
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
        est = DepthEstimator.from_checkpoint(ckpt)
        raw = _single_rate(gym.make(env_id, **kw), a.steps)
        print(f"(a) raw env                        : {raw:7.1f} steps/s")
        wrapped = _single_rate(PredictedDepth(gym.make(env_id, **kw), est), a.steps)
        print(
            f"(b) PredictedDepth, 1 env          : {wrapped:7.1f} steps/s  ({wrapped / raw:.2f} of raw)"
        )
        kinds = [("sync", gym.vector.SyncVectorEnv)]
        if not a.no_async:
            # Forked workers inherit this process's EGL state and hang: spawn them.
            kinds.append(
                ("subprocess", functools.partial(gym.vector.AsyncVectorEnv, context="spawn"))
            )
        for n in a.envs:
            for name, cls in kinds:
                per_threads = threads
                per = _vector_rate(
                    cls([_PerEnvFactory(env_id, kw, ckpt, per_threads) for _ in range(n)]),
                    max(6, a.steps // n),
                )
                batched = _vector_rate(
                    PredictedDepthVector(
                        cls([_PerEnvFactory(env_id, kw, None, per_threads) for _ in range(n)]), est
                    ),
                    max(6, a.steps // n),
                )
                print(
                    f"n={n} {name:10s} per-env {per:7.1f} steps/s | batched {batched:7.1f} "
                    f"steps/s | batched/per-env {batched / per:5.2f}"
                )


if __name__ == "__main__":
    main()
