"""``simdepth export-kitti-gt``: ground-truth depth of a KITTI split, saved once as ``.npz``.

For the Eigen test split (697 lines, the split file the user supplies, e.g. Monodepth2's
``splits/eigen/test_files.txt``) the depth is projected from the velodyne scans exactly as
Monodepth2's ``export_gt_depth.py`` does (see :mod:`depth.readers.kitti`); with
``--ground-truth improved`` the improved benchmark PNGs are read instead (``eigen_benchmark``,
652 lines). The output holds one float32 map per split line, in order, without pickled objects
(:func:`depth.readers.kitti.load_gt_depths` reads it, and Monodepth2's own files too).

Example::

    simdepth export-kitti-gt --data ~/kitti_raw --split-file test_files.txt --out gt_depths.npz
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from pathlib import Path

from tqdm import tqdm

from depth.readers.kitti import (
    improved_gt_path,
    read_improved_gt,
    read_kitti_calib,
    read_split_file,
    read_velodyne,
    save_gt_depths,
    velodyne_path,
    velodyne_to_depth,
)
from simdepth.errors import UserError


@dataclass
class ExportKittiGtOptions:
    """The options of ``simdepth export-kitti-gt``."""

    data: Path
    """KITTI raw-data root (<date>/...)"""
    split_file: Path
    """split file of '<date>/<drive>_sync <frame> l|r' lines (Eigen test: 697 lines)"""
    out: Path = Path("gt_depths.npz")
    """output .npz"""
    ground_truth: str = field(default="velodyne", metadata={"choices": ("velodyne", "improved")})
    """project velodyne scans (kitti-eigen) or read improved PNGs (kitti-benchmark)"""
    improved_root: Path | None = None
    """where the improved ground truth is unpacked (default: --data)"""
    depth_source: str = field(
        default="velodyne-x", metadata={"choices": ("velodyne-x", "camera-z")}
    )
    """depth value of a velodyne point: its forward x (Monodepth2) or its camera z"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(parser, ExportKittiGtOptions)


def run(args: argparse.Namespace) -> int:
    if not args.data.is_dir():
        raise UserError(f"--data {args.data} is not a directory")
    if not args.split_file.is_file():
        raise UserError(f"--split-file {args.split_file} does not exist")
    try:
        entries = read_split_file(args.split_file)
    except ValueError as err:
        raise UserError(str(err)) from err
    if not entries:
        raise UserError(f"--split-file {args.split_file} has no lines")
    if args.out.suffix != ".npz":
        raise UserError(f"--out must end in .npz, got {args.out}")

    depths, calibs = [], {}
    for entry in tqdm(entries, desc="export-kitti-gt", unit="img"):
        try:
            if args.ground_truth == "improved":
                depth = read_improved_gt(improved_gt_path(args.improved_root or args.data, entry))
            else:
                key = (entry.date, entry.cam)
                if key not in calibs:
                    calibs[key] = read_kitti_calib(args.data / entry.date, entry.cam)
                scan = read_velodyne(velodyne_path(args.data, entry))
                depth = velodyne_to_depth(scan, calibs[key], args.depth_source)
        except (FileNotFoundError, KeyError, ValueError) as err:
            raise UserError(f"{entry.name}: {err}") from err
        depths.append(depth)

    args.out.parent.mkdir(parents=True, exist_ok=True)
    save_gt_depths(args.out, depths, [e.name for e in entries])
    n_valid = sum(int((d > 0).sum()) for d in depths)
    print(f"wrote {len(depths)} depth maps ({n_valid} valid pixels) to {args.out}")
    return 0
