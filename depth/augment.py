"""The two augmentations of BDEdepth (paper Algorithm 1): Resizing-Cropping and Splitting-Permuting.

All functions are pure and work on batches ``(B, C, H, W)``; the random parameters are drawn
once per sample (each image of a batch gets its own scale, crop box and split ratios) by the
``sample_*`` functions, which take an optional seeded ``torch.Generator``, and are then applied
with the same values to every frame that needs them.

Conventions are those of :mod:`depth.geometry`: OpenCV camera frame, ``T_t_to_s`` maps
target-frame points into the source frame, pixel ``u`` has its centre at ``x = u``.

Resizing-Cropping (paper eqs. 6-9)
----------------------------------
The image of training size ``(h, w)`` is resized by exactly ``f_s`` along both axes,
``x -> (x + 0.5) * f_s - 0.5`` (what ``F.interpolate(scale_factor=f_s,
recompute_scale_factor=False)`` does), onto a canvas of ``floor(h * f_s) x floor(w * f_s)``
pixels, and the crop of size ``(h, w)`` whose top-left pixel is the integer canvas pixel
``(x0, y0)`` is taken. Keeping the resize exactly isotropic (rather than rounding the canvas
size and resizing to it, which makes the x and y factors differ slightly) keeps the
rectification below exact for the sampled ``f_s``. Crop pixel ``u`` shows the original image at

    x(u) = (u + x0 + 0.5) / f_s - 0.5.                                              (a)

Derivation of the rectified pose. Let ``K`` (focal ``f_x, f_y``, principal point ``c_x, c_y``)
be the intrinsics of the original view. By (a), the crop view is a pinhole camera with focal
``f_s f_x`` and principal point ``c'_x = f_s (c_x - q_x) + c_x``, where
``q_x = (x0 + c_x + 0.5) / f_s - 0.5`` is the point of the original image that the crop view
shows at pixel ``c_x`` (same for y). The crop view is however used with the *unchanged* ``K`` and
with depth ``D / f_s`` (the network's prediction of the upscaled view, paper §III-B). Pixel
``u`` with true depth ``D`` sees the target-frame point

    X = D ((u - c'_x) / (f_s f_x), (v - c'_y) / (f_s f_y), 1),

while back-projecting it with ``K`` and depth ``D / f_s`` gives

    X' = (D / f_s) ((u - c_x) / f_x, (v - c_y) / f_y, 1).

Substituting ``c'_x - c_x = f_s (c_x - q_x)`` gives
``(u - c'_x) / (f_s f_x) = (u - c_x) / (f_s f_x) - (c_x - q_x) / f_x``, so
``X'_x = X_x + ((c_x - q_x) / f_x) X_z`` and ``X'_z = X_z / f_s``: for every pixel and depth,

    X' = R_C X,   R_C = [[1, 0, (c_x - q_x) / f_x],
                         [0, 1, (c_y - q_y) / f_y],
                         [0, 0, 1 / f_s         ]].                                  (b)

The source crop view is built with the same ``f_s`` and box, so the same ``R_C`` relates its
true and its ``K``-and-``D / f_s`` coordinates, and ``K R_C X_s`` projects to the crop-source
pixel of the true point ``X_s`` (both are the crop camera's projection, up to the factor
``1 / f_s`` of the third row, which the perspective division removes). From
``X_s = R X_t + t``, ``X'_s = R_C X_s = (R_C R R_C^-1) X'_t + R_C t``, which is paper eq. (6):

    R^rc = R_C R R_C^-1,   t^rc = R_C t.

Equivalently ``R_C = K^-1 K_crop / f_s`` with ``K_crop`` the crop view's true intrinsics
(``crop_intrinsics(scale_intrinsics(K, f_s, f_s), x0, y0)`` in :mod:`depth.geometry`): using
``K`` and depth ``D / f_s`` amounts to the sheared and scaled 3D space ``X' = R_C X``. ``R^rc`` is
a rotation conjugated by that shear-and-scale, not a rotation; the warp only needs the 4x4
matrix. Findings against the paper's eq. (7):

* the last entry of ``R_C`` is ``1 / f_s``, not the ``f_s`` printed in eq. (7). Only the ratio
  of the last entry to the upper-left ones matters for ``R^rc``, and its absolute value only
  scales ``t^rc``; with ``f_s`` the rectified pose is wrong whenever the camera translates
  along z or rotates (``tests/depth/test_augment.py`` measures both). This derivation agrees with the
  about-``1 / f_s`` the released code is reported to use.
* ``c`` is the principal point of ``K`` and ``q`` its crop-view counterpart mapped back into
  the original image's pixels by (a). For a principal point at the image centre
  ``c̄ = ((w - 1) / 2, (h - 1) / 2)`` (the simulated cameras), ``q`` is the crop-box centre
  mapped back, ``p = (x0 + w / 2) / f_s - 0.5``, as the paper states; in general
  ``c - q = (c̄ - p) + (c - c̄)(1 - 1 / f_s)``, which :func:`rectification_matrix` uses.
* the sign: ``c - q`` is positive when the crop lies left of (above) the centre.

Splitting-Permuting (Algorithm 1)
---------------------------------
With ``a = int(h * r_h)`` and ``b = int(w * r_v)``, Algorithm 1 moves the first ``a`` rows to the
bottom and then the first ``b`` columns to the right: ``I^sp[i, j] = I[(i + a) % h, (j + b) % w]``,
a cyclic shift; :func:`restore_split_permute` shifts back. The integer sizes ``a, b`` are fixed
when the parameters are drawn, so restoring uses exactly the split that was applied.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F

#: Range of the Resizing-Cropping scale factor ``f_s`` (Algorithm 1).
SCALE_RANGE = (1.2, 2.0)
#: Range of the Splitting-Permuting ratios ``r_h, r_v`` (Algorithm 1).
SPLIT_RANGE = (0.1, 0.9)


def _uniform(n: int, low: float, high: float, generator: torch.Generator | None) -> torch.Tensor:
    u = torch.rand(n, generator=generator, dtype=torch.float64)
    return low + (high - low) * u


# --------------------------------------------------------------------------------------------
# Resizing-Cropping


@dataclass(frozen=True)
class ResizeCropParams:
    """Per-sample parameters of Resizing-Cropping (CPU tensors).

    The same parameters are applied to the target and to every source frame of a sample."""

    scale: torch.Tensor
    """``(B,)`` float64: the scale factor ``f_s`` (> 1)."""
    x0: torch.Tensor
    """``(B,)`` int64: left column of the crop box in the resized canvas's pixels."""
    y0: torch.Tensor
    """``(B,)`` int64: top row of the crop box in the resized canvas's pixels."""

    def __len__(self) -> int:
        return self.scale.shape[0]


