"""``simdepth eval-depth`` and ``simdepth compare``: subprocess runs on a tiny generated dataset
and an untrained checkpoint, numbers checked against a hand-run MetricAccumulator, the exact
depth scored through the same code path, resolution adaptation, figures, and bad input."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from _cli import run_cli
from _depth_helpers import one_torch_thread

from depth.checkpoint import save_checkpoint
from depth.compare import comparison_table
from depth.estimator import DepthEstimator
from depth.eval_report import COLUMN_TITLES, write_report
from depth.evaluation import CURVE_BINS, EvalSample, curve_edges, evaluate
from depth.figures import (
    SERIES_COLOURS,
    example_grid_size,
    line_plot,
    nice_ticks,
    panel_size,
    scatter_plot,
    spread_sparse,
)
from depth.metrics import HIGHER_IS_BETTER, METRIC_NAMES, MetricAccumulator, MetricConfig
from depth.networks import build_depth_net
from depth.protocols import get_protocol
from depth.readers.sim import SimDataset
from envs.generate import GenerateConfig, generate
from simdepth.cli import main

REPO = Path(__file__).resolve().parents[2]
H, W = 64, 96


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    with one_torch_thread():
        yield


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """A 64x96 street dataset (4 test frames) and untrained relative and metric checkpoints."""
    root = tmp_path_factory.mktemp("evaldepth")
    data = root / "street"
    cfg = GenerateConfig(
        scene="street", sequences=3, frames=4, height=H, width=W, val_sequences=1, test_sequences=1
    )
    generate(cfg, data, progress=False)
    torch.manual_seed(0)
    net = build_depth_net("resnet18", "unet", full_scale=False)
    rel = save_checkpoint(root / "tiny_m.pth", net, height=H, width=W, use_stereo=False)
    metric = save_checkpoint(root / "tiny_ms.pth", net, height=H, width=W, use_stereo=True)
    return root, data, rel, metric


def _cli(*argv):
    return run_cli(*argv, timeout=120)


def _hand_run(data: Path, est: DepthEstimator, config: MetricConfig) -> dict:
    """The summary a user gets by running the protocol by hand on every test image."""
    ds = SimDataset(data)
    protocol = get_protocol("sim", ds.scene)
    acc = MetricAccumulator(config)
    for seq, i, side in ds.split("test"):
        image = protocol.prepare_image(ds.rgb(seq, i, side), est.input_size)
        pred = est.predict(image)[0]
        acc.add_result(protocol.evaluate(ds.depth(seq, i, side), pred, config))
    return acc.summary()


def _assert_same_numbers(report: dict, expected: dict) -> None:
    for group in ("metrics", "pooled"):
        for k in METRIC_NAMES:
            assert report[group][k] == pytest.approx(float(expected[group][k]), rel=1e-9), (
                group,
                k,
            )
    for k in ("ratio_median", "ratio_rel_std", "ratio_p05", "ratio_p95"):
        assert report["scaling"][k] == pytest.approx(float(expected["scaling"][k]), rel=1e-9)
    assert len(report["bins"]) == len(expected["bins"])
    for got, want in zip(report["bins"], expected["bins"], strict=True):
        assert got["n_pixels"] == want["n_pixels"]
        for k in METRIC_NAMES:
            if want[k] is None:
                assert got[k] is None
            else:
                assert got[k] == pytest.approx(float(want[k]), rel=1e-9)
    for k in ("dbe_acc", "dbe_comp"):
        assert report["boundary"][k] == pytest.approx(float(expected["boundary"][k]), rel=1e-9)


@pytest.fixture(scope="module")
def cli_report(setup):
    root, data, rel, _ = setup
    out = root / "report_m"
    res = _cli(
        "eval-depth", "--checkpoint", rel, "--data", data, "--protocol", "sim", "--out", out,
        "--figures", "3",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    return out, res


def test_eval_depth_subprocess_matches_hand_run(setup, cli_report):
    _, data, rel, _ = setup
    out, res = cli_report
    assert "eval-depth sim-street" in res.stderr  # the progress bar
    assert "4 images under sim-street" in res.stdout
    for name in ("metrics.json", "report.md", "examples.png", "abs_rel_vs_distance.png"):
        assert (out / name).is_file(), name
    report = json.loads((out / "metrics.json").read_text())
    assert report["n_images"] == 4 and report["protocol"]["name"] == "sim-street"
    assert report["checkpoint"]["scale"] == "relative" and report["checkpoint"]["model_type"] == "M"
    assert report["eval"]["median_scaling"] is True  # the default for M models
    assert report["eval"]["input_size"] == [H, W]
    assert [p["name"] for p in report["per_image"]] == [
        f"{s} {i} {side}" for s, i, side in SimDataset(data).split("test")
    ]
    protocol = get_protocol("sim", "street")
    expected = _hand_run(data, DepthEstimator.from_checkpoint(rel), protocol.metric_config("M"))
    _assert_same_numbers(report, expected)

    curve = report["abs_rel_by_distance"]
    assert len(curve) == CURVE_BINS and curve[-1]["hi"] == 80.0
    assert sum(b["n_pixels"] for b in curve) == report["n_pixels"]

    md = (out / "report.md").read_text()
    header = "|  | " + " | ".join(COLUMN_TITLES[c] for c in protocol.columns) + " |"
    assert header in md  # the paper's column order, then log10
    row = " | ".join(f"{report['metrics'][c]:.3f}" for c in protocol.columns)
    assert f"| mean over images | {row} |" in md
    assert "## Errors by distance" in md and "| 40–80 |" in md
    assert "## Depth boundaries (iBims-1)" in md
    assert f"{report['boundary']['dbe_acc']:.2f}" in md

    grid = cv2.imread(str(out / "examples.png"))
    assert grid.shape[:2] == example_grid_size(3, panel_size((H, W)))
    assert cv2.imread(str(out / "abs_rel_vs_distance.png")).shape == (400, 640, 3)


def test_oracle_scores_perfectly_through_the_same_path(setup, tmp_path):
    _, data, _, _ = setup
    ds = SimDataset(data)
    protocol = get_protocol("sim", ds.scene)
    samples = [
        EvalSample(f"{s} {i}", ds.rgb(s, i, side), ds.depth(s, i, side))
        for s, i, side in ds.split("test")
    ]
    truth = {s.rgb.tobytes(): s.depth for s in samples}

    def oracle(rgb):  # the exact depth of the image it is given
        return truth[rgb.tobytes()]

    for median in (True, False):
        ev = evaluate(
            samples, oracle, protocol, protocol.metric_config("M", median_scaling=median),
            progress=False,
        )  # fmt: skip
        m = ev.accumulator.summary()["metrics"]
        assert m["abs_rel"] == 0 and m["rmse"] == 0 and m["sq_rel"] == 0 and m["log10"] == 0
        assert m["delta1"] == 1 and m["delta3"] == 1
    report = write_report(tmp_path / "oracle", ev, {})
    assert report["scaling"]["ratio_median"] == 1.0 and report["scaling"]["ratio_rel_std"] == 0.0
    assert all(b["abs_rel"] in (0.0, None) for b in report["bins"])
    assert all(b["abs_rel"] in (0.0, None) for b in report["abs_rel_by_distance"])
    assert report["boundary"]["dbe_acc"] == 0 and report["boundary"]["dbe_comp"] == 0
    assert (tmp_path / "oracle" / "examples.png").is_file()


def test_input_size_override_runs_the_network_at_that_size(setup):
    _, _, rel, _ = setup
    est = DepthEstimator.from_checkpoint(rel, input_size=(64, 128))
    assert est.input_size == (64, 128) and (est.meta.height, est.meta.width) == (H, W)
    # The same as a checkpoint trained at 64x128 with these weights.
    as_trained = DepthEstimator(est.net, dataclasses.replace(est.meta, height=64, width=128))
    seen = []
    hook = est.net.register_forward_pre_hook(lambda _m, inp: seen.append(tuple(inp[0].shape)))
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), np.uint8)
    try:
        depth = est.predict(rgb)
    finally:
        hook.remove()
    assert seen == [(1, 3, 64, 128)] and depth.shape == (1, H, W)
    np.testing.assert_array_equal(depth, as_trained.predict(rgb))
    for bad in ((16, 64), (32,)):
        with pytest.raises(ValueError, match="input_size"):
            DepthEstimator.from_checkpoint(rel, input_size=bad)


@pytest.fixture(scope="module")
def adapted_report(setup):
    """The relative checkpoint evaluated at 64x128 instead of its 64x96 (in-process CLI)."""
    root, data, rel, _ = setup
    out = root / "report_64x128"
    argv = ["eval-depth", "--checkpoint", rel, "--data", data, "--protocol", "sim", "--out", out]
    assert main([*map(str, argv), "--input-size", "64x128", "--no-progress"]) == 0
    return out


def test_eval_depth_resolution_adaptation_and_metric_default(setup, adapted_report, capsys):
    root, data, rel, metric = setup
    out = adapted_report
    report = json.loads((out / "metrics.json").read_text())
    assert report["eval"]["input_size"] == [64, 128]
    assert report["checkpoint"]["train_size"] == [H, W]
    est = DepthEstimator.from_checkpoint(rel, input_size=(64, 128))
    protocol = get_protocol("sim", "street")
    _assert_same_numbers(report, _hand_run(data, est, protocol.metric_config("M")))
    assert "96x64 (trained at 96x64)" not in (out / "report.md").read_text()
    assert "128x64 (trained at 96x64)" in (out / "report.md").read_text()

    out_ms = root / "report_ms"
    argv = ["eval-depth", "--checkpoint", metric, "--data", data, "--protocol", "sim"]
    argv += ["--out", out_ms, "--max-images", "2", "--figures", "0", "--no-progress"]
    assert main(list(map(str, argv))) == 0
    report = json.loads((out_ms / "metrics.json").read_text())
    assert report["checkpoint"]["scale"] == "metric"
    assert report["eval"]["median_scaling"] is False and report["scaling"]["mode"] == "fixed"
    assert report["n_images"] == 2 and not (out_ms / "examples.png").exists()
    capsys.readouterr()


def test_compare_two_reports(cli_report, adapted_report, tmp_path):
    first, _ = cli_report
    second = adapted_report
    out = tmp_path / "compare.md"
    res = _cli("compare", first, second, "--out", out)
    assert res.returncode == 0, res.stderr
    table = out.read_text()
    assert table in res.stdout
    lines = table.splitlines()
    protocol = get_protocol("sim", "street")
    assert lines[0].endswith(" | ".join(COLUMN_TITLES[c] for c in protocol.columns) + " |")
    assert lines[2].startswith("| report_m | `tiny_m` | sim-street | median | 96x64 | 4 |")
    assert lines[3].startswith("| report_64x128 | `tiny_m` | sim-street | median | 128x64 | 4 |")
    reports = [json.loads((d / "metrics.json").read_text()) for d in (first, second)]
    for j, c in enumerate(protocol.columns):
        values = [r["metrics"][c] for r in reports]
        best = max(values) if c in HIGHER_IS_BETTER else min(values)
        for row, v in zip(lines[2:4], values, strict=True):
            cell = row.split(" | ")[6 + j].strip(" |")
            assert cell == (f"**{v:.3f}**" if v == best else f"{v:.3f}")
    assert "different protocols" not in table

    other = json.loads((first / "metrics.json").read_text())
    other["protocol"]["name"] = "kitti-eigen"
    assert "different protocols (kitti-eigen, sim-street)" in comparison_table(
        [("a", reports[0]), ("b", other)]
    )


def test_bad_input(setup, tmp_path, capsys):
    root, data, rel, _ = setup
    base = ["eval-depth", "--out", str(tmp_path / "r")]

    def fails(*argv, message):
        assert main([*base, *map(str, argv)]) == 2
        err = capsys.readouterr().err
        assert message in err, err

    fails("--checkpoint", tmp_path / "none.pth", "--data", data, "--protocol", "sim",
          message="not found")  # fmt: skip
    fails("--checkpoint", rel, "--data", data, "--protocol", "kitti", message="unknown protocol")
    empty = tmp_path / "empty"
    empty.mkdir()
    fails("--checkpoint", rel, "--data", empty, "--protocol", "sim",
          message="not a simdepth dataset")  # fmt: skip
    fails("--checkpoint", rel, "--data", tmp_path / "missing", "--protocol", "sim",
          message="no such file or folder")  # fmt: skip
    fails("--checkpoint", rel, "--data", data, "--protocol", "sim", "--split-file", rel,
          message="--split-file is not used by --protocol sim")  # fmt: skip
    fails("--checkpoint", rel, "--data", data, "--protocol", "sim", "--split", "nope",
          message="no split 'nope'")  # fmt: skip
    fails("--checkpoint", rel, "--data", data, "--protocol", "sim", "--input-size", "64",
          message="HxW")  # fmt: skip
    fails("--checkpoint", rel, "--data", empty, "--protocol", "kitti-eigen",
          message="needs --split-file")  # fmt: skip
    fails("--checkpoint", rel, "--data", data, "--protocol", "make3d",
          message="not a Make3D folder")  # fmt: skip
    assert not (tmp_path / "r").exists()

    assert main(["compare", str(tmp_path / "nowhere")]) == 2
    assert "no eval-depth report" in capsys.readouterr().err
    (empty / "metrics.json").write_text("[1, 2]")
    assert main(["compare", str(empty)]) == 2
    assert "not an eval-depth report" in capsys.readouterr().err


def _hand_run_real(samples, protocol, est: DepthEstimator) -> dict:
    acc = MetricAccumulator(protocol.metric_config("M"))
    for s in samples:
        pred = est.predict(protocol.prepare_image(s.rgb, est.input_size))[0]
        acc.add_result(protocol.evaluate(s.depth, pred, acc.config))
    return acc.summary()


def test_real_protocols_through_the_cli(setup, tmp_path, capsys):
    """kitti-eigen (velodyne projected on the fly, Garg crop, sparse figure) and nyuv2 (the
    PNG layout, Eigen crop, nearest resize) on tiny trees in the datasets' on-disk formats."""
    from test_readers import make_kitti_tree

    from depth.readers.kitti import iter_kitti
    from depth.readers.nyuv2 import iter_nyuv2

    _, _, rel, _ = setup
    est = DepthEstimator.from_checkpoint(rel)
    kitti = tmp_path / "kitti"
    make_kitti_tree(kitti)
    out = tmp_path / "kitti_report"
    argv = ["eval-depth", "--checkpoint", rel, "--data", kitti, "--protocol", "kitti-eigen"]
    argv += ["--split-file", kitti / "test_files.txt", "--out", out, "--no-progress"]
    assert main(list(map(str, argv))) == 0
    report = json.loads((out / "metrics.json").read_text())
    protocol = get_protocol("kitti-eigen")
    expected = _hand_run_real(
        iter_kitti(kitti, kitti / "test_files.txt", gt="velodyne"), protocol, est
    )
    assert report["n_images"] == 2 and report["n_pixels"] == 3 and "boundary" not in report
    for k in METRIC_NAMES:
        assert report["metrics"][k] == pytest.approx(float(expected["metrics"][k]), rel=1e-9)
    assert cv2.imread(str(out / "examples.png")) is not None

    nyu = tmp_path / "nyu"
    (nyu / "rgb").mkdir(parents=True)
    (nyu / "depth").mkdir()
    rng = np.random.default_rng(2)
    for k in range(2):
        depth_mm = np.tile(np.linspace(1000, 6000, 640), (480, 1)).astype(np.uint16)
        depth_mm[200:300, 250:400] = 1500 + 500 * k  # a box in front of a slanted wall
        cv2.imwrite(str(nyu / "depth" / f"{k:04d}.png"), depth_mm)
        cv2.imwrite(
            str(nyu / "rgb" / f"{k:04d}.png"), rng.integers(0, 256, (480, 640, 3), np.uint8)
        )
    out = tmp_path / "nyu_report"
    argv = ["eval-depth", "--checkpoint", rel, "--data", nyu, "--protocol", "nyuv2"]
    assert main([*map(str, argv), "--out", str(out), "--no-progress"]) == 0
    report = json.loads((out / "metrics.json").read_text())
    protocol = get_protocol("nyuv2")
    expected = _hand_run_real(iter_nyuv2(nyu), protocol, est)
    assert report["n_images"] == 2 and report["n_pixels"] == 2 * 427 * 561
    for k in METRIC_NAMES:
        assert report["metrics"][k] == pytest.approx(float(expected["metrics"][k]), rel=1e-9)
    assert report["boundary"]["dbe_acc"] == pytest.approx(float(expected["boundary"]["dbe_acc"]))
    assert report["protocol"]["columns"] == ["abs_rel", "sq_rel", "rmse", "delta1"]
    capsys.readouterr()


