"""depth.metrics on hand-computed arrays."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import torch

from depth.metrics import (
    DBE_MAX_DIST_PX,
    METRIC_NAMES,
    STREET_BINS,
    MetricAccumulator,
    MetricConfig,
    boundary_errors,
    compute_metrics,
    depth_boundary_errors,
    depth_edges,
    depth_errors,
    depth_range_fit,
    evaluate_dataset,
    evaluate_image,
    valid_mask,
)

GT = np.array([[1.0, 2.0], [4.0, 8.0]])


def _cfg(**kw) -> MetricConfig:
    kw.setdefault("median_scaling", False)
    return MetricConfig(**kw)


def test_perfect_prediction_gives_zero_errors_and_delta_one() -> None:
    m = depth_errors(GT, GT)
    for k in METRIC_NAMES:
        assert m[k] == (1.0 if k.startswith("delta") else 0.0), k


def test_twice_the_truth() -> None:
    m = depth_errors(GT, 2 * GT)
    assert m["abs_rel"] == pytest.approx(1.0)
    assert m["sq_rel"] == pytest.approx(GT.mean())  # (2g - g)^2 / g = g
    assert m["rmse"] == pytest.approx(math.sqrt((GT**2).mean()))
    assert m["rmse_log"] == pytest.approx(math.log(2))
    assert m["log10"] == pytest.approx(math.log10(2))
    assert m["rmse_log10"] == pytest.approx(math.log10(2))
    # ratio 2 exceeds 1.25, 1.5625 and 1.953125
    assert (m["delta1"], m["delta2"], m["delta3"]) == (0.0, 0.0, 0.0)


def test_median_scaling_makes_a_scaled_truth_perfect() -> None:
    r = evaluate_image(GT, 2 * GT, _cfg(median_scaling=True))
    assert r.ratio == pytest.approx(0.5)
    assert r.metrics["abs_rel"] == pytest.approx(0.0, abs=1e-15)
    assert r.metrics["delta1"] == 1.0
    # without it the same prediction is off by 100 %
    assert evaluate_image(GT, 2 * GT, _cfg()).metrics["abs_rel"] == pytest.approx(1.0)


def test_known_scale_factor_replaces_median_scaling() -> None:
    r = evaluate_image(GT, GT / 5.4, _cfg(scale_factor=5.4))
    assert r.metrics["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    assert r.ratio == pytest.approx(1.0)


def test_delta_thresholds_at_known_ratios() -> None:
    gt = np.ones(4)
    pred = np.array([1.0, 1.2, 1.5, 1.9])  # ratios 1, 1.2, 1.5, 1.9
    m = depth_errors(gt, pred)
    assert (m["delta1"], m["delta2"], m["delta3"]) == (0.5, 0.75, 1.0)
    # the ratio is symmetric: under-estimates count alike
    m = depth_errors(gt, 1.0 / pred)
    assert (m["delta1"], m["delta2"], m["delta3"]) == (0.5, 0.75, 1.0)


def test_log10_and_its_rmse_differ() -> None:
    m = depth_errors(np.array([1.0, 1.0]), np.array([10.0, 1.0]))
    assert m["log10"] == pytest.approx(0.5)
    assert m["rmse_log10"] == pytest.approx(math.sqrt(0.5))


def test_per_image_average_differs_from_pixel_pooling() -> None:
    acc = MetricAccumulator(_cfg())
    acc.add(np.array([[1.0]]), np.array([[2.0]]))  # one pixel, abs_rel 1
    acc.add(np.ones((1, 3)), np.ones((1, 3)))  # three pixels, abs_rel 0
    s = acc.summary()
    assert s["metrics"]["abs_rel"] == pytest.approx(0.5)
    assert s["pooled"]["abs_rel"] == pytest.approx(0.25)
    assert s["n_images"] == 2 and s["n_pixels"] == 4


def test_depth_range_slope_is_the_exponent_of_a_power_law() -> None:
    """pred = c * gt**a has slope a whatever c and however images split the pixels; a
    constant prediction has 0, and an image of one depth leaves the fit undefined."""
    far = np.array([[3.0, 5.0, 7.5, 9.0]])
    acc = MetricAccumulator(_cfg())
    acc.add(GT, 2.0 * GT**0.5)
    acc.add(far, 2.0 * far**0.5)
    fit = acc.summary()["depth_range"]
    assert fit["slope"] == pytest.approx(0.5, abs=1e-12)
    assert fit["intercept"] == pytest.approx(math.log(2.0), abs=1e-12)
    # median scaling moves one image's intercept, not its slope
    median = evaluate_dataset([(far, 2.0 * far**1.5)], _cfg(median_scaling=True))
    assert median["depth_range"]["slope"] == pytest.approx(1.5, abs=1e-12)
    assert evaluate_dataset([(GT, GT)], _cfg())["depth_range"]["slope"] == pytest.approx(1.0)
    flat = evaluate_dataset([(GT, np.full_like(GT, 3.0))], _cfg())["depth_range"]
    assert flat["slope"] == pytest.approx(0.0, abs=1e-12)
    assert depth_range_fit(evaluate_image(np.full((2, 2), 4.0), GT, _cfg()).log_sums) == {
        "slope": None,
        "intercept": None,
    }


def test_caps_select_pixels_and_clamp_predictions() -> None:
    gt = np.array([0.0, 5e-4, 5.0, 85.0, np.nan])
    assert valid_mask(gt, 1e-3, 80.0).tolist() == [False, False, True, False, False]
    r = evaluate_image(gt, np.full(5, 5.0), _cfg())
    assert r.n_pixels == 1 and r.metrics["abs_rel"] == 0.0
    # a prediction of 100 m is clamped to the 80 m cap: |50 - 80| / 50
    r = evaluate_image(np.array([50.0]), np.array([100.0]), _cfg())
    assert r.metrics["abs_rel"] == pytest.approx(0.6)
    r = evaluate_image(np.array([50.0]), np.array([100.0]), _cfg(clamp_max=None))
    assert r.metrics["abs_rel"] == pytest.approx(1.0)


def test_mask_argument_restricts_pixels() -> None:
    pred = GT.copy()
    pred[0, 0] = 3.0
    mask = np.array([[False, True], [True, True]])
    assert evaluate_image(GT, pred, _cfg(), mask).metrics["abs_rel"] == 0.0


def test_ratio_statistics() -> None:
    gt = np.full((2, 2), 4.0)
    acc = MetricAccumulator(_cfg(median_scaling=True))
    for divisor in (2.0, 4.0, 1.0):
        acc.add(gt, gt / divisor)
    sc = acc.summary()["scaling"]
    ratios = np.array([2.0, 4.0, 1.0])
    assert sc["mode"] == "median"
    assert sc["ratio_median"] == pytest.approx(2.0)
    assert sc["ratio_std"] == pytest.approx(ratios.std())
    assert sc["ratio_rel_std"] == pytest.approx((ratios / 2.0).std())
    assert sc["ratio_p05"] == pytest.approx(np.percentile(ratios, 5))
    assert sc["ratio_p95"] == pytest.approx(np.percentile(ratios, 95))
    assert acc.summary()["metrics"]["abs_rel"] == pytest.approx(0.0, abs=1e-15)


def test_distance_bins_pool_pixels_by_true_depth() -> None:
    gt = np.array([[5.0, 15.0, 30.0]])
    pred = gt * np.array([1.0, 1.1, 1.2])
    s = evaluate_dataset([(gt, pred), (gt, pred)], _cfg(bin_edges=STREET_BINS))
    bins = s["bins"]
    assert [(b["lo"], b["hi"]) for b in bins] == [(0, 10), (10, 20), (20, 40), (40, 80)]
    assert bins[0]["abs_rel"] == pytest.approx(0.0)
    assert bins[1]["abs_rel"] == pytest.approx(0.1)
    assert bins[2]["abs_rel"] == pytest.approx(0.2)
    assert bins[1]["n_pixels"] == 2 and bins[1]["n_images"] == 2
    assert bins[3]["n_pixels"] == 0 and bins[3]["abs_rel"] is None


def _step(col: int, shape: tuple[int, int] = (40, 60)) -> np.ndarray:
    d = np.full(shape, 10.0)
    d[:, col:] = 30.0
    return d


def test_boundary_errors_zero_for_a_perfect_prediction() -> None:
    gt = _step(30)
    assert depth_edges(gt).sum() == gt.shape[0]  # one vertical edge line
    acc, comp = depth_boundary_errors(gt, gt)
    assert (acc, comp) == (0.0, 0.0)
    # scale-invariant: a median-scaled prediction has the same edges
    assert depth_boundary_errors(gt, 3.0 * gt) == (0.0, 0.0)


def test_boundary_errors_of_a_shifted_edge_equal_the_shift() -> None:
    acc, comp = depth_boundary_errors(_step(30), _step(33))
    assert acc == pytest.approx(3.0)
    assert comp == pytest.approx(3.0)


def test_boundary_errors_edge_cases() -> None:
    flat = np.full((20, 20), 5.0)
    assert depth_boundary_errors(flat, flat) is None  # no true edge: skipped
    gt_edges = np.zeros((20, 40), dtype=bool)
    gt_edges[:, 2] = True
    far = np.zeros_like(gt_edges)
    far[:, 30] = True  # 28 px away: beyond the 10 px neighbourhood
    assert boundary_errors(gt_edges, far) == (DBE_MAX_DIST_PX, DBE_MAX_DIST_PX)
    none = np.zeros_like(gt_edges)
    assert boundary_errors(gt_edges, none) == (DBE_MAX_DIST_PX, DBE_MAX_DIST_PX)


def test_boundary_errors_hand_computed_chamfer() -> None:
    gt_edges = np.zeros((10, 30), dtype=bool)
    gt_edges[:, 5] = True
    pred = np.zeros_like(gt_edges)
    pred[:, 7] = True  # 2 px off
    pred[:, 25] = True  # 20 px off: not in accuracy, truncated to 10 in completeness
    acc, comp = boundary_errors(gt_edges, pred)
    assert acc == pytest.approx(2.0)
    # pred->gt: 10 * 2 + 10 * 10; gt->pred: 10 * 2; over 20 + 10 edge pixels
    assert comp == pytest.approx((20 + 100 + 20) / 30)


def test_summary_is_json_and_float64() -> None:
    cfg = _cfg(median_scaling=True, bin_edges=STREET_BINS, boundary=True)
    acc = MetricAccumulator(cfg)
    acc.add(_step(30), 2 * _step(31))
    acc.add(_step(20), _step(20))
    s = acc.summary(per_image=True)
    json.loads(json.dumps(s))
    assert all(type(v) is np.float64 for v in s["metrics"].values())
    assert s["boundary"]["n_images"] == 2
    assert s["boundary"]["dbe_acc"] == pytest.approx(0.5)
    assert len(s["per_image"]) == 2


def test_compute_metrics_takes_batches_and_tensors() -> None:
    gt = torch.tensor(np.stack([GT, GT]))[:, None]  # (B, 1, H, W)
    m = compute_metrics(gt, 2 * gt, median_scaling=True, max_depth=80.0)
    assert m["abs_rel"] == pytest.approx(0.0, abs=1e-15)
    m = compute_metrics(GT, 2 * GT, median_scaling=False)
    assert m["abs_rel"] == pytest.approx(1.0)


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError):
        evaluate_image(GT, GT[:1], _cfg())
    with pytest.raises(ValueError):
        evaluate_image(GT, -GT, _cfg())
    with pytest.raises(ValueError):
        evaluate_image(np.zeros((2, 2)), GT, _cfg())
    with pytest.raises(ValueError):
        MetricAccumulator(_cfg()).summary()


def test_markdown_table() -> None:
    from simdepth.io import markdown_table

    lines = markdown_table(["a", "b"], [["0.123", "-"]])
    assert lines == ["| a | b |", "|---|---|", "| 0.123 | - |"]