def canvas_size(image_hw: tuple[int, int], scale: float) -> tuple[int, int]:
    """Size ``(floor(h * f_s), floor(w * f_s))`` of the resized canvas the crop is taken from."""
    h, w = image_hw
    return int(h * scale), int(w * scale)


def sample_resize_crop(
    batch_size: int,
    image_hw: tuple[int, int],
    scale_range: tuple[float, float] = SCALE_RANGE,
    generator: torch.Generator | None = None,
) -> ResizeCropParams:
    """Draw ``f_s ~ U[scale_range]`` and a crop box uniformly among the integer positions
    that fit the ``floor(h f_s) x floor(w f_s)`` canvas, one per sample."""
    h, w = image_hw
    low, high = scale_range
    if low < 1.0 or high < low:
        raise ValueError(f"scale_range must satisfy 1 <= low <= high, got {scale_range}")
    scale = _uniform(batch_size, low, high, generator)
    x0 = torch.empty(batch_size, dtype=torch.int64)
    y0 = torch.empty(batch_size, dtype=torch.int64)
    for i, s in enumerate(scale.tolist()):
        ch, cw = canvas_size(image_hw, s)
        y0[i] = torch.randint(0, ch - h + 1, (1,), generator=generator)[0]
        x0[i] = torch.randint(0, cw - w + 1, (1,), generator=generator)[0]
    return ResizeCropParams(scale=scale, x0=x0, y0=y0)


