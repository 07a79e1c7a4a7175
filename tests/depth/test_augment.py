"""Resizing-Cropping and Splitting-Permuting (``depth/augment.py``), checked against an
analytic scene whose depth and correspondences are known exactly."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from depth import geometry
from depth.augment import (
    ResizeCropParams,
    apply_resize_crop,
    apply_split_permute,
    canvas_size,
    crop_source_coords,
    rectification_matrix,
    rectify_pose,
    restore_split_permute,
    sample_resize_crop,
    sample_split_permute,
    split_permute_params,
)

H, W = 24, 32


def _intrinsics(batch: int, centred: bool) -> torch.Tensor:
    cx, cy = ((W - 1) / 2, (H - 1) / 2) if centred else (14.3, 12.9)
    K = torch.tensor([[28.0, 0.0, cx], [0.0, 26.5, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return K.expand(batch, 3, 3).clone()


def _scene(batch: int, seed: int):
    """A random tilted plane ``n . X = d`` in the target frame and a random ``T_t_to_s``."""
    g = torch.Generator().manual_seed(seed)
    n = torch.tensor([0.0, -0.3, 1.0], dtype=torch.float64) + 0.2 * torch.randn(
        batch, 3, generator=g, dtype=torch.float64
    )
    n = n / n.norm(dim=-1, keepdim=True)
    d = 4.0 + torch.rand(batch, generator=g, dtype=torch.float64)
    axis_angle = 0.06 * torch.randn(batch, 3, generator=g, dtype=torch.float64)
    translation = torch.tensor([0.3, -0.1, 0.6], dtype=torch.float64) + 0.1 * torch.randn(
        batch, 3, generator=g, dtype=torch.float64
    )
    return n, d, geometry.pose_vec_to_matrix(axis_angle, translation)


def _plane_depth(n, d, K, x, y):
    """Planar z-depth ``(B, h, w)`` of the plane at original-image pixel positions ``x, y``."""
    pix = torch.stack([x, y, torch.ones_like(x)], 1).reshape(x.shape[0], 3, -1)
    rays = torch.linalg.inv(K) @ pix
    z = d[:, None] / (n[:, :, None] * rays).sum(1)
    return z.reshape(x.shape), rays


def _grid_to_pixels(grid: torch.Tensor):
    """``grid_sample`` coordinates ``(B, h, w, 2)`` back to pixels (``align_corners=False``)."""
    return (grid[..., 0] + 1) / 2 * W - 0.5, (grid[..., 1] + 1) / 2 * H - 0.5


def _crop_view_residuals(centred: bool, seed: int = 0, batch: int = 6) -> dict[str, float]:
    """Largest pixel error of warping the crop-target pixels into the crop source with
    depth / f_s and the unchanged K, for the rectified pose and two wrong ones."""
    K = _intrinsics(batch, centred)
    n, d, T = _scene(batch, seed)
    params = sample_resize_crop(batch, (H, W), generator=torch.Generator().manual_seed(seed))
    s = params.scale[:, None, None]

    # Exact correspondences: crop-target pixel -> original target pixel (eq. a) -> plane point
    # -> source camera -> original source pixel -> crop-source pixel (eq. a inverted).
    xs, ys = crop_source_coords(params, (H, W))
    x = xs[:, None, :].expand(batch, H, W)
    y = ys[:, :, None].expand(batch, H, W)
    z, rays = _plane_depth(n, d, K, x, y)
    pts_s = T[:, :3, :3] @ (rays * z.reshape(batch, 1, -1)) + T[:, :3, 3:]
    pix_s = K @ pts_s
    u_orig = (pix_s[:, 0] / pix_s[:, 2]).reshape(batch, H, W)
    v_orig = (pix_s[:, 1] / pix_s[:, 2]).reshape(batch, H, W)
    u_true = (u_orig + 0.5) * s - 0.5 - params.x0.double()[:, None, None]
    v_true = (v_orig + 0.5) * s - 0.5 - params.y0.double()[:, None, None]

    depth_rc = (z / s)[:, None]
    points = geometry.backproject(depth_rc, torch.linalg.inv(K))

    # The paper's printed eq. (7): f_s as the last entry of R_C.
    R_C_printed = rectification_matrix(K, params, (H, W))
    R_C_printed[:, 2, 2] = params.scale
    T_printed = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    T_printed[:, :3, :3] = R_C_printed @ T[:, :3, :3] @ torch.linalg.inv(R_C_printed)
    T_printed[:, :3, 3:] = R_C_printed @ T[:, :3, 3:]

    out = {}
    poses = {"rectified": rectify_pose(T, K, params, (H, W)), "unrectified": T}
    poses["printed"] = T_printed
    for name, pose in poses.items():
        u, v = _grid_to_pixels(geometry.project(points, K, pose, H, W, eps=0.0))
        out[name] = float(torch.maximum((u - u_true).abs(), (v - v_true).abs()).max())
    return out


@pytest.mark.parametrize("centred", [True, False])
def test_rectified_pose_is_exact(centred: bool):
    res = _crop_view_residuals(centred)
    assert res["rectified"] < 1e-4, res
    assert res["unrectified"] > 0.5, res
    assert res["printed"] > 0.5, res


def test_rectification_matrix_is_scaled_crop_intrinsics():
    """R_C = K^-1 K_crop / f_s, with K_crop from the geometry module's resize and crop."""
    batch = 4
    K = _intrinsics(batch, centred=False)
    params = sample_resize_crop(batch, (H, W), generator=torch.Generator().manual_seed(3))
    R_C = rectification_matrix(K, params, (H, W)).numpy()
    for i in range(batch):
        s = float(params.scale[i])
        K_np = K[i].numpy()
        K_crop = geometry.crop_intrinsics(
            geometry.scale_intrinsics(K_np, s, s), float(params.x0[i]), float(params.y0[i])
        )
        np.testing.assert_allclose(R_C[i], np.linalg.inv(K_np) @ K_crop / s, atol=1e-12)


