"""``simdepth eval-depth``: score a depth checkpoint under a named protocol and write a report.

    simdepth eval-depth --checkpoint run/best.pth --data data/street --protocol sim --out rep

``REPORT/`` then holds:

==========================  ====================================================================
``metrics.json``            the :class:`~depth.metrics.MetricAccumulator` summary (mean over
                            images, pixel-pooled, scaling ratios, caps, distance bins, boundary
                            errors, per-image values with names), the abs_rel curve over fine
                            distance bins, and what was evaluated (checkpoint, protocol, options)
``report.md``               the metrics in the paper's column order, the distance-bin and
                            boundary tables, the figures
``examples.png``            RGB | true depth | predicted depth | abs rel error, ``--figures`` rows
``abs_rel_vs_distance.png`` abs_rel of the fine distance bins against true depth
==========================  ====================================================================

The camera rig: a metric model is metric only for the rig it learnt on. For a generated
dataset (``sim`` protocols) the evaluated split's ``calib.json`` rig is compared with the
model's (``DepthEstimator.rig``, ``depth.rig.compare_rigs``); where they differ, a
``depth.rig.RigMismatchWarning`` names both side by side, the run prints one line on it, and
``metrics.json`` records both under ``eval.rig``.

The evaluation core is ``depth.evaluation`` (:func:`~depth.evaluation.evaluate` takes any
``predict(rgb) -> depth`` callable), the report writer ``depth.eval_report``; this module reads
the data sources and runs the command.
"""

from __future__ import annotations

import argparse
import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from depth.eval_report import write_report
from depth.evaluation import EvalSample, evaluate, sim_samples
from depth.protocols import Protocol, get_protocol, protocol_names, reads_generated
from simdepth.errors import UserError

# --------------------------------------------------------------------------------------------
# Data sources


def _guarded(samples: Iterator[EvalSample], what: str) -> Iterator[EvalSample]:
    """``samples`` with read errors of the readers turned into one clear :class:`UserError`."""
    while True:
        try:
            sample = next(samples)
        except StopIteration:
            return
        except (FileNotFoundError, OSError, ValueError, KeyError) as err:
            raise UserError(f"reading {what}: {err}") from None
        yield sample


def _real(samples: Iterator[Any]) -> Iterator[EvalSample]:
    for s in samples:
        yield EvalSample(s.name, s.rgb, s.depth)


@dataclass
class DataSource:
    """The images of a ``--data`` folder under a protocol."""

    protocol: Protocol
    samples: Iterator[EvalSample]
    total: int | None
    """Number of images, when known before reading them."""
    split: str | None = None


def _need_file(path: Path | None, option: str, protocol: str) -> Path:
    if path is None:
        raise UserError(f"--protocol {protocol} needs {option}")
    if not path.exists():
        raise UserError(f"{option} {path}: no such file or folder")
    return path


def _refuse(args: argparse.Namespace, protocol: str, *options: str) -> None:
    """Options the protocol does not use are errors, not silently ignored."""
    for opt in options:
        if getattr(args, opt.lstrip("-").replace("-", "_")) is not None:
            raise UserError(f"{opt} is not used by --protocol {protocol}")


def open_data(args: argparse.Namespace) -> DataSource:
    """The protocol and the samples of ``args.data`` for ``args.protocol``."""
    name, root = args.protocol, Path(args.data)
    if not root.exists():
        raise UserError(f"--data {root}: no such file or folder")
    if reads_generated(name):
        from depth.readers.sim import DatasetError, SimDataset

        _refuse(args, name, "--split-file", "--gt")
        try:
            ds = SimDataset(root)
            protocol = get_protocol(name, ds.scene)
            split = args.split or "test"
            entries = ds.split(split)
        except (DatasetError, ValueError) as err:
            raise UserError(str(err)) from None
        if not entries:
            raise UserError(f"split {split!r} of {root} is empty")
        samples = sim_samples(ds, entries)
        return DataSource(protocol, _guarded(samples, str(root)), len(entries), split)

    protocol = get_protocol(name)
    if name in ("kitti-eigen", "kitti-benchmark"):
        from depth.readers.kitti import iter_kitti, read_split_file

        _refuse(args, name, "--split")
        split_file = _need_file(args.split_file, "--split-file", name)
        total = len(read_split_file(split_file))
        if name == "kitti-eigen":
            gt_kind = "npz" if args.gt is not None else "velodyne"
            gt_path = args.gt
        else:
            gt_kind, gt_path = "improved", args.gt or root
        if args.gt is not None and not args.gt.exists():
            raise UserError(f"--gt {args.gt}: no such file or folder")
        try:
            it = iter_kitti(root, split_file, gt=gt_kind, gt_path=gt_path)
        except ValueError as err:
            raise UserError(str(err)) from None
    elif name == "make3d":
        from depth.readers.make3d import iter_make3d, make3d_names

        _refuse(args, name, "--split", "--gt")
        if args.split_file is not None:
            _need_file(args.split_file, "--split-file", name)
        total = len(make3d_names(root, args.split_file))
        if not total:
            raise UserError(f"--data {root}: no Test134/img-*.jpg (not a Make3D folder?)")
        it = iter_make3d(root, args.split_file)
    elif name == "nyuv2":
        from depth.readers.nyuv2 import iter_nyuv2

        _refuse(args, name, "--split", "--gt")
        if args.split_file is not None:
            _need_file(args.split_file, "--split-file", name)
        try:
            it = iter_nyuv2(root, args.split_file)
        except (FileNotFoundError, ValueError, ImportError) as err:
            raise UserError(str(err)) from None
        total = None
    elif name == "cityscapes":
        from depth.readers.cityscapes import iter_cityscapes, read_cityscapes_split

        split_file = _need_file(args.split_file, "--split-file", name)
        if args.gt is not None and not args.gt.exists():
            raise UserError(f"--gt {args.gt}: no such folder")
        total = len(read_cityscapes_split(split_file))
        it = iter_cityscapes(root, split_file, gt_dir=args.gt, split=args.split or "test")
    else:
        raise UserError(f"--protocol {name} has no data reader")
    return DataSource(protocol, _guarded(_real(it), f"{name} data in {root}"), total, args.split)


