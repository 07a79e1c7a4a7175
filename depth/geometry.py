"""Camera geometry, in one place: intrinsics, poses, back-projection, projection, disparity.

Conventions (see ``docs/conventions.md``, tested in ``tests/envs/test_conventions.py``):

* Camera frame is OpenCV's: x right, y down, z forward.
* ``T_world_cam`` is a 4x4 camera-to-world transform. ``T_t_to_s`` maps points in the target
  camera frame into the source camera frame: ``T_t_to_s = inv(T_world_s) @ T_world_t``.
* ``K`` is in pixels with the pixel-centre convention of OpenCV: the centre of pixel column ``u``
  (0-based) is at ``x = u``; the image spans ``[-0.5, W - 0.5]``. A resize by ``s`` therefore maps
  ``x -> (x + 0.5) * s - 0.5`` (what ``cv2.resize`` and ``F.interpolate(align_corners=False)`` do).
* Depth is planar z-depth in metres; 0 marks "no depth" (sky, or invalid).

NumPy functions work on single matrices; torch functions work on batches with shapes in their
docstrings and take the batch size from the input.
"""

from __future__ import annotations

import math

import numpy as np
import torch
import torch.nn.functional as F

# --------------------------------------------------------------------------------------------
# Intrinsics (NumPy, 3x3 in pixels)


def intrinsics_from_fovy(fovy_deg: float, height: int, width: int) -> np.ndarray:
    """Pinhole ``K`` of a camera with vertical field of view ``fovy_deg`` and square pixels,
    principal point at the image centre: ``fx = fy = (H / 2) / tan(fovy / 2)``,
    ``cx = W / 2 - 0.5``, ``cy = H / 2 - 0.5``."""
    if not 0.0 < fovy_deg < 180.0:
        raise ValueError(f"fovy must be in (0, 180) degrees, got {fovy_deg}")
    f = 0.5 * height / math.tan(math.radians(fovy_deg) / 2.0)
    return np.array(
        [[f, 0.0, width / 2.0 - 0.5], [0.0, f, height / 2.0 - 0.5], [0.0, 0.0, 1.0]],
        dtype=np.float64,
    )


def scale_intrinsics(K: np.ndarray, sx: float, sy: float) -> np.ndarray:
    """``K`` of the image resized by factors ``sx`` (width) and ``sy`` (height).

    Exact for resizes that align pixel edges (``cv2.resize``, ``align_corners=False``)."""
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 0] *= sx
    out[1, 1] *= sy
    out[0, 2] = (out[0, 2] + 0.5) * sx - 0.5
    out[1, 2] = (out[1, 2] + 0.5) * sy - 0.5
    return out


def resize_intrinsics(
    K: np.ndarray, src_hw: tuple[int, int], dst_hw: tuple[int, int]
) -> np.ndarray:
    """``K`` of an image resized from ``src_hw = (H, W)`` to ``dst_hw = (h, w)``."""
    return scale_intrinsics(K, dst_hw[1] / src_hw[1], dst_hw[0] / src_hw[0])


def crop_intrinsics(K: np.ndarray, x0: float, y0: float) -> np.ndarray:
    """``K`` of the crop whose top-left pixel is pixel ``(x0, y0)`` of the original image."""
    out = np.array(K, dtype=np.float64, copy=True)
    out[0, 2] -= x0
    out[1, 2] -= y0
    return out


# --------------------------------------------------------------------------------------------
# Poses (NumPy, 4x4)


def make_pose(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """4x4 rigid transform from a 3x3 rotation and a translation."""
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t).reshape(3)
    return T


def invert_pose(T: np.ndarray) -> np.ndarray:
    """Inverse of a 4x4 rigid transform (exact for rotations, no general matrix inverse)."""
    R = T[:3, :3]
    return make_pose(R.T, -R.T @ T[:3, 3])


def relative_pose(T_world_t: np.ndarray, T_world_s: np.ndarray) -> np.ndarray:
    """``T_t_to_s``: maps points in the target camera frame into the source camera frame."""
    return invert_pose(T_world_s) @ T_world_t


