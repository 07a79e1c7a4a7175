"""What the photometric loss sees of a trained model, against the simulator's exact depth and poses.

    python -m experiments.loss_diagnostics --checkpoint runs/models/indoor/best.pth \\
        --data runs/models/data/indoor --out runs/diag_indoor

For target frames of a generated dataset (left camera, no augmentation), per band of true
depth, with the model's depth and with the exact depth:

- ``kept``: the fraction of pixels the auto-mask keeps (minimum reprojection error over the
  sources strictly below the minimum error of the unwarped sources);
- ``stereo_wins``: the fraction where the stereo partner is the source of that minimum;
- ``pe_stereo`` and ``pe_temporal``: the mean photometric error of the stereo warp and of the
  better temporal warp.

The temporal warps use the checkpoint's PoseNet (when it has none, only the stereo partner is
a source). And the PoseNet against the true relative poses: translation length, the cosine
between predicted and true translation, and the photometric error of the temporal warp with
the exact depth under the PoseNet's pose, the true pose and no warp at all. A PoseNet whose
warp is no better than no warp makes the temporal sources noise that the minimum over sources
can pick instead of the stereo partner: the depth then gets no stereo gradient there.

And the shape of the stereo error (``scale_sweep``): over the pixels nearer than 1 m, its mean
with the exact depth times a factor, at full resolution and with images, depth and K
average-pooled by 2, 4 and 8 (what ``train-depth --pyramid`` adds to the loss).

Writes ``OUT/diagnostics.json`` and prints the tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from depth import losses as L
from depth.checkpoint import load_checkpoint
from depth.data import SimTripletDataset, collate
from depth.geometry import disp_to_depth, pose_vec_to_matrix, relative_pose, warp
from simdepth.options import parse_dataclasses

#: True-depth band edges [m] (indoor scale; the last band takes everything farther).
EDGES = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 10.0, 1e9)
TEMPORAL = (-1, 1)
#: Factors on the exact depth, and the pooling factors, of the stereo-error sweep.
SWEEP_SCALES = (0.35, 0.5, 0.7, 0.85, 1.0, 1.2, 1.5, 2.0, 2.8, 4.0)
SWEEP_POOLS = (1, 2, 4, 8)
NEAR = 1.0


def posenet_poses(pose_net, batch: dict) -> dict:
    """``T_t->s`` of the temporal sources from the PoseNet, as training computes them."""
    out = {}
    t = batch["color"][0]
    for f in TEMPORAL:
        first, second = (batch["color"][f], t) if f < 0 else (t, batch["color"][f])
        axis, trans = pose_net(first, second)
        out[f] = pose_vec_to_matrix(axis.float(), trans.float(), invert=f < 0)
    return out


def true_poses(ds: SimTripletDataset, indices: list[int]) -> dict:
    sim = ds.ds
    out = {}
    for f in TEMPORAL:
        mats = []
        for i in indices:
            e = ds.entries[i]
            mats.append(
                relative_pose(sim.pose(e.sequence, e.frame), sim.pose(e.sequence, e.frame + f))
            )
        out[f] = torch.tensor(np.stack(mats), dtype=torch.float32)
    return out


def band_stats(batch: dict, depth: torch.Tensor, poses: dict, gt: torch.Tensor, acc: np.ndarray):
    """Add ``[kept, stereo_wins, pe_stereo, pe_temporal, pixels]`` sums per band to ``acc``."""
    t, K = batch["color"][0], batch["K"]
    sources = [f for f in poses] + ["s"]
    all_poses = {**poses, "s": batch["stereo_T"]}
    errors = torch.cat([L.photometric_error(t, warp(batch["color"][f], depth, all_poses[f], K))
                        for f in sources], 1)  # fmt: skip
    identity = L.identity_error(t, [batch["color"][f] for f in sources]).min(1, keepdim=True).values
    best, arg = errors.min(1, keepdim=True)
    kept = best < identity
    stereo = errors[:, -1:]
    temporal = errors[:, :-1].min(1, keepdim=True).values if len(sources) > 1 else stereo * np.nan
    band = torch.bucketize(gt, torch.tensor(EDGES[1:-1]), right=True)
    valid = gt > 0
    for j in range(len(EDGES) - 1):
        m = valid & (band == j)
        n = int(m.sum())
        if n:
            acc[j] += [float(kept[m].sum()), float((arg[m] == len(sources) - 1).sum()),
                       float(stereo[m].sum()), float(temporal[m].sum()), n]  # fmt: skip


def scale_sweep(batches: list[dict]) -> dict[int, list[float | None]]:
    """Per pooling factor, the mean stereo error over pixels nearer than :data:`NEAR` with the
    exact depth times each of :data:`SWEEP_SCALES`."""
    import torch.nn.functional as F

    from depth.objective import pooled_intrinsics

    sums = {f: np.zeros((len(SWEEP_SCALES), 2)) for f in SWEEP_POOLS}
    for b in batches:
        gt = b["depth_gt"].float()[:, None]
        depth = torch.where(gt > 0, gt, torch.full_like(gt, 10.0))
        near = ((gt > 0) & (gt < NEAR)).float()
        for f in SWEEP_POOLS:
            views = (b["color"][0], b["color"]["s"], depth, near)
            t, src, d, m = (F.avg_pool2d(x, f) for x in views)  # f = 1: the images themselves
            K, m = pooled_intrinsics(b["K"], f), m > 0.5
            if not m.any():
                continue
            for k, scale in enumerate(SWEEP_SCALES):
                pe = L.photometric_error(t, warp(src, d * scale, b["stereo_T"], K))
                sums[f][k] += [float(pe[m].sum()), float(m.sum())]
    return {f: [None if n == 0 else round(v / n, 4) for v, n in a] for f, a in sums.items()}


def _f(x) -> str:
    return "-" if x is None else f"{x:.4f}"


@dataclass
class DiagnosticsOptions:
    """The model, the frames it is looked at on, and where the numbers go."""

    checkpoint: str
    """a simdepth checkpoint (with its PoseNet)"""
    data: str
    """a `simdepth generate --stereo` dataset"""
    split: str = "train"
    """the dataset's split the target frames come from"""
    frames: int = 40
    """target frames, spread over the split"""
    out: Path = Path("runs/loss_diagnostics")
    """output folder (diagnostics.json)"""
    seed: int = 0
    """seed of the frames' draw"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(p, DiagnosticsOptions, argv=argv)
    if args.frames < 1:
        p.error("--frames must be at least 1")

    ck = load_checkpoint(args.checkpoint)
    net, pose_net = ck.build_depth_net(), ck.build_pose_net()
    h, w = ck.meta.height, ck.meta.width
    ids = (0, -1, 1, "s") if pose_net is not None else (0, "s")
    ds = SimTripletDataset(args.data, args.split, h, w, frame_ids=ids, train=False, with_depth=True)
    left = [i for i, e in enumerate(ds.entries) if e.side == "l"]
    rng = np.random.default_rng(args.seed)
    picked = sorted(rng.choice(left, min(args.frames, len(left)), replace=False).tolist())

    nb = len(EDGES) - 1
    acc = {"model": np.zeros((nb, 5)), "exact": np.zeros((nb, 5))}
    pose_rows, batches = [], []
    with torch.no_grad():
        for start in range(0, len(picked), 4):
            idx = picked[start : start + 4]
            batch = collate([ds[i] for i in idx])
            batches.append(batch)
            gt = batch["depth_gt"].float()[:, None]
            exact = torch.where(gt > 0, gt, torch.full_like(gt, ck.meta.max_depth))
            _, model = disp_to_depth(net(batch["color"][0])[0].float(), ck.meta.min_depth,
                                     ck.meta.max_depth)  # fmt: skip
            poses = posenet_poses(pose_net, batch) if pose_net is not None else {}
            band_stats(batch, model, poses, gt, acc["model"])
            band_stats(batch, exact, poses, gt, acc["exact"])
            if pose_net is None:
                continue
            truth = true_poses(ds, idx)
            t = batch["color"][0]
            for f in TEMPORAL:
                pe = {name: L.photometric_error(t, warp(batch["color"][f], exact, T, batch["K"]))
                      .mean((1, 2, 3)) for name, T in (("posenet", poses[f]), ("true", truth[f]))}  # fmt: skip
                pe["identity"] = L.photometric_error(t, batch["color"][f]).mean((1, 2, 3))
                tp, tt = poses[f][:, :3, 3], truth[f][:, :3, 3]
                cos = (tp * tt).sum(1) / (tp.norm(dim=1) * tt.norm(dim=1)).clamp_min(1e-9)
                for k in range(len(idx)):
                    pose_rows.append([float(tp[k].norm()), float(tt[k].norm()), float(cos[k]),
                                      *(float(pe[n][k]) for n in ("posenet", "true", "identity"))])  # fmt: skip

    bands = []
    for j in range(nb):
        row = {"lo": EDGES[j], "hi": EDGES[j + 1], "pixels": int(acc["model"][j, 4])}
        for name, a in acc.items():
            n = max(a[j, 4], 1)
            vals = [None if np.isnan(v) or not a[j, 4] else v for v in (a[j, :4] / n).round(4)]
            row[name] = dict(zip(("kept", "stereo_wins", "pe_stereo", "pe_temporal"), vals,
                                 strict=True))  # fmt: skip
        bands.append(row)
    out = {"checkpoint": str(args.checkpoint), "data": str(args.data), "split": args.split,
           "frames": len(picked), "bands": bands}  # fmt: skip
    print(f"{len(picked)} target frames of {args.data} ({args.split}), {args.checkpoint}")
    print(
        "true depth [m]  pixels   kept model/exact   stereo wins model/exact   "
        "pe stereo model/exact   pe temporal model/exact"
    )
    for b in bands:
        m, e = b["model"], b["exact"]
        hi = "inf" if b["hi"] > 1e8 else f"{b['hi']:g}"
        print(
            f"{b['lo']:g}-{hi:<10} {b['pixels']:8d}   {_f(m['kept'])} / {_f(e['kept'])}"
            f"      {_f(m['stereo_wins'])} / {_f(e['stereo_wins'])}"
            f"           {_f(m['pe_stereo'])} / {_f(e['pe_stereo'])}"
            f"       {_f(m['pe_temporal'])} / {_f(e['pe_temporal'])}"
        )
    if pose_rows:
        r = np.array(pose_rows).mean(0)
        out["posenet"] = dict(zip(("t_norm", "t_norm_true", "cos_t", "pe_posenet", "pe_true_pose",
                                   "pe_identity"), r.round(4).tolist(), strict=True))  # fmt: skip
        print(
            f"PoseNet: |t| {r[0]:.4f} m against the true {r[1]:.4f} m, cos(t) {r[2]:.3f}; "
            f"temporal warp with the exact depth: pe {r[3]:.4f} under the PoseNet's pose, "
            f"{r[4]:.4f} under the true pose, {r[5]:.4f} unwarped"
        )
    with torch.no_grad():
        sweep = scale_sweep(batches)
    out["scale_sweep"] = {"scales": list(SWEEP_SCALES), "near_m": NEAR,
                          "pe_by_pool": {str(f): v for f, v in sweep.items()}}  # fmt: skip
    print(f"stereo error over pixels nearer than {NEAR:g} m, the exact depth times:")
    print("pool    " + " ".join(f"{s:>6g}" for s in SWEEP_SCALES))
    for f, row in sweep.items():
        print(f"1/{f:<5} " + " ".join(f"{_f(v)[:6]:>6}" for v in row))
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "diagnostics.json").write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
