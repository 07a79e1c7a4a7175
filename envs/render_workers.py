"""The worker side of ``simdepth generate``: processes that render chunks of frames
(:func:`render_chunk`) and report progress to the main side through a queue; each ends with
the process that started it."""

from __future__ import annotations

import os
import time
from pathlib import Path

from depth.readers.sim import (
    depth_file,
    image_file,
    sequence_dir,
)
from envs.plan import GenerateConfig, plan_sequence, set_rig, write_sequence_metadata
from simdepth.io import atomic_write_npy, atomic_write_png


def _frame_files(seq_dir: Path, i: int, stereo: bool) -> list[Path]:
    sides = ("02", "03") if stereo else ("02",)
    return [
        p
        for s in sides
        for p in (
            image_file(seq_dir, s, i),
            depth_file(seq_dir, s, i),
        )
    ]


worker_state: dict = {}


def _parent_death_signal(signum: int) -> bool:
    """Ask Linux to send ``signum`` to this process when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``); False where there is no such call."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        return libc.prctl(1, int(signum)) == 0
    except (OSError, AttributeError):  # not glibc Linux
        return False


def _exit_with_parent() -> None:
    """Make this worker process end when the process that started it dies (a SIGKILL of
    ``generate`` would otherwise leave its workers rendering): Linux's parent-death signal,
    and elsewhere a thread that watches the parent's pid."""
    import signal
    import threading

    parent = os.getppid()
    if _parent_death_signal(signal.SIGTERM) and os.getppid() == parent:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def worker_init(cfg_dict: dict, out: str, queue, render_threads: int | None = None) -> None:
    if queue is not None:  # a pool worker, not the in-process single worker
        _exit_with_parent()
    if render_threads:
        # Mesa's llvmpipe rasterises with one thread per core by default; with one process
        # per core, extra threads only contend.
        os.environ["LP_NUM_THREADS"] = str(render_threads)
    import envs  # noqa: F401 - sets MUJOCO_GL

    worker_state.update(
        cfg=GenerateConfig(**cfg_dict), out=Path(out), queue=queue, plan=None, renderer=None
    )


def render_chunk(k: int, start: int, stop: int) -> tuple[int, int, int]:
    """Render frames ``start:stop`` of sequence ``k`` that are not on disk yet.

    Returns ``(k, rendered, skipped)``. Runs in a worker (or in-process with one worker)."""
    import mujoco

    from envs.camera import CameraRenderer

    st = worker_state
    cfg, out = st["cfg"], st["out"]
    seq_dir = sequence_dir(out, cfg.sequence_names()[k])
    todo = [
        i
        for i in range(start, stop)
        if not all(p.exists() for p in _frame_files(seq_dir, i, cfg.stereo))
    ]
    meta_missing = start == 0 and not (seq_dir / "scene" / "scene.xml").exists()
    if not todo and not meta_missing:
        _progress(stop - start)
        return k, 0, stop - start
    plan = st["plan"]
    if plan is None or plan.name != cfg.sequence_names()[k]:
        if st["renderer"] is not None:
            st["renderer"].close()
        plan = plan_sequence(cfg, k)
        st["plan"] = plan
        st["renderer"] = CameraRenderer(plan.scene.model, cfg.height, cfg.width)
        st["data"] = mujoco.MjData(plan.scene.model)
    if start == 0:
        write_sequence_metadata(cfg, plan, seq_dir)
    renderer, data = st["renderer"], st["data"]
    cams = [("cam2", "02"), ("cam3", "03")] if cfg.stereo else [("cam2", "02")]
    _progress(stop - start - len(todo))
    for i in todo:
        set_rig(plan.scene.model, data, plan.trajectory, i)
        for cam, side in cams:
            frame = renderer.render(data, cam)
            atomic_write_png(image_file(seq_dir, side, i), frame.rgb)
            atomic_write_npy(depth_file(seq_dir, side, i), frame.depth)
        _progress(1)
    return k, len(todo), stop - start - len(todo)


def _progress(n: int) -> None:
    q = worker_state.get("queue")
    if q is not None and n:
        q.put(n)
    elif "bar" in worker_state and n:
        worker_state["bar"].update(n)