def _check_boxes(params: ResizeCropParams, image_hw: tuple[int, int]) -> None:
    h, w = image_hw
    for s, x0, y0 in zip(
        params.scale.tolist(), params.x0.tolist(), params.y0.tolist(), strict=True
    ):
        ch, cw = canvas_size(image_hw, s)
        if s < 1.0 or not (0 <= x0 <= cw - w and 0 <= y0 <= ch - h):
            raise ValueError(
                f"crop box ({x0}, {y0}) of size {w}x{h} does not fit the {cw}x{ch} canvas "
                f"of scale {s}"
            )


def crop_source_coords(
    params: ResizeCropParams, image_hw: tuple[int, int], dtype=torch.float64
) -> tuple[torch.Tensor, torch.Tensor]:
    """Original-image pixel coordinates shown by the crop view's pixel columns and rows,
    eq. (a) of the module docstring: ``x (B, w)`` and ``y (B, h)``."""
    h, w = image_hw
    s = params.scale.to(dtype)[:, None]
    u = torch.arange(w, dtype=dtype)[None] + params.x0.to(dtype)[:, None]
    v = torch.arange(h, dtype=dtype)[None] + params.y0.to(dtype)[:, None]
    return (u + 0.5) / s - 0.5, (v + 0.5) / s - 0.5


def apply_resize_crop(images: torch.Tensor, params: ResizeCropParams) -> torch.Tensor:
    """Resize ``images`` ``(B, C, h, w)`` by ``f_s`` and crop the box back to ``(B, C, h, w)``.

    Bilinear, ``align_corners=False``: identical to ``F.interpolate(scale_factor=f_s,
    recompute_scale_factor=False, mode="bilinear")`` followed by the crop, computed in one
    ``grid_sample`` over the crop's pixels only (border padding reproduces the interpolation's
    edge clamping). Also used on depth maps (the crop region of ``D_t``, eq. 12)."""
    b, _, h, w = images.shape
    if len(params) != b:
        raise ValueError(f"{len(params)} crop parameters for a batch of {b}")
    _check_boxes(params, (h, w))
    x, y = crop_source_coords(params, (h, w), dtype=torch.float64)
    gx = ((x + 0.5) / w * 2.0 - 1.0)[:, None, :].expand(b, h, w)
    gy = ((y + 0.5) / h * 2.0 - 1.0)[:, :, None].expand(b, h, w)
    grid = torch.stack([gx, gy], -1).to(device=images.device, dtype=images.dtype)
    return F.grid_sample(images, grid, mode="bilinear", padding_mode="border", align_corners=False)


def crop_box_in_original(
    params: ResizeCropParams, image_hw: tuple[int, int]
) -> list[tuple[int, int, int, int]]:
    """The region of the original image that each crop view shows, rounded to whole pixels
    as the released code rounds it for the distillation: ``(x, y, w, h)`` per sample with
    ``w = round(W / f_s)``, ``h = round(H / f_s)`` and the corner ``x = round(W x0 / (w_c - 1))``
    (``w_c = floor(W f_s)``, the canvas width; likewise ``y``), moved inside the image where
    rounding would put the box one pixel past its edge. The exact region is
    ``x0 / f_s .. (x0 + W) / f_s`` in pixel-edge coordinates, eq. (a)."""
    h, w = image_hw
    boxes = []
    for s, x0, y0 in zip(
        params.scale.tolist(), params.x0.tolist(), params.y0.tolist(), strict=True
    ):
        ch, cw = canvas_size(image_hw, s)
        bw, bh = min(round(w / s), w), min(round(h / s), h)
        bx, by = min(round(w * x0 / (cw - 1)), w - bw), min(round(h * y0 / (ch - 1)), h - bh)
        boxes.append((bx, by, bw, bh))
    return boxes