# --------------------------------------------------------------------------------------------
# The core on a real-data protocol, and the figure helpers


def test_core_with_crops_and_known_scale():
    """kitti-eigen on synthetic images: the network-size prediction is resized to the true
    depth and scored in the Garg crop; a constant prediction at half the true depth is perfect
    after median scaling and 0.5 off under a known scale."""
    protocol = get_protocol("kitti-eigen")
    rng = np.random.default_rng(1)
    samples = [
        EvalSample(str(k), rng.integers(0, 256, (100, 320, 3), np.uint8), np.full((100, 320), 10.0))
        for k in range(3)
    ]
    seen = []

    def half(rgb):
        seen.append(rgb.shape)
        return np.full(rgb.shape[:2], 5.0)

    ev = evaluate(
        samples, half, protocol, protocol.metric_config("M"), input_size=(64, 192),
        n_examples=1, total=3, progress=False,
    )  # fmt: skip
    assert seen == [(64, 192, 3)] * 3
    assert ev.accumulator.summary()["metrics"]["abs_rel"] == pytest.approx(0.0, abs=1e-12)
    ex = ev.examples[0]
    rows, cols = protocol.eval_crop.slices((100, 320))
    assert ex.gt.shape == (rows.stop - rows.start, cols.stop - cols.start)
    # the same region of the 64x192 network input
    r0, r1 = round(rows.start * 64 / 100), round(rows.stop * 64 / 100)
    c0, c1 = round(cols.start * 192 / 320), round(cols.stop * 192 / 320)
    assert ex.rgb.shape == (r1 - r0, c1 - c0, 3)
    np.testing.assert_allclose(ex.pred, 10.0)  # shown as scored: median-scaled

    ev = evaluate(samples, half, protocol, protocol.metric_config("MS"), progress=False)
    assert ev.accumulator.summary()["metrics"]["abs_rel"] == pytest.approx(0.5)
    assert curve_edges(get_protocol("kitti-benchmark"))[-1] == 80.0  # no cap: the clamp


