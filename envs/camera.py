"""Simulated cameras: intrinsics and poses read from MuJoCo, and an RGB + exact-depth renderer.

What leaves this module is in the documented conventions (``docs/conventions.md``): ``K`` in
pixels (OpenCV pixel centres), ``T_world_cam`` camera-to-world in the OpenCV camera frame
(x right, y down, z forward), planar z-depth in metres with 0 where nothing was hit.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from depth.geometry import intrinsics_from_fovy, make_pose
from envs.gl import gl_context_class

# MuJoCo cameras look down their -z axis with +y up; OpenCV cameras look down +z with +y down.
MJ_TO_CV = np.diag([1.0, -1.0, -1.0])

#: Near clipping plane in metres. Depth is exact from ``NEAR_M`` up to the far plane.
NEAR_M = 0.05
#: Default far plane in metres; geometry beyond it reads as depth 0, like the sky.
FAR_M = 100.0


def camera_id(model: mujoco.MjModel, camera: int | str) -> int:
    """Index of a camera given by name or index, with a clear error when absent."""
    if isinstance(camera, str):
        cid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cid < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"camera {camera!r} is not in the model; cameras: {names}")
        return cid
    if not 0 <= camera < model.ncam:
        raise ValueError(f"camera index {camera} out of range [0, {model.ncam})")
    return int(camera)


def camera_intrinsics(
    model: mujoco.MjModel, camera: int | str, height: int, width: int
) -> np.ndarray:
    """``K`` (3x3, pixels) of a MuJoCo camera rendered at ``height`` x ``width``.

    From ``fovy`` (square pixels, centred principal point), or, when the camera sets
    ``sensorsize``, from its focal length and principal-point offset (``intrinsic``), both in
    length units, as MuJoCo builds its frustum: ``fx = focal_x * W / sensor_w``,
    ``cx = W / 2 - principal_x * W / sensor_w - 0.5`` and ``cy = H / 2 - principal_y * H /
    sensor_h - 0.5`` (signs measured against rendered markers in ``tests/envs/test_conventions.py``).
    """
    cid = camera_id(model, camera)
    sensor = model.cam_sensorsize[cid]
    if sensor[0] > 0 and sensor[1] > 0:
        fx_len, fy_len, px_len, py_len = model.cam_intrinsic[cid]
        sx, sy = width / sensor[0], height / sensor[1]
        return np.array(
            [
                [fx_len * sx, 0.0, width / 2.0 - px_len * sx - 0.5],
                [0.0, fy_len * sy, height / 2.0 - py_len * sy - 0.5],
                [0.0, 0.0, 1.0],
            ]
        )
    return intrinsics_from_fovy(float(model.cam_fovy[cid]), height, width)


def camera_pose(data: mujoco.MjData, camera: int | str) -> np.ndarray:
    """``T_world_cam`` (4x4): the camera-to-world transform in the OpenCV camera frame.

    Needs ``data`` after ``mj_forward`` (or ``mj_kinematics``) for the current state."""
    cid = camera_id(data.model, camera)
    R_mj = data.cam_xmat[cid].reshape(3, 3)
    return make_pose(R_mj @ MJ_TO_CV, data.cam_xpos[cid])


def set_clip_planes(model: mujoco.MjModel, near: float = NEAR_M, far: float = FAR_M) -> None:
    """Set MuJoCo's clip planes (stored relative to the model extent) to metres."""
    if not 0 < near < far:
        raise ValueError(f"need 0 < near < far, got near={near}, far={far}")
    extent = float(model.stat.extent)
    model.vis.map.znear = near / extent
    model.vis.map.zfar = far / extent


@dataclass(frozen=True)
class Frame:
    """One rendered view. ``rgb`` uint8 (H, W, 3); ``depth`` float32 (H, W) metres, 0 = none
    (None when the render was asked for RGB alone)."""

    rgb: np.ndarray
    depth: np.ndarray | None


