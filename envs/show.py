"""``simdepth show``: a contact sheet of a dataset, RGB | colourised exact depth."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from depth.readers.sim import SimDataset


def contact_sheet(
    ds: SimDataset,
    sequences: list[str] | None = None,
    frames: int = 4,
    side: str = "l",
    max_depth: float | None = None,
    width: int = 640,
) -> np.ndarray:
    """RGB uint8 image: one row per (sequence, frame), RGB beside its depth, each ``width`` wide.

    Depth uses one colour scale for the whole sheet (``max_depth``: the far end, default 80 m
    street / 10 m indoor) so that rows compare."""
    from depth.colormap import colorize_depth
    from depth.metrics import EVAL_MAX_DEPTH

    seqs = sequences or ds.sequences[:4]
    far = max_depth or EVAL_MAX_DEPTH[ds.scene]
    near = 3.0 if ds.scene == "street" else 0.8
    rows = []
    for seq in seqs:
        n = ds.num_frames(seq)
        for i in np.linspace(0, n - 1, min(frames, n)).round().astype(int):
            rgb = ds.rgb(seq, int(i), side)
            vis = colorize_depth(np.clip(ds.depth(seq, int(i), side), 0, far), vmin=near, vmax=far)
            h = round(rgb.shape[0] * width / rgb.shape[1])
            pair = [cv2.resize(x, (width, h), interpolation=cv2.INTER_AREA) for x in (rgb, vis)]
            row = np.concatenate([pair[0], np.full((h, 4, 3), 255, np.uint8), pair[1]], 1)
            label = f"{seq}  frame {int(i)}"
            cv2.putText(
                row, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA
            )
            cv2.putText(
                row, label, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
            )
            rows += [row, np.full((4, row.shape[1], 3), 255, np.uint8)]
    return np.concatenate(rows[:-1], 0)


@dataclass
class ShowOptions:
    """The options of ``simdepth show`` (beside its positional dataset)."""

    seq: list[str] | None = field(default=None, metadata={"nargs": "*"})
    """sequences to show (default: the first 4)"""
    frames: int = 4
    """frames per sequence, evenly spaced"""
    side: str = field(default="l", metadata={"choices": ("l", "r")})
    """left or right camera"""
    max_depth: float | None = None
    """far end of the colour scale, m"""
    width: int = 640
    """width of each picture in the sheet"""
    out: str | None = None
    """PNG to write (default: <dataset>/contact_sheet.png)"""


def add_arguments(p) -> None:
    from simdepth.options import add_dataclass_arguments

    p.add_argument("dataset", help="dataset folder written by `simdepth generate`")
    add_dataclass_arguments(p, ShowOptions)


def run(args) -> int:
    from simdepth.errors import UserError
    from simdepth.io import atomic_write_png

    if args.frames < 1 or args.width < 16:
        raise UserError("--frames must be >= 1 and --width >= 16")
    ds = SimDataset(args.dataset)
    missing = [s for s in (args.seq or []) if s not in ds.sequences]
    if missing:
        raise UserError(f"no sequence {missing} in {args.dataset}; it has {ds.sequences}")
    sheet = contact_sheet(ds, args.seq, args.frames, args.side, args.max_depth, args.width)
    out = Path(args.out) if args.out else Path(args.dataset) / "contact_sheet.png"
    atomic_write_png(out, sheet, compression=6)
    print(out)
    print(f"wrote {out} ({sheet.shape[1]}x{sheet.shape[0]})", file=sys.stderr)
    return 0