def test_figure_helpers():
    np.testing.assert_allclose(nice_ticks(0, 80), [0, 20, 40, 60, 80])
    np.testing.assert_allclose(nice_ticks(0, 0.37), [0, 0.1, 0.2, 0.3])  # step 0.37 / 6 -> 0.1
    np.testing.assert_allclose(nice_ticks(0, 0.25), [0, 0.05, 0.1, 0.15, 0.2, 0.25])
    assert panel_size((375, 1242)) == (145, 480) and panel_size((64, 96)) == (128, 192)
    plot = line_plot(
        [1, 2, 3], [0.1, None, 0.3], x_max=4, x_label="x", y_label="y", title="t", size=(200, 300)
    )
    assert plot.shape == (200, 300, 3) and plot.dtype == np.uint8
    series = [("a", [(0.1, 0.5, "p"), (9.0, 1.0, "beyond")]), ("b", [(0.2, 0.2, "")])]
    scatter = scatter_plot(series, x_max=1.0, y_max=1.0, x_label="x", y_label="y", title="t")
    assert scatter.shape == (440, 720, 3)
    for colour in SERIES_COLOURS[:2]:  # each series drawn in its colour
        assert (scatter == colour).all(-1).sum() > 20
    values = np.zeros((7, 7))
    valid = np.zeros((7, 7), bool)
    values[3, 3], valid[3, 3] = 2.0, True
    grown, mask = spread_sparse(values, valid, 1)
    assert mask.sum() == 9 and (grown[mask] == 2.0).all()
