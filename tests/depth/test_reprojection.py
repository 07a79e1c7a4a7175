"""Ground-truth reprojection: the true depth, relative pose and K warp one view onto another."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from depth.geometry import relative_pose, warp
from depth.readers.sim import SimDataset


def _to_t(img):
    return torch.from_numpy(img).permute(2, 0, 1)[None].float() / 255.0


def _photometric(ds, seq, t, s, side_t="l", side_s="l", perturb=None):
    """Mean |I_t - I_s->t| over pixels with depth whose reprojection lands inside I_s."""
    depth = torch.from_numpy(ds.depth(seq, t, side_t))[None, None]
    T = relative_pose(ds.pose(seq, t, side_t), ds.pose(seq, s, side_s))
    if perturb is not None:
        T = perturb @ T
    K = torch.tensor(ds.intrinsics(seq), dtype=torch.float32)[None]
    src, tgt = _to_t(ds.rgb(seq, s, side_s)), _to_t(ds.rgb(seq, t, side_t))
    # Mark out-of-view samples: warp a ones image with zero padding outside.
    warped = warp(src, depth, torch.tensor(T, dtype=torch.float32)[None], K)
    h, w = depth.shape[-2:]
    from depth.geometry import backproject, project

    grid = project(
        backproject(depth, torch.linalg.inv(K)), K, torch.tensor(T, dtype=torch.float32)[None], h, w
    )
    inside = (grid.abs() <= 1).all(-1)[0] & (depth[0, 0] > 0)
    err = (warped - tgt).abs().mean(1)[0]
    return float(err[inside].mean()), float(inside.float().mean())


def _rot_z(deg):
    a = np.radians(deg)
    T = np.eye(4)
    T[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
    return T


@pytest.mark.parametrize("scene", ["street", "indoor"])
def test_temporal_reprojection_with_true_pose(scene, request):
    ds = SimDataset(request.getfixturevalue(f"{scene}_data"))
    seq = ds.sequences[0]
    errs, bad = [], []
    for t in range(1, 4):
        e, frac = _photometric(ds, seq, t, t + 1)
        assert frac > 0.3
        errs.append(e)
        shift = np.eye(4)
        shift[:3, 3] = [0.05 if scene == "indoor" else 0.3, 0.0, 0.0]
        bad.append(_photometric(ds, seq, t, t + 1, perturb=shift @ _rot_z(1.0))[0])
    assert np.mean(errs) < 0.03, errs
    assert np.mean(bad) > 2.0 * np.mean(errs), (errs, bad)


@pytest.mark.parametrize("scene", ["street", "indoor"])
def test_stereo_reprojection_with_baseline(scene, request):
    ds = SimDataset(request.getfixturevalue(f"{scene}_data"))
    seq = ds.sequences[1]
    e, frac = _photometric(ds, seq, 2, 2, "l", "r")
    assert frac > 0.5 and e < 0.03
    # The same warp with a wrong baseline (x 1.5) is clearly worse.
    T_wrong = np.eye(4)
    T_wrong[0, 3] = -0.5 * ds.baseline(seq)
    e_bad, _ = _photometric(ds, seq, 2, 2, "l", "r", perturb=T_wrong)
    assert e_bad > 2.0 * e