class CameraRenderer:
    """Off-screen renderer that returns RGB and exact planar depth.

    One GL context and scene serve both images: the scene is updated once, then rendered lit
    for RGB and flat for depth. Depth uses MuJoCo's reversed-z buffer and is linearised in
    float64, which keeps it exact to ~1e-5 relative from ``near`` to ``far``.

    Args:
        model: the compiled model; its clip planes are set to ``near``/``far`` metres and its
            off-screen buffer is enlarged to fit ``width`` x ``height`` if needed.
        height, width: image size in pixels.
        near, far: clip planes in metres. Geometry beyond ``far`` reads as depth 0.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        height: int,
        width: int,
        near: float = NEAR_M,
        far: float = FAR_M,
        max_geom: int = 20000,
    ) -> None:
        if height <= 0 or width <= 0:
            raise ValueError(f"image size must be positive, got {height}x{width}")
        self.model, self.height, self.width = model, int(height), int(width)
        self.near, self.far = float(near), float(far)
        set_clip_planes(model, near, far)
        model.vis.global_.offwidth = max(int(model.vis.global_.offwidth), self.width)
        model.vis.global_.offheight = max(int(model.vis.global_.offheight), self.height)
        self.backend, ctx_cls = gl_context_class()
        self._gl = ctx_cls(self.width, self.height)
        self._gl.make_current()
        self._ctx = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._ctx)
        self._ctx.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        self._option = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), np.uint8)
        self._zbuf = np.empty((self.height, self.width), np.float32)
        # Reversed-z perspective: window depth z -> metric depth d = b / (z + a), in float32
        # coefficients as OpenGL's frustum matrix holds them (see MuJoCo's Renderer).
        zn, zf = np.float32(self.near), np.float32(self.far)
        c = -(zf + zn) / (zf - zn)
        d = -(np.float32(2) * zf * zn) / (zf - zn)
        self._a = float(np.float32(-0.5) * c - np.float32(0.5))
        self._b = float(np.float32(-0.5) * d)

    def intrinsics(self, camera: int | str) -> np.ndarray:
        """``K`` of ``camera`` at this renderer's image size."""
        return camera_intrinsics(self.model, camera, self.height, self.width)

    def render(self, data: mujoco.MjData, camera: int | str, depth: bool = True) -> Frame:
        """Render ``camera`` for the state in ``data`` (kinematics must be up to date);
        ``depth=False`` skips the depth pass (about half of a frame's time)."""
        self._update_scene(data, camera)
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._ctx)
        rgb = np.flipud(self._rgb).copy()
        return Frame(rgb=rgb, depth=self._depth_pass() if depth else None)

    def render_depth(self, data: mujoco.MjData, camera: int | str) -> np.ndarray:
        """The depth of :meth:`render` alone (the same pass, the same values), without the
        lit RGB pass: about half the time of a frame."""
        self._update_scene(data, camera)
        return self._depth_pass()

    def _update_scene(self, data: mujoco.MjData, camera: int | str) -> None:
        self._cam.fixedcamid = camera_id(self.model, camera)
        self._gl.make_current()
        mujoco.mjv_updateScene(
            self.model, data, self._option, None, self._cam, mujoco.mjtCatBit.mjCAT_ALL, self._scene
        )

    def _depth_pass(self) -> np.ndarray:
        # Depth from its own flat-shaded pass: the lit pass draws planes with a polygon
        # offset (for shadows and reflections) that biases their depth by up to ~1 %, and it
        # draws the skybox into the depth buffer. The segmentation pass does neither.
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        mujoco.mjr_render(self._rect, self._scene, self._ctx)
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        mujoco.mjr_readPixels(None, self._zbuf, self._rect, self._ctx)
        z = np.flipud(self._zbuf).astype(np.float64)
        with np.errstate(divide="ignore"):
            depth = self._b / (z + self._a)
        # Nothing drawn (z at the far plane, i.e. 0 in reversed z) means sky: depth 0.
        depth[(z <= 0.0) | ~np.isfinite(depth) | (depth >= self.far * (1 - 1e-6))] = 0.0
        return depth.astype(np.float32)

    def close(self) -> None:
        if getattr(self, "_gl", None) is not None:
            self._gl.make_current()
            self._ctx.free()
            self._gl.free()
            self._gl = None

    def __enter__(self) -> CameraRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        # At interpreter shutdown the GL library, and module globals such as contextlib, may
        # already be gone: nothing to report then (a bare try needs no global).
        try:
            self.close()
        except Exception:  # noqa: BLE001
            return  # at shutdown there is no one left to tell
