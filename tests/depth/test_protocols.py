"""depth.protocols: crops, caps, scaling and resizing on hand-computed examples."""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from depth.metrics import METRIC_NAMES, STREET_BINS
from depth.protocols import (
    PROTOCOLS,
    FractionCrop,
    PixelCrop,
    apply_crop,
    get_protocol,
    protocol_names,
    resize_map,
    resize_prediction,
)


def test_every_protocol_names_known_metrics() -> None:
    for p in PROTOCOLS.values():
        assert set(p.columns) <= set(METRIC_NAMES), p.name
    assert protocol_names()[0] == "sim"


def test_sim_resolves_by_scene() -> None:
    assert get_protocol("sim", "street").max_depth == 80.0
    assert get_protocol("sim", "indoor").max_depth == 10.0
    assert get_protocol("sim", "street").bin_edges == STREET_BINS
    assert get_protocol("sim", "indoor").bin_edges == (0.0, 2.0, 4.0, 10.0)
    with pytest.raises(ValueError):
        get_protocol("sim")
    with pytest.raises(ValueError):
        get_protocol("kitti")


def test_scaling_rule_per_model_type() -> None:
    eigen = get_protocol("kitti-eigen")
    assert eigen.metric_config("M").median_scaling
    assert not eigen.metric_config("MS").median_scaling
    assert eigen.metric_config("MS").scale_factor == 1.0
    assert eigen.metric_config("MS", scale_factor=5.4).scale_factor == 5.4
    assert not eigen.metric_config("M", median_scaling=False).median_scaling
    assert get_protocol("nyuv2").metric_config("MS").median_scaling  # NYUv2: always median
    with pytest.raises(ValueError):
        eigen.metric_config("X")  # type: ignore[arg-type]


def test_garg_crop_on_a_kitti_sized_image() -> None:
    rows, cols = get_protocol("kitti-eigen").eval_crop.slices((375, 1242))
    # int(0.40810811 * 375) = 153, int(0.99189189 * 375) = 371,
    # int(0.03594771 * 1242) = 44, int(0.96405229 * 1242) = 1197
    assert (rows.start, rows.stop, cols.start, cols.stop) == (153, 371, 44, 1197)


def test_kitti_eigen_scores_only_inside_the_crop_and_caps() -> None:
    p = get_protocol("kitti-eigen")
    gt = np.zeros((375, 1242))
    gt[200, 600] = 20.0  # inside the crop
    gt[10, 600] = 20.0  # above the crop
    gt[300, 10] = 20.0  # left of the crop
    gt[250, 600] = 85.0  # beyond the 80 m cap
    pred = np.full((375, 1242), 20.0)
    pred[10, 600] = pred[300, 10] = 1.0
    r = p.evaluate(gt, pred, p.metric_config("MS"))
    assert r.n_pixels == 1 and r.metrics["abs_rel"] == 0.0


def test_kitti_benchmark_keeps_far_gt_and_clamps_prediction() -> None:
    p = get_protocol("kitti-benchmark")
    gt = np.zeros((4, 4))
    gt[1, 1] = 90.0
    gt[2, 2] = 10.0
    r = p.evaluate(gt, np.full((4, 4), 90.0), p.metric_config("MS"))
    assert r.n_pixels == 2
    # 90 m clamped to 80: |90 - 80| / 90 and |10 - 80| / 10, averaged
    assert r.metrics["abs_rel"] == pytest.approx((10 / 90 + 7.0) / 2)


def test_make3d_crops_resizes_nearest_and_caps_at_70() -> None:
    p = get_protocol("make3d")
    rgb = np.zeros((2272, 1704, 3), dtype=np.uint8)
    rgb[710:1562] = 255
    img = p.prepare_image(rgb)
    assert img.shape == (852, 1704, 3) and img.min() == 255
    assert p.prepare_image(rgb, (192, 640)).shape == (192, 640, 3)

    gt = np.full((55, 305), 100.0)
    gt[17:38] = 10.0
    gt[20, 5] = 75.0  # beyond the 70 m cap: not scored
    pred = np.full((192, 640), 2.5)
    g, pr = p.prepare(gt, pred)
    assert g.shape == pr.shape == (21, 305)
    r = p.evaluate(gt, pred, p.metric_config("M"))
    assert r.n_pixels == 21 * 305 - 1
    assert r.ratio == pytest.approx(4.0) and r.metrics["abs_rel"] == pytest.approx(0.0)
    # a known-scale model that overshoots is clamped at 70 m: |10 - 70| / 10
    r = p.evaluate(gt, np.full((192, 640), 500.0), p.metric_config("MS"))
    assert r.metrics["abs_rel"] == pytest.approx(6.0)


