"""The conventions of docs/conventions.md, checked against the simulator's exact geometry."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from depth.geometry import invert_pose, project_points, transform_points
from depth.readers.sim import SimDataset
from envs.camera import CameraRenderer, camera_intrinsics, camera_pose
from envs.plan import GenerateConfig, plan_sequence, set_rig


def _wall_model(
    distance: float, fovy: float = 60.0, extra: str = "", cam_extra: str = ""
) -> mujoco.MjModel:
    lens = cam_extra or f'fovy="{fovy}"'
    xml = f"""<mujoco><worldbody><light pos="0 0 5" dir="0 0 -1"/>
      <geom type="box" pos="0 {distance + 0.5} 0" size="500 0.5 500" rgba="0.5 0.5 0.5 1"/>
      {extra}
      <camera name="c" pos="0 0 0" xyaxes="1 0 0 0 0 1" {lens}/>
    </worldbody></mujoco>"""
    return mujoco.MjModel.from_xml_string(xml)


@pytest.mark.parametrize("distance", [0.1, 1.0, 7.3, 42.0, 99.0])
def test_depth_of_fronto_parallel_wall_is_exact(distance):
    m = _wall_model(distance)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with CameraRenderer(m, 48, 64) as r:
        depth = r.render(d, "c").depth
    assert depth.dtype == np.float32 and depth.shape == (48, 64)
    # planar z-depth: the same everywhere on a wall facing the camera
    assert np.allclose(depth, distance, rtol=2e-5, atol=1e-5)


def test_beyond_far_plane_is_zero():
    m = _wall_model(150.0)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with CameraRenderer(m, 24, 32) as r:
        assert np.all(r.render(d, "c").depth == 0)


def test_tilted_plane_depth_matches_analytic():
    """A floor 1.5 m below a level camera: depth(v) = 1.5 * fy / (v - cy) below the horizon."""
    xml = """<mujoco><worldbody><geom type="plane" pos="0 0 -1.5" size="200 200 0.1"/>
      <camera name="c" pos="0 0 0" xyaxes="1 0 0 0 0 1" fovy="50"/></worldbody></mujoco>"""
    m = mujoco.MjModel.from_xml_string(xml)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with CameraRenderer(m, 60, 80) as r:
        depth = r.render(d, "c").depth
        K = r.intrinsics("c")
    v = np.arange(40, 60)
    expected = 1.5 * K[1, 1] / (v - K[1, 2])
    assert np.allclose(depth[40:60, :], expected[:, None], rtol=1e-4)


def _ray_depths(model, data, T, K, pixels):
    out = []
    geomid = np.array([-1], np.int32)
    for u, v in pixels:
        ray = T[:3, :3] @ (np.linalg.inv(K) @ [u, v, 1.0])
        dist = mujoco.mj_ray(model, data, T[:3, 3], ray / np.linalg.norm(ray), None, 1, -1, geomid)
        out.append(
            0.0
            if dist < 0 or dist * (1 / np.linalg.norm(ray)) >= 100
            else dist / np.linalg.norm(ray)
        )
    return np.array(out)


@pytest.mark.parametrize("scene", ["street", "indoor"])
def test_rendered_depth_matches_ray_casting(scene):
    cfg = GenerateConfig(
        scene=scene, sequences=1, frames=5, height=96, width=320, stereo=True, seed=3
    )
    plan = plan_sequence(cfg, 0)
    model = plan.scene.model
    data = mujoco.MjData(model)
    set_rig(model, data, plan.trajectory, 2)
    rng = np.random.default_rng(0)
    pixels = np.stack([rng.integers(0, 320, 200), rng.integers(0, 96, 200)], 1)
    with CameraRenderer(model, 96, 320) as r:
        for cam in ("cam2", "cam3"):
            depth = r.render(data, cam).depth
            T, K = camera_pose(data, cam), r.intrinsics(cam)
            ray = _ray_depths(model, data, T, K, pixels)
            got = depth[pixels[:, 1], pixels[:, 0]]
            # Pixels on an object's silhouette may hit either side: compare where both agree
            # on hitting something, and require nearly all samples to match.
            both = (ray > 0) & (got > 0)
            close = np.isclose(got[both], ray[both], rtol=1e-3)
            assert both.sum() > 100 and close.mean() > 0.97, (cam, close.mean())
            assert np.mean((ray > 0) == (got > 0)) > 0.97
            # The depth-only render (environments without an RGB key) is the same pass.
            np.testing.assert_array_equal(r.render_depth(data, cam), depth)


def test_marker_projects_onto_its_rendered_pixel():
    """A small sphere at a known world point lands where K and T_world_cam project it."""
    marker = np.array([1.3, 6.0, 0.7])
    extra = (
        f'<geom name="marker" type="sphere" pos="{marker[0]} {marker[1]} {marker[2]}" size="0.05"/>'
    )
    m = _wall_model(20.0, fovy=45.0, extra=extra)
    # Tilt and move the camera so the test exercises rotation and translation.
    m.cam_pos[0] = [0.4, -0.5, 0.2]
    q = np.zeros(4)
    mujoco.mju_euler2Quat(q, np.array([math.radians(80), math.radians(5), math.radians(-8)]), "xyz")
    m.cam_quat[0] = q
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with CameraRenderer(m, 240, 320) as r:
        depth = r.render(d, "c").depth
        K = r.intrinsics("c")
    T = camera_pose(d, "c")
    X_cam = transform_points(invert_pose(T), marker[None])
    assert X_cam[0, 2] > 0  # in front of the camera (z forward)
    u, v = project_points(X_cam, K)[0]
    ys, xs = np.nonzero(depth < 15.0)
    assert len(xs) > 10
    assert abs(xs.mean() - u) < 0.3 and abs(ys.mean() - v) < 0.3
    # depth at the marker's centre pixel is the sphere's near surface: z - radius (approx.)
    assert depth[round(v), round(u)] == pytest.approx(X_cam[0, 2] - 0.05, abs=0.01)


def test_sensorsize_intrinsics_match_rendering():
    """Cameras defined by focal length, sensor size and principal offset."""
    extra = '<geom name="marker" type="sphere" pos="0.8 6 0.5" size="0.04"/>'
    cam = 'sensorsize="0.0064 0.0048" focal="0.004 0.004" principal="0.0004 -0.0003" resolution="320 240"'
    m = _wall_model(20.0, extra=extra, cam_extra=cam)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    with CameraRenderer(m, 240, 320) as r:
        depth = r.render(d, "c").depth
    K = camera_intrinsics(m, "c", 240, 320)
    assert K[0, 0] == pytest.approx(200.0) and K[1, 1] == pytest.approx(200.0)
    X_cam = transform_points(invert_pose(camera_pose(d, "c")), np.array([[0.8, 6, 0.5]]))
    u, v = project_points(X_cam, K)[0]
    ys, xs = np.nonzero(depth < 15.0)
    assert abs(xs.mean() - u) < 0.3 and abs(ys.mean() - v) < 0.3


def test_camera_frame_is_opencv(street_data):
    """x right, y down, z forward: the camera moves along +z when the car drives on, and the
    right camera sits at +x = baseline in the left camera's frame."""
    ds = SimDataset(street_data)
    seq = ds.split("train")[0][0]
    P = ds.poses(seq)
    moving = [i for i in range(1, len(P)) if np.linalg.norm(P[i, :3, 3] - P[i - 1, :3, 3]) > 0.1]
    assert moving
    i = moving[0]
    step_in_cam = P[i - 1, :3, :3].T @ (P[i, :3, 3] - P[i - 1, :3, 3])
    assert step_in_cam[2] > 0.9 * np.linalg.norm(step_in_cam)
    # y points down: world up (+z) is -y in the camera frame, roughly
    assert (P[i, :3, :3].T @ [0, 0, 1])[1] < -0.9
    T23 = np.array(ds.calib(seq)["T_cam2_cam3"])
    assert np.allclose(T23[:3, 3], [ds.baseline(seq), 0, 0], atol=1e-6)
    assert np.allclose(T23[:3, :3], np.eye(3), atol=1e-6)
    Pr = ds.poses(seq, "r")
    assert np.allclose(np.linalg.inv(P[i]) @ Pr[i], T23, atol=1e-6)