def test_rectify_identity_crop_keeps_pose():
    params = ResizeCropParams(
        scale=torch.ones(2, dtype=torch.float64),
        x0=torch.zeros(2, dtype=torch.int64),
        y0=torch.zeros(2, dtype=torch.int64),
    )
    _, _, T = _scene(2, seed=1)
    for centred in (True, False):
        out = rectify_pose(T, _intrinsics(2, centred), params, (H, W))
        torch.testing.assert_close(out, T, rtol=0, atol=1e-12)


def _render_plane(n, d, K, T_t_to_x, height, width):
    """Image ``(B, 1, h, w)`` of a smooth texture painted on the plane (target-frame coords),
    seen by the camera whose pose relative to the target is ``T_t_to_x``."""
    b = K.shape[0]
    rays = torch.linalg.inv(K) @ geometry.pixel_grid(height, width, dtype=torch.float64)
    R, t = T_t_to_x[:, :3, :3], T_t_to_x[:, :3, 3:]
    # Points z r in camera x are R^T (z r - t) in the target frame; solve n . X = d for z.
    n_x = (R @ n[:, :, None]).squeeze(-1)
    z = (d + (n[:, :, None] * (R.transpose(1, 2) @ t)).sum(1).squeeze(-1))[:, None] / (
        n_x[:, :, None] * rays
    ).sum(1)
    pts = R.transpose(1, 2) @ (rays * z[:, None] - t)
    X, Y, Z = pts.unbind(1)
    tex = 0.5 + 0.2 * torch.sin(2.1 * X + 0.7 * Z) + 0.2 * torch.cos(1.7 * Y - 0.5 * Z)
    return tex.reshape(b, 1, height, width)