def project_points(points_cam: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Pixel coordinates ``(N, 2)`` of camera-frame points ``(N, 3)`` (z > 0 assumed)."""
    p = np.asarray(points_cam, dtype=np.float64) @ np.asarray(K, dtype=np.float64).T
    return p[:, :2] / p[:, 2:3]


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to points ``(N, 3)``."""
    return np.asarray(points) @ T[:3, :3].T + T[:3, 3]


# --------------------------------------------------------------------------------------------
# Batched warping (torch)


def pixel_grid(height: int, width: int, device=None, dtype=torch.float32) -> torch.Tensor:
    """Homogeneous pixel coordinates ``(3, H*W)``: rows ``x = u``, ``y = v``, ``1``."""
    v, u = torch.meshgrid(
        torch.arange(height, device=device, dtype=dtype),
        torch.arange(width, device=device, dtype=dtype),
        indexing="ij",
    )
    return torch.stack([u.reshape(-1), v.reshape(-1), torch.ones_like(u).reshape(-1)], 0)


def backproject(depth: torch.Tensor, inv_K: torch.Tensor) -> torch.Tensor:
    """Camera-frame points ``(B, 3, H*W)`` of a depth map ``(B, 1, H, W)``; ``inv_K`` is
    ``(B, 3, 3)`` (or ``(B, 4, 4)``, of which the top-left 3x3 is used)."""
    b, _, h, w = depth.shape
    rays = inv_K[:, :3, :3] @ pixel_grid(h, w, depth.device, depth.dtype).unsqueeze(0)
    return rays * depth.reshape(b, 1, h * w)


def project(
    points: torch.Tensor,
    K: torch.Tensor,
    T: torch.Tensor,
    height: int,
    width: int,
    eps: float = 1e-7,
) -> torch.Tensor:
    """Sampling grid ``(B, H, W, 2)`` in ``grid_sample``'s ``[-1, 1]`` coordinates
    (``align_corners=False``) for points ``(B, 3, H*W)`` moved by ``T`` ``(B, 4, 4)`` and
    projected by ``K`` ``(B, 3, 3)`` (or 4x4)."""
    b = points.shape[0]
    cam = T[:, :3, :3] @ points + T[:, :3, 3:4]
    pix = K[:, :3, :3] @ cam
    xy = pix[:, :2] / (pix[:, 2:3] + eps)
    x = (xy[:, 0] + 0.5) / width * 2.0 - 1.0
    y = (xy[:, 1] + 0.5) / height * 2.0 - 1.0
    return torch.stack([x, y], -1).reshape(b, height, width, 2)


def warp(
    source: torch.Tensor, depth: torch.Tensor, T_t_to_s: torch.Tensor, K: torch.Tensor
) -> torch.Tensor:
    """Synthesise the target view from ``source`` ``(B, C, H, W)`` with the target's ``depth``
    ``(B, 1, H, W)``, the relative pose ``T_t_to_s`` ``(B, 4, 4)`` and intrinsics ``K``
    ``(B, 3, 3)``: paper eq. (2), bilinear sampling with border padding."""
    h, w = depth.shape[-2:]
    # In float32 even under autocast, which would round the matrix products to bf16 (pixel
    # coordinates of 320 wide are spaced 2 apart in bf16).
    with torch.autocast(depth.device.type, enabled=False):
        K3 = K[:, :3, :3].float()
        grid = project(backproject(depth.float(), torch.linalg.inv(K3)), K3, T_t_to_s.float(), h, w)
        return F.grid_sample(
            source.float(), grid, mode="bilinear", padding_mode="border", align_corners=False
        )


# --------------------------------------------------------------------------------------------
# Disparity and pose parameterisation (torch)


def disp_to_depth(
    disp: torch.Tensor, min_depth: float = 0.1, max_depth: float = 100.0
) -> tuple[torch.Tensor, torch.Tensor]:
    """Map a sigmoid output ``disp`` in [0, 1] linearly onto inverse depth in
    ``[1 / max_depth, 1 / min_depth]`` (Monodepth2). Returns ``(scaled_disp, depth)``."""
    min_disp, max_disp = 1.0 / max_depth, 1.0 / min_depth
    scaled = min_disp + (max_disp - min_disp) * disp
    return scaled, 1.0 / scaled


def axis_angle_to_matrix(axis_angle: torch.Tensor) -> torch.Tensor:
    """Rotation matrices ``(B, 3, 3)`` from axis-angle vectors ``(B, 3)`` (Rodrigues)."""
    angle = axis_angle.norm(dim=-1, keepdim=True).clamp_min(1e-7)
    axis = axis_angle / angle
    x, y, z = axis.unbind(-1)
    zero = torch.zeros_like(x)
    skew = torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(-1, 3, 3)
    s, c = torch.sin(angle)[..., None], torch.cos(angle)[..., None]
    eye = torch.eye(3, dtype=axis_angle.dtype, device=axis_angle.device).expand_as(skew)
    return eye + s * skew + (1.0 - c) * (skew @ skew)


def pose_vec_to_matrix(
    axis_angle: torch.Tensor, translation: torch.Tensor, invert: bool = False
) -> torch.Tensor:
    """4x4 transforms ``(B, 4, 4)`` from axis-angle ``(B, 3)`` and translation ``(B, 3)``.

    ``invert=True`` returns the inverse transform (used for the frame before the target, as
    Monodepth2 does, so that the pose network always sees frames in temporal order)."""
    R = axis_angle_to_matrix(axis_angle)
    t = translation.reshape(-1, 3, 1)
    if invert:
        R = R.transpose(1, 2)
        t = -R @ t
    T = torch.zeros(R.shape[0], 4, 4, dtype=R.dtype, device=R.device)
    T[:, :3, :3] = R
    T[:, :3, 3:] = t
    T[:, 3, 3] = 1.0
    return T