def rectification_matrix(
    K: torch.Tensor, params: ResizeCropParams, image_hw: tuple[int, int]
) -> torch.Tensor:
    """``R_C`` ``(B, 3, 3)`` of paper eq. (7) as derived in the module docstring, eq. (b):
    ``[[1, 0, (c_x - q_x) / f_x], [0, 1, (c_y - q_y) / f_y], [0, 0, 1 / f_s]]`` for intrinsics
    ``K`` ``(B, 3, 3)`` (or 4x4) of the original view of size ``image_hw = (h, w)``."""
    h, w = image_hw
    _check_boxes(params, image_hw)
    dtype, device = K.dtype, K.device
    s = params.scale.to(device=device, dtype=dtype)
    x0 = params.x0.to(device=device, dtype=dtype)
    y0 = params.y0.to(device=device, dtype=dtype)
    fx, fy = K[:, 0, 0], K[:, 1, 1]
    cx, cy = K[:, 0, 2], K[:, 1, 2]
    # The paper's quantities: image centre and crop-box centre, in original pixels by eq. (a).
    centre_x, centre_y = (w - 1) / 2.0, (h - 1) / 2.0
    px = (x0 + w / 2.0) / s - 0.5
    py = (y0 + h / 2.0) / s - 0.5
    # c - q = (centre - p) + (c - centre)(1 - 1/f_s); the second term vanishes for a centred K.
    dx = (centre_x - px) + (cx - centre_x) * (1.0 - 1.0 / s)
    dy = (centre_y - py) + (cy - centre_y) * (1.0 - 1.0 / s)
    R_C = torch.zeros(K.shape[0], 3, 3, dtype=dtype, device=device)
    R_C[:, 0, 0] = 1.0
    R_C[:, 1, 1] = 1.0
    R_C[:, 0, 2] = dx / fx
    R_C[:, 1, 2] = dy / fy
    R_C[:, 2, 2] = 1.0 / s
    return R_C


def rectify_pose(
    T_t_to_s: torch.Tensor, K: torch.Tensor, params: ResizeCropParams, image_hw: tuple[int, int]
) -> torch.Tensor:
    """Relative pose ``(B, 4, 4)`` between the Resizing-Cropping views of target and source,
    paper eq. (6): ``R^rc = R_C R R_C^-1``, ``t^rc = R_C t``.

    Exact for the crop views used with the unchanged ``K`` ``(B, 3, 3)`` of the original view
    of size ``image_hw`` and with depth ``D_t / f_s``: warping with
    ``depth.geometry.warp(I_s^rc, D_t^rc, rectify_pose(...), K)`` samples the crop-source pixel
    of each crop-target pixel's true correspondence. The result is generally not rigid."""
    R_C = rectification_matrix(K, params, image_hw).to(T_t_to_s.dtype)
    R_C_inv = torch.linalg.inv(R_C)
    out = torch.zeros_like(T_t_to_s)
    out[:, :3, :3] = R_C @ T_t_to_s[:, :3, :3] @ R_C_inv
    out[:, :3, 3:] = R_C @ T_t_to_s[:, :3, 3:]
    out[:, 3, 3] = 1.0
    return out


# --------------------------------------------------------------------------------------------
# Splitting-Permuting


@dataclass(frozen=True)
class SplitPermuteParams:
    """Per-sample parameters of Splitting-Permuting (CPU tensors)."""

    ratio_h: torch.Tensor
    """``(B,)`` float64: ``r_h``, the fraction of rows moved from the top to the bottom."""
    ratio_v: torch.Tensor
    """``(B,)`` float64: ``r_v``, the fraction of columns moved from the left to the right."""
    rows: torch.Tensor
    """``(B,)`` int64: ``int(h * r_h)``, the number of rows moved."""
    cols: torch.Tensor
    """``(B,)`` int64: ``int(w * r_v)``, the number of columns moved."""

    def __len__(self) -> int:
        return self.rows.shape[0]