def test_crop_view_photometric_error():
    """Render the plane into both views, Resize-Crop both, warp the crop source into the crop
    target with depth / f_s and the unchanged K: low error for the rectified pose only."""
    batch, h, w = 3, 48, 64
    K = torch.tensor([[56.0, 0.0, 31.5], [0.0, 56.0, 23.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    K = K.expand(batch, 3, 3).clone()
    n, d, T = _scene(batch, seed=5)
    eye = torch.eye(4, dtype=torch.float64).repeat(batch, 1, 1)
    target = _render_plane(n, d, K, eye, h, w)
    source = _render_plane(n, d, K, T, h, w)
    params = sample_resize_crop(batch, (h, w), generator=torch.Generator().manual_seed(5))
    target_rc, source_rc = apply_resize_crop(target, params), apply_resize_crop(source, params)

    xs, ys = crop_source_coords(params, (h, w))
    z, _ = _plane_depth(
        n, d, K, xs[:, None, :].expand(batch, h, w), ys[:, :, None].expand(batch, h, w)
    )
    depth_rc = (z / params.scale[:, None, None])[:, None]

    # Pixels whose true correspondence lies well inside the crop source.
    grid = geometry.project(
        geometry.backproject(depth_rc, torch.linalg.inv(K)),
        K,
        rectify_pose(T, K, params, (h, w)),
        h,
        w,
    )
    inside = (grid.abs() < 1 - 4 / w).all(-1)[:, None]

    def error(pose):
        warped = geometry.warp(source_rc, depth_rc, pose, K)
        return float((warped - target_rc).abs()[inside].mean())

    rectified, unrectified = error(rectify_pose(T, K, params, (h, w))), error(T)
    assert rectified < 0.01, rectified
    assert unrectified > 5 * rectified, (rectified, unrectified)


def test_apply_resize_crop_matches_interpolate_then_crop():
    g = torch.Generator().manual_seed(2)
    images = torch.rand(4, 3, H, W, generator=g, dtype=torch.float64)
    params = sample_resize_crop(4, (H, W), generator=g)
    out = apply_resize_crop(images, params)
    assert out.shape == images.shape
    for i in range(4):
        s = float(params.scale[i])
        big = F.interpolate(
            images[i : i + 1],
            scale_factor=s,
            mode="bilinear",
            align_corners=False,
            recompute_scale_factor=False,
        )
        assert big.shape[-2:] == canvas_size((H, W), s)
        x0, y0 = int(params.x0[i]), int(params.y0[i])
        torch.testing.assert_close(out[i : i + 1], big[..., y0 : y0 + H, x0 : x0 + W])


def test_apply_resize_crop_pixel_mapping():
    """On a ramp image equal to its column coordinate, the crop view shows eq. (a)."""
    params = ResizeCropParams(
        scale=torch.tensor([1.5, 1.9], dtype=torch.float64),
        x0=torch.tensor([7, 0]),
        y0=torch.tensor([3, 21]),
    )
    ramp = torch.arange(W, dtype=torch.float64).expand(2, 1, H, W)
    x, _ = crop_source_coords(params, (H, W))
    expected = x.clamp(0, W - 1)[:, None, None, :].expand(2, 1, H, W)
    torch.testing.assert_close(apply_resize_crop(ramp, params), expected)


def test_sample_resize_crop_ranges_and_seed():
    a = sample_resize_crop(64, (H, W), generator=torch.Generator().manual_seed(9))
    b = sample_resize_crop(64, (H, W), generator=torch.Generator().manual_seed(9))
    assert torch.equal(a.scale, b.scale) and torch.equal(a.x0, b.x0) and torch.equal(a.y0, b.y0)
    assert bool(((a.scale >= 1.2) & (a.scale <= 2.0)).all())
    for s, x0, y0 in zip(a.scale.tolist(), a.x0.tolist(), a.y0.tolist(), strict=True):
        ch, cw = canvas_size((H, W), s)
        assert 0 <= x0 <= cw - W and 0 <= y0 <= ch - H


def test_crop_box_outside_canvas_is_rejected():
    params = ResizeCropParams(
        scale=torch.tensor([1.2], dtype=torch.float64), x0=torch.tensor([7]), y0=torch.tensor([0])
    )  # canvas is 38 wide: x0 <= 6
    with pytest.raises(ValueError, match="does not fit"):
        apply_resize_crop(torch.zeros(1, 1, H, W), params)


# --------------------------------------------------------------------------------------------
# Splitting-Permuting


def _algorithm_1(image: np.ndarray, r_h: float, r_v: float) -> np.ndarray:
    """Paper Algorithm 1, transcribed line by line on a (c, h, w) array."""
    _, h, w = image.shape
    T, I_sp = image.copy(), image.copy()
    T[:, h - int(h * r_h) :, :] = image[:, : int(h * r_h), :]
    T[:, : h - int(h * r_h), :] = image[:, int(h * r_h) :, :]
    I_sp[:, :, w - int(w * r_v) :] = T[:, :, : int(w * r_v)]
    I_sp[:, :, : w - int(w * r_v)] = T[:, :, int(w * r_v) :]
    return I_sp


def test_split_permute_hand_example():
    image = torch.arange(12.0).reshape(1, 1, 3, 4)
    params = split_permute_params(torch.tensor([0.5]), torch.tensor([0.6]), (3, 4))
    assert params.rows.tolist() == [1] and params.cols.tolist() == [2]  # int(1.5), int(2.4)
    expected = torch.tensor([[6.0, 7, 4, 5], [10, 11, 8, 9], [2, 3, 0, 1]])
    assert torch.equal(apply_split_permute(image, params)[0, 0], expected)


@pytest.mark.parametrize("hw", [(5, 7), (13, 9), (24, 32), (1, 3)])
def test_split_permute_matches_algorithm_1_and_restores(hw: tuple[int, int]):
    g = torch.Generator().manual_seed(hw[0] * 100 + hw[1])
    ratios_h = torch.cat(
        [torch.tensor([0.1, 0.9, 0.1, 0.9]), 0.1 + 0.8 * torch.rand(6, generator=g)]
    )
    ratios_v = torch.cat(
        [torch.tensor([0.1, 0.9, 0.9, 0.1]), 0.1 + 0.8 * torch.rand(6, generator=g)]
    )
    images = torch.rand(len(ratios_h), 3, *hw, generator=g)
    params = split_permute_params(ratios_h, ratios_v, hw)
    out = apply_split_permute(images, params)
    for i, (r_h, r_v) in enumerate(
        zip(params.ratio_h.tolist(), params.ratio_v.tolist(), strict=True)
    ):
        np.testing.assert_array_equal(out[i].numpy(), _algorithm_1(images[i].numpy(), r_h, r_v))
    assert torch.equal(restore_split_permute(out, params), images)
    # Restore also applies to maps with another channel count (a predicted depth).
    depth = images[:, :1]
    assert torch.equal(restore_split_permute(apply_split_permute(depth, params), params), depth)


def test_sample_split_permute_ranges_and_seed():
    a = sample_split_permute(256, (H, W), generator=torch.Generator().manual_seed(4))
    b = sample_split_permute(256, (H, W), generator=torch.Generator().manual_seed(4))
    assert torch.equal(a.rows, b.rows) and torch.equal(a.cols, b.cols)
    for r in (a.ratio_h, a.ratio_v):
        assert bool(((r >= 0.1) & (r <= 0.9)).all())
    assert a.rows.min() >= math.floor(0.1 * H) and a.rows.max() <= math.floor(0.9 * H)
    assert a.cols.min() >= math.floor(0.1 * W) and a.cols.max() <= math.floor(0.9 * W)
