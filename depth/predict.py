"""``simdepth predict``: depth maps for images, folders of images, and videos.

For every input frame it writes ``<name>_depth.png`` (colourised inverse depth) and
``<name>_depth.npy`` (float32 depth, metres if the checkpoint is metric) under ``--out``:

* an image ``a/b.png``                -> ``OUT/b_depth.png``, ``OUT/b_depth.npy``
* a folder ``a/imgs/`` (its images and videos, not recursive) -> ``OUT/imgs/...``
* a video ``a/run.mp4``               -> ``OUT/run/000000_depth.png``, ... (one per frame)
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from depth.engine import ENGINE_CHOICES
from simdepth.errors import UserError
from simdepth.io import read_rgb

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm", ".m4v")


@dataclass
class PredictOptions:
    """The options of ``simdepth predict`` (beside its positional ``PATH``s)."""

    checkpoint: str = field(metadata={"aliases": ("--model",), "metavar": "CKPT"})
    """a simdepth or BDEdepth checkpoint file, or the name of a shipped model"""
    out: Path = Path("predictions")
    """output folder"""
    device: str = "cpu"
    """torch device, e.g. cpu or cuda"""
    backbone: str | None = field(default=None, metadata={"choices": ("resnet18", "hrnet18")})
    """require this backbone"""
    fast: bool = False
    """channels-last + bf16 autocast (see docs/benchmarks.md); on OpenVINO its bf16 precision"""
    engine: str = field(default="auto", metadata={"choices": ENGINE_CHOICES})
    """inference engine: auto (OpenVINO where the fast extra is installed, else torch), torch or openvino"""
    batch_size: int = 8
    """frames per forward pass"""
    npy: bool = True
    """write .npy depth"""
    png: bool = True
    """write colourised .png"""
    vmax: float | None = None
    """depth at the dark end of the colour scale; unset: each frame's farthest"""
    every: int = 1
    """for videos: use every n-th frame"""
    max_frames: int | None = None
    """for videos: stop after this many frames"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    parser.add_argument(
        "paths", nargs="+", type=Path, metavar="PATH", help="images, folders or videos"
    )
    add_dataclass_arguments(parser, PredictOptions)


# --------------------------------------------------------------------------------------------
# Inputs: (output stem, loader) pairs, resolved and checked before any network work.


def _read_image(path: Path) -> np.ndarray:
    try:
        return read_rgb(path)
    except FileNotFoundError:
        raise UserError(
            f"cannot read image {path} (missing, corrupt or unsupported format)"
        ) from None


def _video_frames(
    path: Path, every: int, max_frames: int | None
) -> Iterator[tuple[int, np.ndarray]]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        raise UserError(f"cannot open video {path}")
    try:
        index = kept = 0
        while max_frames is None or kept < max_frames:
            ok, bgr = cap.read()
            if not ok:
                break
            if index % every == 0:
                yield index, cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
                kept += 1
            index += 1
    finally:
        cap.release()
    if index == 0:
        raise UserError(f"video {path} has no readable frames")


def _resolve(paths: list[Path]) -> list[tuple[Path, Path]]:
    """``(input file, output folder relative to --out)`` for every file to process."""
    jobs: list[tuple[Path, Path]] = []
    for p in paths:
        if p.is_dir():
            files = sorted(
                f
                for f in p.iterdir()
                if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES + VIDEO_SUFFIXES
            )
            if not files:
                raise UserError(
                    f"folder {p} holds no images or videos "
                    f"({', '.join(IMAGE_SUFFIXES + VIDEO_SUFFIXES)})"
                )
            jobs += [(f, Path(p.resolve().name)) for f in files]
        elif p.is_file():
            if p.suffix.lower() not in IMAGE_SUFFIXES + VIDEO_SUFFIXES:
                raise UserError(f"{p}: not an image or video file by its extension")
            jobs.append((p, Path()))
        else:
            raise UserError(f"no such file or folder: {p}")
    return jobs


def _batched(
    items: Iterator[tuple[int, np.ndarray]], size: int
) -> Iterator[list[tuple[int, np.ndarray]]]:
    """Consecutive lists of up to ``size`` items, streaming (a video is never held whole)."""
    batch: list[tuple[int, np.ndarray]] = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


# --------------------------------------------------------------------------------------------


def _write(out_stem: Path, depth: np.ndarray, args: argparse.Namespace, written: set[Path]) -> None:
    from depth.colormap import colorize_depth
    from simdepth.io import atomic_write_npy, atomic_write_png

    if out_stem in written:
        raise UserError(
            f"two inputs would both write {out_stem}_depth.*; give them different names"
        )
    written.add(out_stem)
    # Atomic (a temporary file, then a rename): a killed run leaves no half-written file.
    if args.npy:
        atomic_write_npy(f"{out_stem}_depth.npy", depth.astype(np.float32))
    if args.png:
        atomic_write_png(f"{out_stem}_depth.png", colorize_depth(depth, vmax=args.vmax), 3)


def _check_names(jobs: list[tuple[Path, Path]]) -> None:
    """Refuse, before anything is written, two inputs whose outputs would share a name."""
    seen: dict[tuple[Path, bool], Path] = {}
    for src, rel in jobs:
        key = (rel / src.stem, src.suffix.lower() in IMAGE_SUFFIXES)
        if key in seen:
            raise UserError(
                f"{seen[key]} and {src} would both write {key[0]}_depth.* under --out: give "
                "them different names, or pass their folders (each folder's files go to a "
                "subfolder of its own name)"
            )
        seen[key] = src


def _check_device(name: str) -> None:
    import torch

    try:
        device = torch.device(name)
    except (RuntimeError, ValueError):
        raise UserError(f"not a torch device: {name!r} (try cpu or cuda)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda given, but no CUDA device is available here")


def run(args: argparse.Namespace) -> int:
    from depth.estimator import DepthEstimator

    if args.batch_size < 1 or args.every < 1:
        raise UserError("--batch-size and --every must be at least 1")
    if not (args.npy or args.png):
        raise UserError("nothing to write: both --no-npy and --no-png given")
    jobs = _resolve(list(args.paths))
    _check_names(jobs)
    _check_device(args.device)
    est = DepthEstimator.from_checkpoint(
        args.checkpoint,
        args.device,
        backbone=args.backbone,
        fast=args.fast,
        batch_size=args.batch_size,
        engine=args.engine,
    )

    written: set[Path] = set()
    frames = 0
    for src, rel in jobs:
        if src.suffix.lower() in IMAGE_SUFFIXES:
            _write(args.out / rel / src.stem, est.predict(_read_image(src))[0], args, written)
            frames += 1
            continue
        for batch in _batched(_video_frames(src, args.every, args.max_frames), args.batch_size):
            depths = est.predict(np.stack([f for _, f in batch]))
            for (index, _), d in zip(batch, depths, strict=True):
                _write(args.out / rel / src.stem / f"{index:06d}", d, args, written)
            frames += len(batch)
    print(
        f"wrote depth for {frames} frame(s) to {args.out} "
        f"(scale: {est.scale}, network input {est.input_size[1]}x{est.input_size[0]})"
    )
    return 0
