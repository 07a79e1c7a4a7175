"""``simdepth generate``: render a KITTI-raw-like sequence dataset with exact depth and poses.

The layout (``docs/dataset.md``) is spelled once, in ``depth.readers.sim``, whose path
functions this module writes with and whose ``SimDataset`` reads it. What is rendered is
planned in ``envs.plan`` (config, scenes, trajectories, calibration); the worker processes are
``envs.render_workers``; this module runs the job: chunks, the manifest, splits, resume.

Every file is written atomically. A frame is rendered from its pose alone, so ``--resume``
renders exactly the files that are missing and produces what a clean run would have.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import platform
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from depth.readers.sim import (
    sequence_dir,
    sequences_dir,
    split_file,
    split_line,
)
from envs.plan import FORMAT_VERSION, SPLITS, GenerateConfig
from envs.render_workers import render_chunk, worker_init, worker_state
from simdepth.io import atomic_write_json, atomic_write_text


def _chunks(cfg: GenerateConfig, seqs: list[int], workers: int) -> list[tuple[int, int, int]]:
    """Work units: whole sequences, split when there are fewer sequences than 2 x workers."""
    parts = max(1, math.ceil(2 * workers / max(1, len(seqs)))) if workers > 1 else 1
    size = math.ceil(cfg.frames / parts)
    return [(k, a, min(cfg.frames, a + size)) for k in seqs for a in range(0, cfg.frames, size)]


def estimate_bytes(cfg: GenerateConfig, n_seqs: int) -> int:
    per_view = cfg.height * cfg.width * (4 + 3 * 0.7) + 600  # depth npy + PNG (typical ratio)
    return int(n_seqs * cfg.frames * per_view * (2 if cfg.stereo else 1) + n_seqs * 3e6)


def _versions() -> dict:
    import cv2
    import mujoco

    try:
        from importlib.metadata import version

        simdepth = version("simdepth")
    except Exception:  # noqa: BLE001 - running from a source tree without install
        simdepth = "source"
    return {
        "simdepth": simdepth,
        "format": FORMAT_VERSION,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "python": platform.python_version(),
    }


def write_splits(cfg: GenerateConfig, out: Path) -> None:
    """Monodepth2-format split files of the sequences present in ``out``. Train and val list
    frames with both neighbours that are not static; test lists every frame of the test
    sequences (left camera)."""
    lines = {s: [] for s in SPLITS}
    sides = ("l", "r") if cfg.stereo else ("l",)
    for k, name in enumerate(cfg.sequence_names()):
        if not (sequence_dir(out, name) / "calib.json").exists():
            continue  # another shard's sequence
        split = cfg.split_of(k)
        if split == "test":
            lines["test"] += [split_line(name, i, "l") for i in range(cfg.frames)]
            continue
        static_file = sequence_dir(out, name) / "static_frames.txt"
        static = (
            {int(x) for x in static_file.read_text().split()} if static_file.exists() else set()
        )
        for i in range(1, cfg.frames - 1):
            if i not in static:
                lines[split] += [split_line(name, i, s) for s in sides]
    for s in SPLITS:
        atomic_write_text(split_file(out, s), "".join(lines[s]))


def parse_shard(text: str | None) -> tuple[int, int]:
    if not text:
        return 0, 1
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must look like i/N (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"--shard {text}: need 0 <= i < N")
    return i, n


def _clear_dataset(out: Path) -> None:
    """Delete the simdepth dataset in ``out`` for ``--overwrite``: the sequence folders its
    manifest lists, its split files, manifest and contact sheet, nothing else. A folder
    without a simdepth manifest is refused (``FileExistsError``): its files are not ours."""
    import json

    manifest_path = out / "manifest.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError):
        manifest = None
    if not isinstance(manifest, dict) or manifest.get("format") != "simdepth-sequences":
        raise FileExistsError(
            f"--overwrite: {out} is not a simdepth dataset (no simdepth manifest.json), and "
            "simdepth replaces only what it wrote; choose an empty or new --out"
        )
    for name in manifest.get("sequences", {}):
        seq = sequence_dir(out, str(name))
        if seq.is_dir() and seq.parent == sequences_dir(out):  # a plain name, not a path
            shutil.rmtree(seq)
    for split in SPLITS:
        split_file(out, split).unlink(missing_ok=True)
    for folder in (sequences_dir(out), split_file(out, "train").parent):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    (out / "contact_sheet.png").unlink(missing_ok=True)
    manifest_path.unlink()


def _prepare_out(cfg: GenerateConfig, out: Path, overwrite: bool, resume: bool) -> None:
    """Make ``out`` ready for the run: a non-empty folder is resumed (its manifest's config
    must be ``cfg``), cleared (``overwrite``) or refused; then created, and a resumed one rid
    of the temporary files of writes a kill interrupted."""
    manifest_path = out / "manifest.json"
    if out.exists() and any(out.iterdir()):
        if resume:
            if not manifest_path.exists():
                raise FileExistsError(
                    f"{out} has no manifest.json: it is not a simdepth dataset to resume"
                )
            import json

            old = json.loads(manifest_path.read_text())
            # Options added after a dataset was made had their default value then.
            old_cfg = {**asdict(GenerateConfig()), **old.get("config", {})}
            if old_cfg != asdict(cfg):
                diff = {
                    k: (old_cfg.get(k), v) for k, v in asdict(cfg).items() if old_cfg.get(k) != v
                }
                raise ValueError(
                    f"--resume with a different config than {manifest_path}: "
                    + ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in diff.items())
                )
        elif overwrite:
            _clear_dataset(out)
        else:
            raise FileExistsError(
                f"output folder {out} is not empty: pass --overwrite to replace it or --resume to continue"
            )
    out.mkdir(parents=True, exist_ok=True)
    if resume:  # temporary files of writes that a kill interrupted
        for tmp in out.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)


def _new_manifest(
    cfg: GenerateConfig, seqs: list[int], shard: tuple[int, int], held_out: tuple[int, int]
) -> dict:
    """The manifest of a run that renders sequences ``seqs`` (shard ``(i, N)``), none of them
    complete yet; ``held_out``: the val and test sequence counts (``cfg.held_out()``)."""
    val, test = held_out
    return {
        "format": "simdepth-sequences",
        "config": asdict(cfg),
        "shard": f"{shard[0]}/{shard[1]}",
        "sequences": {
            name: {
                "scene_seed": cfg.scene_seed(k),
                "split": cfg.split_of(k),
                "frames": cfg.frames,
                "complete": False,
            }
            for k, name in enumerate(cfg.sequence_names())
            if k in seqs
        },
        "splits": {"val_sequences": val, "test_sequences": test},
        "versions": _versions(),
        "complete": False,
    }


def _render(cfg: GenerateConfig, out: Path, chunks: list, workers: int, bar, done) -> None:
    """Render ``chunks`` in this process (one worker) or in a pool of spawned ones, advancing
    ``bar`` frame by frame and calling ``done`` with each chunk's result as it finishes. A
    full disk is reported as such, with ``--resume`` as the way on."""
    try:
        if workers == 1:
            worker_init(asdict(cfg), str(out), None)
            worker_state["bar"] = bar
            for c in chunks:
                done(render_chunk(*c))
        else:
            ctx = mp.get_context("spawn")
            queue = ctx.Queue()
            threads = max(1, (os.cpu_count() or 1) // workers)
            init_args = (asdict(cfg), str(out), queue, threads)
            with ctx.Pool(workers, initializer=worker_init, initargs=init_args) as pool:
                pending = [pool.apply_async(render_chunk, c) for c in chunks]
                while pending:
                    while not queue.empty():
                        bar.update(queue.get())
                    for r in [r for r in pending if r.ready()]:
                        pending.remove(r)
                        done(r.get())
                    time.sleep(0.05)
                while not queue.empty():
                    bar.update(queue.get())
    except OSError as err:
        if getattr(err, "errno", None) == 28:
            raise OSError(
                f"disk full while writing {out}: free space, then run again with --resume"
            ) from err
        raise
    finally:
        bar.close()
        worker_state.clear()


def generate(
    cfg: GenerateConfig,
    out: str | Path,
    workers: int = 1,
    shard: str | None = None,
    overwrite: bool = False,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Render the dataset of ``cfg`` into ``out``; returns the manifest.

    Raises ``ValueError`` for bad arguments, ``FileExistsError`` for a non-empty ``out``
    without ``overwrite``/``resume``, and ``OSError`` when the disk is too small."""
    from tqdm import tqdm

    cfg.validate()
    held_out = cfg.held_out()
    shard_i, shard_n = parse_shard(shard)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if overwrite and resume:
        raise ValueError("use either --overwrite or --resume, not both")
    out = Path(out)
    manifest_path = out / "manifest.json"
    _prepare_out(cfg, out, overwrite, resume)
    seqs = [k for k in range(cfg.sequences) if k % shard_n == shard_i]
    need = estimate_bytes(cfg, len(seqs))
    free = shutil.disk_usage(out).free
    if free < need:
        raise OSError(
            f"not enough disk space in {out}: about {need / 1e9:.2f} GB needed, "
            f"{free / 1e9:.2f} GB free; free some space or generate fewer/smaller frames"
        )

    # A GL context must work before any worker starts.
    from envs.gl import gl_context_class

    gl_context_class()
    manifest = _new_manifest(cfg, seqs, (shard_i, shard_n), held_out)
    atomic_write_json(manifest_path, manifest)
    chunks = _chunks(cfg, seqs, workers)
    total = len(seqs) * cfg.frames
    t0 = time.perf_counter()
    rendered = 0
    bar = tqdm(
        total=total,
        unit="frame",
        desc=f"generate {cfg.scene}",
        disable=not progress,
        dynamic_ncols=True,
    )
    remaining = {k: sum(1 for c in chunks if c[0] == k) for k in seqs}

    def done(result):
        nonlocal rendered
        k, n_rendered, _ = result
        rendered += n_rendered
        remaining[k] -= 1
        if remaining[k] == 0:
            manifest["sequences"][cfg.sequence_names()[k]]["complete"] = True
            atomic_write_json(manifest_path, manifest)

    _render(cfg, out, chunks, workers, bar, done)
    write_splits(cfg, out)
    manifest["complete"] = all(s["complete"] for s in manifest["sequences"].values())
    manifest["seconds"] = round(time.perf_counter() - t0, 2)
    manifest["frames_rendered"] = rendered
    atomic_write_json(manifest_path, manifest)
    return manifest