# --------------------------------------------------------------------------------------------
# Command line


def parse_size(text: str) -> tuple[int, int]:
    """``"HxW"`` (e.g. ``192x640``) -> ``(H, W)``."""
    parts = text.lower().split("x")
    try:
        h, w = (int(p) for p in parts)
    except ValueError:
        raise UserError(f"--input-size must read HxW, e.g. 192x640; got {text!r}") from None
    if h < 32 or w < 32:
        raise UserError(f"--input-size {text}: each side must be at least 32 px")
    return h, w


@dataclass
class EvalDepthOptions:
    """The options of ``simdepth eval-depth``."""

    checkpoint: Path = field(metadata={"metavar": "CKPT"})
    """a depth checkpoint file, or the name of a shipped model"""
    data: Path = field(metadata={"metavar": "DIR"})
    """a generated dataset (sim) or the real dataset's root (NYUv2: also its .mat file)"""
    protocol: str = field(metadata={"metavar": "NAME"})
    """the evaluation protocol (depth.protocols): sim (sim-street, sim-indoor), robot (robot-street, robot-indoor: a `simdepth record --evaluation` folder), kitti-eigen,
    kitti-benchmark, make3d, nyuv2, cityscapes"""
    out: Path = field(metadata={"metavar": "REPORT"})
    """report folder"""
    input_size: str | None = field(default=None, metadata={"metavar": "HxW"})
    """run the network at this size instead of its training size (paper Table VI)"""
    median_scaling: bool | None = None
    """median-scale each prediction; default: the protocol's rule (yes for relative-scale M
    models, no for metric ones; yes for every model on nyuv2)"""
    scale_factor: float = 1.0
    """known scale applied to every prediction first (1 for metric models)"""
    max_images: int | None = field(default=None, metadata={"metavar": "N"})
    """score only the first N images"""
    split: str | None = None
    """sim: which split (default test); cityscapes: folder split"""
    split_file: Path | None = None
    """kitti-*, cityscapes: the split file (required); make3d: image names (optional); nyuv2:
    splits.mat for the labelled .mat"""
    gt: Path | None = None
    """kitti-eigen: gt_depths.npz from export-kitti-gt (default: project the velodyne scans);
    kitti-benchmark: folder of the improved ground truth (default --data); cityscapes: folder
    of ManyDepth's NNN_depth.npy"""
    figures: int = 4
    """example rows in examples.png"""
    error_max: float = 0.5
    """abs rel error at the top of the error map"""
    device: str = "cpu"
    """torch device, e.g. cpu or cuda"""
    progress: bool = True
    """progress bar"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(parser, EvalDepthOptions)


def _load_estimator(args: argparse.Namespace, input_size: tuple[int, int] | None) -> Any:
    import torch

    from depth.estimator import DepthEstimator

    try:
        device = torch.device(args.device)
    except (RuntimeError, ValueError):
        raise UserError(f"not a torch device: {args.device!r} (try cpu or cuda)") from None
    if device.type == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda given, but no CUDA device is available here")
    from depth.pretrained import looks_like_a_name

    name = looks_like_a_name(str(args.checkpoint))
    if not name and not args.checkpoint.is_file():
        raise UserError(f"--checkpoint {args.checkpoint}: not found")
    return DepthEstimator.from_checkpoint(args.checkpoint, device, input_size=input_size)


def checkpoint_info(path: Path, est: Any) -> dict[str, Any]:
    """What ``metrics.json`` records about the evaluated checkpoint."""
    meta = est.meta
    return {
        "path": str(path),
        "name": path.stem,
        "scale": est.scale,
        "model_type": model_type(est.scale),
        "train_size": [meta.height, meta.width],
        "network": meta.net.to_dict(),
        "min_depth": meta.min_depth,
        "max_depth": meta.max_depth,
        "depth_scale": meta.depth_scale,
        "released": meta.released,
        "train_config": meta.config,
    }


def data_rig(args: argparse.Namespace, source: DataSource) -> Any:
    """The camera rig of a generated dataset's evaluated split (``depth.rig.dataset_rig``), or
    None for other data and for a dataset whose calib.json does not say it."""
    if not reads_generated(args.protocol):
        return None
    from depth.rig import RigError, dataset_rig

    try:
        return dataset_rig(args.data, source.split)
    except (RigError, OSError):
        return None


def check_data_rig(args: argparse.Namespace, est: Any, rig: Any) -> dict[str, Any] | None:
    """Compare the model's rig with the data's: warn (``RigMismatchWarning``) and print one
    line where they differ. Returns what ``metrics.json`` records (None: a rig unknown)."""
    from depth.rig import warn_if_mismatch

    comparison = warn_if_mismatch(
        est.rig, rig, f"the model {args.checkpoint}", "dataset", stacklevel=2
    )
    if comparison is None:
        if rig is not None:
            print(
                f"the model {args.checkpoint} records no camera rig: not compared with the data's"
            )
        return None
    if not comparison.same:
        hint = ""
        if comparison.focal_scale is not None:
            hint = (
                f"; only the focal length differs: --scale-factor {comparison.focal_scale:.4g} "
                "applies focal-length rescaling"
            )
        print(
            f"warning: the data's camera rig is not the one {args.checkpoint} learnt on "
            f"({len(comparison.differences)} difference(s), see the warning above): "
            f"its depth will be off{hint}"
        )
    return {
        "model": est.rig.to_dict(),
        "data": rig.to_dict(),
        "differences": comparison.differences,
        "notes": comparison.notes,
    }


def model_type(scale: str) -> str:
    """Protocol model type of an estimator scale: relative -> "M", metric -> "MS"."""
    return "MS" if scale == "metric" else "M"


def run(args: argparse.Namespace) -> int:
    if args.protocol not in protocol_names():
        raise UserError(f"unknown protocol {args.protocol!r}; known: {', '.join(protocol_names())}")
    if args.max_images is not None and args.max_images < 1:
        raise UserError("--max-images must be at least 1")
    if args.figures < 0 or not args.error_max > 0:
        raise UserError("--figures must be >= 0 and --error-max > 0")
    if not (args.scale_factor > 0 and math.isfinite(args.scale_factor)):
        raise UserError("--scale-factor must be a positive number")
    input_size = parse_size(args.input_size) if args.input_size else None
    source = open_data(args)
    est = _load_estimator(args, input_size)
    rig_info = check_data_rig(args, est, data_rig(args, source))
    config = source.protocol.metric_config(
        model_type(est.scale), median_scaling=args.median_scaling, scale_factor=args.scale_factor
    )
    samples: Iterator[EvalSample] = source.samples
    total = source.total
    if args.max_images is not None:
        samples = itertools.islice(samples, args.max_images)
        total = args.max_images if total is None else min(total, args.max_images)

    try:
        evaluation = evaluate(
            samples,
            lambda image: est.predict(image)[0],
            source.protocol,
            config,
            input_size=est.input_size,
            n_examples=args.figures,
            total=total,
            progress=args.progress,
        )
    except ValueError as err:  # a protocol the prediction cannot meet (sizes, scales)
        raise UserError(str(err)) from None
    info = {
        "checkpoint": checkpoint_info(args.checkpoint, est),
        "eval": {
            "requested_protocol": args.protocol,
            "data": str(args.data),
            "split": source.split,
            "split_file": None if args.split_file is None else str(args.split_file),
            "gt": None if args.gt is None else str(args.gt),
            "input_size": list(est.input_size),
            "max_images": args.max_images,
            "device": str(est.device),
            "rig": rig_info,
        },
    }
    report = write_report(args.out, evaluation, info, args.error_max)
    m = report["metrics"]
    cols = ", ".join(f"{c} {m[c]:.3f}" for c in report["protocol"]["columns"])
    slope = (report.get("depth_range") or {}).get("slope")
    if slope is not None:
        cols += f"; depth-range slope {slope:.3f}"
    print(f"{report['n_images']} images under {source.protocol.name}: {cols}")
    print(f"report written to {args.out / 'report.md'}")
    return 0


__all__ = ["add_arguments", "check_data_rig", "checkpoint_info", "data_rig", "open_data", "run"]