def split_permute_params(
    ratio_h: torch.Tensor, ratio_v: torch.Tensor, image_hw: tuple[int, int]
) -> SplitPermuteParams:
    """Parameters for given ratios ``(B,)`` on images of size ``image_hw``, with Algorithm 1's
    ``int()`` truncation."""
    h, w = image_hw
    ratio_h = torch.as_tensor(ratio_h, dtype=torch.float64).reshape(-1)
    ratio_v = torch.as_tensor(ratio_v, dtype=torch.float64).reshape(-1)
    if ((ratio_h < 0) | (ratio_h > 1) | (ratio_v < 0) | (ratio_v > 1)).any():
        raise ValueError("split ratios must lie in [0, 1]")
    rows = torch.tensor([int(h * r) for r in ratio_h.tolist()], dtype=torch.int64)
    cols = torch.tensor([int(w * r) for r in ratio_v.tolist()], dtype=torch.int64)
    return SplitPermuteParams(ratio_h=ratio_h, ratio_v=ratio_v, rows=rows, cols=cols)


def sample_split_permute(
    batch_size: int,
    image_hw: tuple[int, int],
    ratio_range: tuple[float, float] = SPLIT_RANGE,
    generator: torch.Generator | None = None,
) -> SplitPermuteParams:
    """Draw ``r_h, r_v ~ U[ratio_range]`` independently for each sample."""
    ratio_h = _uniform(batch_size, *ratio_range, generator)
    ratio_v = _uniform(batch_size, *ratio_range, generator)
    return split_permute_params(ratio_h, ratio_v, image_hw)


def _cyclic_shift(x: torch.Tensor, rows: torch.Tensor, cols: torch.Tensor) -> torch.Tensor:
    """``out[b, :, i, j] = x[b, :, (i + rows[b]) % H, (j + cols[b]) % W]``."""
    b, c, h, w = x.shape
    if rows.shape[0] != b:
        raise ValueError(f"{rows.shape[0]} split parameters for a batch of {b}")
    rows, cols = rows.to(x.device), cols.to(x.device)
    ri = (torch.arange(h, device=x.device)[None] + rows[:, None]) % h
    ci = (torch.arange(w, device=x.device)[None] + cols[:, None]) % w
    x = x.gather(2, ri[:, None, :, None].expand(b, c, h, w))
    return x.gather(3, ci[:, None, None, :].expand(b, c, h, w))


def apply_split_permute(images: torch.Tensor, params: SplitPermuteParams) -> torch.Tensor:
    """Algorithm 1's Splitting-Permuting of ``images`` ``(B, C, H, W)`` (the target frame
    only): the top ``int(H r_h)`` rows go to the bottom, then the left ``int(W r_v)`` columns
    go to the right."""
    return _cyclic_shift(images, params.rows, params.cols)


def restore_split_permute(
    maps: torch.Tensor, params: SplitPermuteParams, stride: int = 1
) -> torch.Tensor:
    """``Restore()`` of §III-B: put a map ``(B, C, H, W)`` predicted from the split-permuted
    view back into the original layout (the inverse of :func:`apply_split_permute`).

    ``stride``: the map is a decoder output at ``1 / stride`` of the image the split was drawn
    for (a multi-scale decoder); the seam then moves to ``round((H * stride - rows) / stride)``
    of its rows (and likewise columns), as the released code restores its coarser outputs."""
    h, w = maps.shape[-2:]
    if stride == 1:
        return _cyclic_shift(maps, (h - params.rows) % h, (w - params.cols) % w)
    rows = torch.tensor([round((h * stride - int(r)) / stride) % h for r in params.rows.tolist()])
    cols = torch.tensor([round((w * stride - int(c)) / stride) % w for c in params.cols.tolist()])
    return _cyclic_shift(maps, rows, cols)
