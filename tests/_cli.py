"""The one way tests run the ``simdepth`` command line in a child process."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SIMDEPTH = [sys.executable, "-m", "simdepth"]


def cli_env(**extra: str) -> dict[str, str]:
    """The child's environment: head-less GL and one OpenMP thread (see ``one_torch_thread``)."""
    return {
        **os.environ,
        "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
        "OMP_NUM_THREADS": "1",
        **extra,
    }


def run_cli(
    *args, cwd: str | Path = REPO, timeout: float = 300, **env_extra: str
) -> subprocess.CompletedProcess:
    """``simdepth ARGS...`` to completion, its output captured as text."""
    return subprocess.run(
        [*SIMDEPTH, *map(str, args)],
        cwd=cwd,
        env=cli_env(**env_extra),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def start_cli(*args, cwd: str | Path = REPO, **env_extra: str) -> subprocess.Popen:
    """``simdepth ARGS...`` started in the background, its output discarded (to be killed)."""
    return subprocess.Popen(
        [*SIMDEPTH, *map(str, args)],
        cwd=cwd,
        env=cli_env(**env_extra),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
