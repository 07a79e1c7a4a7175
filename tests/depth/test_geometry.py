"""Unit tests of depth.geometry: intrinsics helpers, poses, warping."""

import numpy as np
import pytest
import torch

from depth import geometry as G


def test_fovy_intrinsics_known_values():
    K = G.intrinsics_from_fovy(90.0, 100, 200)
    assert K[0, 0] == pytest.approx(50.0) and K[1, 1] == pytest.approx(50.0)
    assert K[0, 2] == pytest.approx(99.5) and K[1, 2] == pytest.approx(49.5)
    with pytest.raises(ValueError, match="fovy"):
        G.intrinsics_from_fovy(0.0, 10, 10)


def test_resize_maps_pixel_edges_and_centres():
    K = G.intrinsics_from_fovy(40.0, 192, 640)
    K2 = G.resize_intrinsics(K, (192, 640), (96, 320))
    # The centred principal point stays at the centre of the smaller image.
    assert K2[0, 2] == pytest.approx(159.5) and K2[1, 2] == pytest.approx(47.5)
    assert K2[0, 0] == pytest.approx(K[0, 0] / 2)
    # A 3-D point projects to the resized pixel (x + 0.5) * s - 0.5.
    X = np.array([[0.7, -0.2, 5.0]])
    p, p2 = G.project_points(X, K), G.project_points(X, K2)
    assert np.allclose(p2, (p + 0.5) * 0.5 - 0.5)


def test_crop_shifts_principal_point():
    K = G.intrinsics_from_fovy(40.0, 192, 640)
    Kc = G.crop_intrinsics(K, 100, 30)
    X = np.array([[0.7, -0.2, 5.0], [-1.0, 0.3, 9.0]])
    assert np.allclose(G.project_points(X, Kc), G.project_points(X, K) - [100, 30])


def test_relative_pose_maps_target_points_into_source():
    rng = np.random.default_rng(0)
    R1, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R2, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R1 *= np.linalg.det(R1)
    R2 *= np.linalg.det(R2)
    Tw_t, Tw_s = G.make_pose(R1, [1, 2, 3]), G.make_pose(R2, [-1, 0, 2])
    X_world = rng.normal(size=(5, 3))
    X_t = G.transform_points(G.invert_pose(Tw_t), X_world)
    X_s = G.transform_points(G.invert_pose(Tw_s), X_world)
    assert np.allclose(G.transform_points(G.relative_pose(Tw_t, Tw_s), X_t), X_s)
    assert np.allclose(G.invert_pose(Tw_t) @ Tw_t, np.eye(4))


def test_warp_identity_and_pose_vectors():
    img = torch.rand(2, 3, 12, 16)
    depth = torch.full((2, 1, 12, 16), 4.0)
    K = torch.tensor(G.intrinsics_from_fovy(60.0, 12, 16), dtype=torch.float32).expand(2, 3, 3)
    out = G.warp(img, depth, torch.eye(4).expand(2, 4, 4), K)
    assert torch.allclose(out, img, atol=1e-5)
    aa = torch.tensor([[0.0, 0.0, np.pi / 2]])
    R = G.axis_angle_to_matrix(aa)[0]
    assert torch.allclose(R @ torch.tensor([1.0, 0, 0]), torch.tensor([0.0, 1, 0]), atol=1e-6)
    T = G.pose_vec_to_matrix(aa, torch.tensor([[1.0, 2, 3]]))
    Ti = G.pose_vec_to_matrix(aa, torch.tensor([[1.0, 2, 3]]), invert=True)
    assert torch.allclose(T @ Ti, torch.eye(4), atol=1e-6)


def test_disp_to_depth_range():
    scaled, depth = G.disp_to_depth(torch.tensor([0.0, 1.0]), 0.1, 100.0)
    assert torch.allclose(depth, torch.tensor([100.0, 0.1]))
    assert torch.allclose(scaled, 1 / depth)