def test_nyuv2_crops_image_and_depth() -> None:
    p = get_protocol("nyuv2")
    assert p.prepare_image(np.zeros((480, 640, 3), np.uint8)).shape == (427, 561, 3)
    gt = np.zeros((480, 640))
    gt[44:471, 40:601] = 3.0
    g, pr = p.prepare(gt, np.full((192, 256), 1.0))
    assert g.shape == pr.shape == (427, 561) and g.min() == 3.0
    r = p.evaluate(gt, np.full((192, 256), 1.0), p.metric_config("MS"))
    assert r.ratio == pytest.approx(3.0) and r.metrics["rmse"] == pytest.approx(0.0)


def test_cityscapes_top_75_percent_then_centre_crop() -> None:
    p = get_protocol("cityscapes")
    assert p.prepare_image(np.zeros((1024, 2048, 3), np.uint8)).shape == (768, 2048, 3)
    gt = np.full((1024, 2048), 30.0)
    gt[768:] = 1.0  # the ego car: cut away
    gt[:256] = 2.0  # top band: outside the eval crop
    pred = np.full((128, 416), 30.0)
    g, pr = p.prepare(gt, pred)
    assert g.shape == pr.shape == (512, 1664) and g.min() == 30.0
    assert p.evaluate(gt, pred, p.metric_config("MS")).metrics["abs_rel"] == 0.0


def test_crops() -> None:
    x = np.arange(100).reshape(10, 10)
    assert apply_crop(x, PixelCrop(2, 4, None, 3)).tolist() == x[2:4, :3].tolist()
    assert apply_crop(x, None) is x
    frac = FractionCrop(0.25, 0.75, 0.0, 0.5)  # int(2.5) = 2, int(7.5) = 7
    assert apply_crop(x, frac).shape == (5, 5)
    assert FractionCrop(0.25, 0.75, rounding="round").slices((10, 10))[0] == slice(2, 8)


@pytest.mark.parametrize(
    "src,dst", [((192, 640), (375, 1242)), ((192, 640), (21, 305)), ((128, 416), (768, 2048))]
)
@pytest.mark.parametrize(
    "mode,align", [("bilinear", True), ("bilinear", False), ("nearest", False)]
)
def test_resize_matches_torch_interpolate(src, dst, mode, align) -> None:
    if mode == "nearest":
        # Compare picked indices: torch computes them in the input's precision, and network
        # outputs are float32, which is what resize_map reproduces.
        x = np.arange(src[0] * src[1], dtype=np.float64).reshape(src)
        t = torch.from_numpy(x).float()[None, None]
        ref = F.interpolate(t, dst, mode="nearest").double()[0, 0].numpy()
    else:
        x = np.random.default_rng(0).uniform(0.5, 2.0, src)
        t = torch.from_numpy(x)[None, None]
        ref = F.interpolate(t, dst, mode="bilinear", align_corners=align)[0, 0].numpy()
    np.testing.assert_allclose(resize_map(x, dst, mode, align), ref, rtol=1e-12, atol=1e-12)


def test_resize_in_disparity_space() -> None:
    pred = np.array([[1.0, 2.0]])  # disparity 1, 0.5: midpoint 0.75
    out = resize_prediction(pred, (1, 3), "bilinear", True, "disparity")
    np.testing.assert_allclose(out, [[1.0, 1 / 0.75, 2.0]])
    out = resize_prediction(pred, (1, 3), "bilinear", True, "depth")
    np.testing.assert_allclose(out, [[1.0, 1.5, 2.0]])


def test_sim_protocol_ignores_sky_and_scores_boundaries() -> None:
    p = get_protocol("sim", "street")
    gt = np.full((48, 64), 8.0)
    gt[:, 40:] = 30.0  # a depth boundary at column 40
    gt[:10] = 0.0  # sky: no surface
    pred = 2.0 * np.where(gt > 0, gt, 500.0)  # a monocular model, scale off by 2
    acc_cfg = p.metric_config("M")
    r = p.evaluate(gt, pred, acc_cfg)
    assert r.n_pixels == 38 * 64
    assert r.metrics["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert r.dbe is not None and r.dbe[0] == pytest.approx(0.0)
    assert r.bin_counts.tolist() == [38 * 40, 0, 38 * 24, 0]
