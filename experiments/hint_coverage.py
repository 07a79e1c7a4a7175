"""Where the stereo matcher reads, by distance: the share of each exact-depth band that
semi-global matching (``depth.stereo.sgbm_depth``, what ``train-depth --depth-hints`` matches)
gives a reading on, and its median relative error there, in recorded datasets.

    python -m experiments.hint_coverage --data runs/rec_street,runs/rec_street_tex \
        --near-share 0.02 --out experiments/results/hint_coverage_street.json

Every ``--sequence-stride``-th sequence, every ``--frame-stride``-th frame of it, left camera;
``--near-share``: only the frames with more than that share of their valid pixels nearer than
``--near`` metres (the frames where the robot is close to something). Bands: the robot-frame
protocols' near range (0-0.5, 0.5-1, 1-2 m, ``depth.protocols.ROBOT_BINS``), then 2-5, 5-10 and
beyond 10 m.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from depth.stereo import StereoConfig, sgbm_depth
from simdepth.io import atomic_write_json
from simdepth.options import parse_dataclasses

BANDS = (0.0, 0.5, 1.0, 2.0, 5.0, 10.0, 100.0)


@dataclass
class HintCoverageOptions:
    """Which datasets and frames."""

    data: str = ""
    """recorded or generated datasets (``simdepth record`` / ``generate`` layout), comma-separated"""
    sequence_stride: int = 3
    """every n-th sequence"""
    frame_stride: int = 5
    """every n-th frame of a sequence"""
    near: float = 1.0
    """the near range of ``--near-share``, m"""
    near_share: float = 0.0
    """only frames with more than this share of valid pixels nearer than ``--near`` (0: all)"""
    num_disparities: int = 128
    """the matcher's disparities (``train-depth --hint-disparities``)"""
    out: str = ""
    """write the table here as JSON"""


def coverage(root: Path, opts: HintCoverageOptions) -> dict:
    """Per band: pixels, the matched share and the median relative error of the matched."""
    from depth.readers.sim import DatasetError, SimDataset

    config = StereoConfig(num_disparities=opts.num_disparities)
    try:
        data = SimDataset(root)
        seqs = data.sequences
    except (DatasetError, OSError) as err:
        raise SystemExit(f"{root}: {err}") from None
    n_bands = len(BANDS) - 1
    total, matched = np.zeros(n_bands), np.zeros(n_bands)
    errors: list[list[np.ndarray]] = [[] for _ in range(n_bands)]
    frames = 0
    for seq in seqs[:: opts.sequence_stride]:
        fx, baseline = float(data.intrinsics(seq)[0, 0]), data.baseline(seq)
        for i in range(0, data.num_frames(seq), opts.frame_stride):
            gt = data.depth(seq, i)
            valid = gt > 0
            if opts.near_share and not (
                (valid & (gt < opts.near)).sum() > opts.near_share * valid.sum()
            ):
                continue
            hint = sgbm_depth(data.rgb(seq, i), data.rgb(seq, i, "r"), fx, baseline, config=config)
            frames += 1
            for k in range(n_bands):
                band = valid & (gt > BANDS[k]) & (gt <= BANDS[k + 1])
                read = band & (hint > 0)
                total[k] += band.sum()
                matched[k] += read.sum()
                if read.any():
                    errors[k].append(np.abs(hint[read] - gt[read]) / gt[read])
    bands = []
    for k in range(n_bands):
        err = np.concatenate(errors[k]) if errors[k] else np.empty(0)
        bands.append({
            "lo": BANDS[k], "hi": BANDS[k + 1], "pixels": int(total[k]),
            "coverage": float(matched[k] / total[k]) if total[k] else None,
            "median_rel_error": float(np.median(err)) if err.size else None,
        })  # fmt: skip
    return {"data": str(root), "frames": frames, "bands": bands}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (opts,) = parse_dataclasses(p, HintCoverageOptions, argv=argv)
    if not opts.data:
        p.error("name at least one dataset with --data")
    rows = [coverage(Path(d), opts) for d in opts.data.split(",")]
    for row in rows:
        print(f"{row['data']} ({row['frames']} frames)")
        for b in row["bands"]:
            if b["pixels"]:
                print(f"  {b['lo']:g}-{b['hi']:g} m: {b['pixels']} px, matched {b['coverage']:.2f}, "
                      f"median error {b['median_rel_error'] or float('nan'):.3f}")  # fmt: skip
    if opts.out:
        atomic_write_json(opts.out, {
            "what": "semi-global matching's coverage and median relative error per exact-depth "
                    "band in recorded datasets (experiments/hint_coverage.py)",
            "command": "python -m experiments.hint_coverage "
            + " ".join(sys.argv[1:] if argv is None else argv),
            "options": {k: v for k, v in vars(opts).items()}, "datasets": rows,
        })  # fmt: skip
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