# ------------------------------------------------------------------------------------------
# CLI


@dataclass
class GenerateRun:
    """How ``simdepth generate`` runs (what it renders is :class:`~envs.plan.GenerateConfig`)."""

    out: str
    """output folder"""
    workers: int = 1
    """worker processes"""
    shard: str | None = None
    """generate only part i of N of the run, as i/N"""
    overwrite: bool = False
    """replace an existing dataset in --out (simdepth's own files only)"""
    resume: bool = False
    """continue an interrupted run in --out"""
    progress: bool = True
    """progress bar"""


def add_arguments(p) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, GenerateConfig)
    add_dataclass_arguments(p, GenerateRun)


def run(args) -> int:
    from simdepth.errors import UserError
    from simdepth.options import dataclass_from_args

    cfg = dataclass_from_args(GenerateConfig, args)
    try:
        manifest = generate(
            cfg,
            args.out,
            workers=args.workers,
            shard=args.shard,
            overwrite=args.overwrite,
            resume=args.resume,
            progress=args.progress,
        )
    except ValueError as err:  # a config that cannot be rendered
        raise UserError(str(err)) from None
    n = sum(1 for s in manifest["sequences"].values() if s["complete"])
    print(
        f"wrote {n} sequences x {cfg.frames} frames to {args.out} in {manifest['seconds']:.1f} s "
        f"({manifest['frames_rendered']} frames rendered)",
        file=sys.stderr,
    )
    return 0


__all__ = ["GenerateConfig", "add_arguments", "generate", "run"]
