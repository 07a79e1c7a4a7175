"""The experiment scripts run end to end at a tiny budget and tabulate what they measured."""

from __future__ import annotations

import json

import numpy as np
import pytest

from experiments import ablation, generalisation
from experiments.common import checkpoint_step

TINY_BUDGET = ["--steps", "2", "--height", "64", "--width", "96", "--batch-size", "2"]


@pytest.mark.slow  # the experiment drivers end to end: `make test-slow`
def test_ablation_rows_train_evaluate_and_tabulate(street_data, tmp_path, capsys):
    out = tmp_path / "ablation"
    rows = ["baseline", "baseline_fs", "ours_no_sd"]
    assert ablation.main(["--data", str(street_data), "--out", str(out), "--rows", *rows,
                          *TINY_BUDGET, "--jobs", "2"]) == 0  # fmt: skip
    for name in rows:
        assert checkpoint_step(out / "seed0" / name) == 2
        cfg = json.loads((out / "seed0" / name / "config.json").read_text())
        assert cfg["max_steps"] == 2 and cfg["seed"] == 0
    # Each row trained what its title says.
    base = json.loads((out / "seed0" / "baseline" / "config.json").read_text())
    fs = json.loads((out / "seed0" / "baseline_fs" / "config.json").read_text())
    no_sd = json.loads((out / "seed0" / "ours_no_sd" / "config.json").read_text())
    assert (base["decoder"], base["full_scale"], base["resize_crop"]) == ("unet", False, False)
    assert (fs["decoder"], fs["full_scale"], fs["resize_crop"]) == ("unet", True, False)
    assert (no_sd["decoder"], no_sd["distill"], no_sd["split_permute"]) == ("grid", False, True)
    # The table holds the reports' numbers.
    table = json.loads((out / "ablation.json").read_text())
    for row in table["rows"]:
        report = json.loads(
            (out / "seed0" / row["name"] / "report_street" / "metrics.json").read_text()
        )
        assert row["abs_rel"] == report["metrics"]["abs_rel"]
        assert f"{row['abs_rel']:.3f}" in (out / "ablation.md").read_text()
    # A second call finds everything done and trains nothing.
    capsys.readouterr()
    assert ablation.main(["--data", str(street_data), "--out", str(out), "--rows", *rows,
                          *TINY_BUDGET]) == 0  # fmt: skip
    assert "[start]" not in capsys.readouterr().out


def test_ablation_with_seeds_tabulates_mean_and_spread(street_data, tmp_path):
    out = tmp_path / "ablation"
    assert ablation.main(["--data", str(street_data), "--out", str(out), "--rows", "baseline",
                          "--seeds", "0", "1", *TINY_BUDGET, "--jobs", "2"]) == 0  # fmt: skip
    seeds = [json.loads((out / f"seed{s}" / "baseline" / "config.json").read_text())["seed"]
             for s in (0, 1)]  # fmt: skip
    assert seeds == [0, 1]
    row = json.loads((out / "ablation.json").read_text())["rows"][0]
    per_seed = [r["abs_rel"] for r in row["seeds"]]
    assert row["abs_rel"] == pytest.approx(sum(per_seed) / 2)
    assert row["abs_rel_std"] == pytest.approx(abs(per_seed[0] - per_seed[1]) / 2)
    assert all(r["spread"] > 0 for r in row["seeds"])  # from the runs' last validation
    assert f"{row['abs_rel']:.3f} ± {row['abs_rel_std']:.3f}" in (out / "ablation.md").read_text()


def test_unknown_ablation_row_is_refused(street_data, tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit):
        ablation.main(["--data", str(street_data), "--out", str(tmp_path), "--rows", "nope"])
    assert "unknown row" in capsys.readouterr().err


@pytest.mark.slow  # the experiment drivers end to end: `make test-slow`
def test_generalisation_table_crosses_worlds(street_data, indoor_data, tmp_path, monkeypatch):
    root = tmp_path / "data"
    root.mkdir()
    (root / "street").symlink_to(street_data)
    (root / "street_variant").symlink_to(street_data)
    (root / "indoor").symlink_to(indoor_data)
    out = tmp_path / "gen"
    assert generalisation.main(["--data-root", str(root), "--street-runs", str(tmp_path / "s"),
                                "--out", str(out), *TINY_BUDGET, "--jobs", "2"]) == 0  # fmt: skip
    results = json.loads((out / "generalisation.json").read_text())["results"]
    assert len(results) == 2 * 2 * 3  # 2 models x 2 training worlds x 3 test sets
    indoor_on_street = next(
        r
        for r in results
        if (r["model"], r["trained_on"], r["test"]) == ("ours", "indoor", "street")
    )
    report = out / "indoor" / "ours" / "report_street" / "metrics.json"
    assert indoor_on_street["abs_rel"] == json.loads(report.read_text())["metrics"]["abs_rel"]
    assert json.loads(report.read_text())["caps"]["max_depth"] == 80.0


def test_a_collapsed_row_is_recorded_scored_and_not_retrained(street_data, tmp_path):
    """A run that stops with "training collapsed" is a result of its row: marked, evaluated
    from its last checkpoint, noted in the table, and skipped on the next call."""
    from experiments.common import Budget, Job, collapsed_at, row_note, train_job

    budget = Budget(steps=2, height=64, width=96, batch_size=2)
    run = tmp_path / "row"
    job = train_job("row", street_data, run, ["--preset", "monodepth2"], budget)
    assert job is not None and job.run == run
    run.mkdir()
    job.log.write_text("...\ntraining collapsed: the disparity has been saturated ...\n")
    assert job.handle_exit(2).startswith("collapsed")
    assert collapsed_at(run) == 0
    assert train_job("row", street_data, run, ["--preset", "monodepth2"], budget) is None
    assert row_note(run, 2) == "collapsed (scored at step 0)"
    other = Job("x", ["true"], tmp_path / "x.log", run=tmp_path / "other")
    other.log.write_text("Traceback: something else\n")
    assert other.handle_exit(1) is None  # any other failure is a failure


def test_a_saturated_checkpoint_is_found_collapsed(street_data, tmp_path):
    import torch

    from depth.checkpoint import save_checkpoint
    from depth.networks import build_depth_net
    from experiments.common import collapsed_at, mark_if_collapsed

    for name, bias in (("healthy", 0.0), ("dead", -60.0)):
        torch.manual_seed(0)
        net = build_depth_net("resnet18", "unet", full_scale=False)
        with torch.no_grad():
            for conv in net.decoder.dispconv.values():
                conv.bias.fill_(bias)
        run = tmp_path / name
        run.mkdir()
        save_checkpoint(run / "last.pth", net, height=64, width=96, use_stereo=False)
        assert mark_if_collapsed(run, street_data) == (name == "dead")
        assert (collapsed_at(run) is not None) == (name == "dead")


@pytest.mark.slow  # the experiment drivers end to end: `make test-slow`
def test_equal_time_rows_share_the_minutes_and_tabulate(street_data, tmp_path, capsys):
    from experiments import equal_time
    from experiments.common import trained_seconds

    out = tmp_path / "eq"
    argv = ["--data", str(street_data), "--out", str(out), "--minutes", "0.05", "--seeds", "0",
            "--height", "64", "--width", "96", "--batch-size", "2", "--val-every", "2"]  # fmt: skip
    assert equal_time.main(argv) == 0
    table = json.loads((out / "equal_time.json").read_text())
    assert [r["name"] for r in table["rows"]] == ["monodepth2", "bdedepth"]
    for row in table["rows"]:
        run = out / "seed0" / row["name"]
        cfg = json.loads((run / "config.json").read_text())
        assert cfg["time_budget_min"] == 0.05 and trained_seconds(run) >= 3.0
        assert cfg["val_every"] == 2
        report = json.loads((run / "report_street" / "metrics.json").read_text())
        assert row["abs_rel"] == report["metrics"]["abs_rel"] and row["steps"] >= 1
        assert row["band_0_10"] == report["bins"][0]["abs_rel"]
    capsys.readouterr()
    assert equal_time.main(argv) == 0  # everything done: nothing trains again
    assert "[start]" not in capsys.readouterr().out


def test_validation_curves_in_training_minutes_from_the_log_or_the_events(tmp_path):
    """The curve's minutes are the log's ``train_seconds``; a run that logged none takes its
    TensorBoard events' times since its first event; the figure draws each run's colour."""
    from torch.utils.tensorboard import SummaryWriter

    from depth.figures import SERIES_COLOURS
    from experiments.equal_time import curve_figure, validation_curve

    logged = tmp_path / "logged"
    logged.mkdir()
    lines = [{"step": 10, "abs_rel": 0.5, "train_seconds": 120.0},
             {"step": 20, "abs_rel": 0.4, "train_seconds": 300.0}]  # fmt: skip
    (logged / "log.jsonl").write_text("".join(json.dumps(x) + "\n" for x in lines))
    assert validation_curve(logged) == [(2.0, 0.5), (5.0, 0.4)]

    old = tmp_path / "old"
    old.mkdir()
    (old / "log.jsonl").write_text(json.dumps({"step": 20, "abs_rel": 0.3}) + "\n")
    writer = SummaryWriter(old / "tb")
    writer.add_scalar("loss/loss", 1.0, 1, walltime=1000.0)
    writer.add_scalar("val/abs_rel", 0.3, 20, walltime=1000.0 + 90.0)
    writer.close()
    resumed = SummaryWriter(old / "tb", filename_suffix=".resumed")  # a second file, later
    resumed.add_scalar("loss/loss", 1.0, 21, walltime=5000.0)
    resumed.add_scalar("val/abs_rel", 0.2, 40, walltime=5000.0 + 60.0)
    resumed.close()
    (a, b) = validation_curve(old)
    assert a == pytest.approx((1.5, 0.3)) and b == pytest.approx((2.5, 0.2))  # pause left out
    assert validation_curve(tmp_path / "none") == []

    image = curve_figure({"a": validation_curve(logged), "b": validation_curve(old)}, 4.0)
    for colour in SERIES_COLOURS[:2]:
        assert (image == colour).all(axis=-1).sum() > 20


def test_equal_time_variants_are_named_rows(tmp_path, capsys):
    from experiments import equal_time

    for name in ("bdedepth", "not-a-name"):
        with pytest.raises(SystemExit):
            equal_time.main(["--out", str(tmp_path), "--variant", name, "--lr 1e-4"])
        assert "must be a new identifier" in capsys.readouterr().err


@pytest.mark.slow  # about a minute; `make test-slow` runs it
def test_train_models_generates_trains_scores_unseen_worlds_and_exports(tmp_path):
    from depth.pretrained import known_models
    from experiments import train_models

    out, models = tmp_path / "m", tmp_path / "models"
    argv = ["--world", "indoor", "--out", str(out), "--minutes", "0.05", "--sequences", "3",
            "--frames", "4", "--unseen-sequences", "1", "--model-dir", str(models),
            "--gen-workers", "1", "--workers", "0"]  # fmt: skip
    assert train_models.main(argv) == 0
    card = json.loads((out / "indoor_card.json").read_text())
    report = json.loads((out / "indoor_unseen_report" / "metrics.json").read_text())
    assert card["metrics"]["abs_rel"] == report["metrics"]["abs_rel"]
    assert "--no-split-permute" in card["train_command"]  # the measured recipe (docs/models.md)
    assert json.loads((out / "indoor" / "config.json").read_text())["split_permute"] is False
    assert report["checkpoint"]["path"].endswith("best.pth") and card["train_minutes"] >= 0.05
    train_seeds = {
        s["scene_seed"]
        for s in json.loads((out / "data" / "indoor" / "manifest.json").read_text())[
            "sequences"
        ].values()
    }
    unseen_seeds = {
        s["scene_seed"]
        for s in json.loads((out / "data" / "indoor_unseen" / "manifest.json").read_text())[
            "sequences"
        ].values()
    }
    assert train_seeds and unseen_seeds and not train_seeds & unseen_seeds
    entry = known_models(models)["indoor"]
    assert entry["scale"] == "metric" and entry["input_size"] == [320, 96]


def test_loss_diagnostics_against_the_true_poses(indoor_robot_data, tmp_path, capsys):
    """The diagnostics of a one-step MS model: every band's fractions are fractions, the
    pixels are the frames' valid ones, and the temporal warp with the exact depth and the
    simulator's true pose matches far better than no warp (the pose convention is right)."""
    from depth.train import TrainConfig, train
    from experiments import loss_diagnostics

    run = tmp_path / "run"
    train(TrainConfig(data=str(indoor_robot_data), out=str(run), mode="MS", height=96,
                      width=320, batch_size=2, max_steps=1, workers=0, preload=False,
                      progress=False, val_split=""))  # fmt: skip
    out = tmp_path / "diag"
    assert loss_diagnostics.main(["--checkpoint", str(run / "last.pth"), "--data",
                                  str(indoor_robot_data), "--frames", "4", "--out", str(out)]) == 0  # fmt: skip
    d = json.loads((out / "diagnostics.json").read_text())
    assert d["frames"] == 4 and sum(b["pixels"] for b in d["bands"]) > 0.9 * 4 * 96 * 320
    for b in (b for b in d["bands"] if b["pixels"]):
        for which in ("model", "exact"):
            assert 0 <= b[which]["kept"] <= 1 and 0 <= b[which]["stereo_wins"] <= 1
    # the stereo error of the exact depth is lowest unscaled, at every pooling
    for pool, row in d["scale_sweep"]["pe_by_pool"].items():
        best = d["scale_sweep"]["scales"][row.index(min(row))]
        assert best == 1.0, (pool, row)
    pose = d["posenet"]
    assert pose["pe_true_pose"] < 0.5 * pose["pe_identity"], pose
    assert "PoseNet: |t|" in capsys.readouterr().out


def test_the_depth_vs_task_figure_is_redrawn_from_the_kept_results(tmp_path):
    import cv2

    from experiments import depth_vs_task, status

    kept = [status.RESULTS / f"nav_map_{w}.json" for w in ("street", "indoor")]
    assert depth_vs_task.main(["--figure-from", *map(str, kept), "--out", str(tmp_path)]) == 0
    img = cv2.imread(str(tmp_path / "depth_vs_task.png"))
    assert img is not None and img.shape[0] > img.shape[1] / 2  # two worlds, stacked
    assert depth_vs_task.family_of("scale x0.9") == "scale"
    assert depth_vs_task.family_of("fused indoor") == "stereo"


def test_hint_coverage_matches_the_exact_depth_where_it_reads(street_robot_data, tmp_path):
    """The matcher's coverage and error per band on a generated stereo dataset: it reads most
    of the 2-5 m band within a few percent of the exact depth; the near-share filter keeps
    fewer frames; the JSON holds the command and every band."""
    from experiments import hint_coverage

    out = tmp_path / "cov.json"
    argv = ["--data", str(street_robot_data), "--sequence-stride", "1", "--frame-stride", "2",
            "--out", str(out)]  # fmt: skip
    assert hint_coverage.main(argv) == 0
    saved = json.loads(out.read_text())
    (row,) = saved["datasets"]
    assert saved["command"].endswith(" ".join(argv)) and row["frames"] > 0
    mid = next(b for b in row["bands"] if b["lo"] == 2.0)
    assert mid["pixels"] > 0 and mid["coverage"] > 0.4 and mid["median_rel_error"] < 0.05
    near = hint_coverage.coverage(
        street_robot_data,
        hint_coverage.HintCoverageOptions(
            frame_stride=2, sequence_stride=1, near=3.0, near_share=0.4
        ),  # fmt: skip
    )
    assert 0 < near["frames"] < row["frames"]


def test_planner_failures_finds_nothing_when_both_maps_read_the_same_depth(tmp_path):
    from experiments import planner_failures

    out = tmp_path / "failures"
    # Exact depth with the shadow's own settings: both planners map the same readings from
    # the same poses, so every pixel keeps its class and neither map holds a cell the other
    # lacks.
    same = json.dumps({"depth_filter": 0, "depth_error": 0.0})
    args = ["--obs", "true-depth", "--episodes", "1", "--max-episode-steps", "12",
            "--scene-seeds", "120", "--planner", same, "--out", str(out), "--no-progress",
            "--obs-extra", json.dumps({"texture_size": 16})]  # fmt: skip
    assert planner_failures.main(args) == 0
    result = json.loads((out / "planner_failures.json").read_text())
    conf = np.array(result["confusion"])
    assert conf.sum() == 12 * 96 * 320
    assert conf.sum() == np.trace(conf, axis1=1, axis2=2).sum()
    episode = result["episodes"][0]
    assert episode["phantom_cells_max"] == 0 and episode["missed_cells_near_mean"] == 0
    # (the feet of obstacles: obstacle pixels that their cell's vote outweighs)
    outvoted = np.array(result["phantom_sources"]).sum()
    assert "phantom" in (out / "planner_failures.md").read_text()
    # Noisy depth drives a map the exact one disagrees with: the counts see it.
    noisy = tmp_path / "noisy"
    args = ["--obs", "noisy-depth", "--episodes", "1", "--max-episode-steps", "12",
            "--scene-seeds", "120", "--out", str(noisy), "--no-progress",
            "--obs-extra", json.dumps({"texture_size": 16, "noise_std_per_m": 0.1})]  # fmt: skip
    assert planner_failures.main(args) == 0
    result = json.loads((noisy / "planner_failures.json").read_text())
    conf = np.array(result["confusion"])
    assert conf.sum() > np.trace(conf, axis1=1, axis2=2).sum()
    assert result["episodes"][0]["phantom_cells_max"] > 0
    assert np.array(result["phantom_sources"]).sum() > 10 * max(outvoted, 1)


def test_planner_failures_pictures_the_last_frames_of_an_episode_short_of_its_goal(tmp_path):
    import cv2

    from experiments import planner_failures

    out = tmp_path / "failures"
    # 6 steps do not reach the goal: the episode ends on time, and its last 3 frames are drawn.
    args = ["--obs", "pred-depth", "--depth-checkpoint", "indoor", "--episodes", "1",
            "--max-episode-steps", "6", "--scene-seeds", "120", "--out", str(out),
            "--no-progress", "--last-frames", "3",
            "--obs-extra", json.dumps({"texture_size": 16})]  # fmt: skip
    assert planner_failures.main(args) == 0
    episode = json.loads((out / "planner_failures.json").read_text())["episodes"][0]
    assert episode["end"] == "time"
    assert 0 < episode["exact_clearance_last"] <= 1.0 and 0 < episode["map_clearance_last"] <= 1
    image = cv2.imread(str(out / f"end_{episode['seed']}.png"))
    assert image.shape == (3 * 96, 3 * 320, 3)  # a row per frame: camera, exact, as mapped
    # The predicted depth is not the exact one, and the robot turns between the frames.
    assert (image[:, 320:640] != image[:, 640:]).mean() > 0.1
    assert (image[:96] != image[-96:]).mean() > 0.1
    with pytest.raises(SystemExit):
        planner_failures.main([*args[:-2], "--last-frames", "-1"])


def test_ppo_pointnav_keeps_the_numbers_and_the_training_command(tmp_path):
    """``--keep`` writes the repository's copy of a PPO result: each run's condition, seed,
    steps, minutes and evaluation (no curves, no run folders), and the command that trained
    them, without the options that only report or keep."""
    from pathlib import Path

    from experiments import ppo_pointnav
    from simdepth.options import parse_dataclasses

    out = tmp_path / "runs"
    out.mkdir()
    (out / "ppo_pointnav.png").write_bytes(b"png")
    argv = ["--conditions", "exact", "no depth", "--seeds", "0", "--out", str(out), "--report",
            "--keep", str(tmp_path / "ppo_x.json"), "--keep-figure", str(tmp_path / "c.png"),
            "--what", "two agents", "--train-extra", "--image-pool", "4"]  # fmt: skip
    import argparse

    (args,) = parse_dataclasses(
        argparse.ArgumentParser(), ppo_pointnav.PPOPointNavOptions, argv=argv
    )
    assert args.train_extra == ["--image-pool", "4"] and args.keep == Path(tmp_path / "ppo_x.json")
    ev = {"success_rate": 0.5, "spl": 0.4, "collisions": 0.1}
    runs = [{"condition": "exact", "seed": 0, "run": "x", "steps": 9, "minutes": 1.0, "eval": ev,
             "curves": {"success_rate": [(1, 0.1)]}}]  # fmt: skip
    ppo_pointnav.keep(args, runs, argv)
    kept = json.loads((tmp_path / "ppo_x.json").read_text())
    assert kept["what"] == "two agents" and kept["cpu"]
    assert kept["command"] == (
        'python -m experiments.ppo_pointnav --conditions exact "no depth" --seeds 0 --out '
        f"{out} --train-extra --image-pool 4"
    )
    assert kept["runs"] == [
        {k: runs[0][k] for k in ("condition", "seed", "steps", "minutes", "eval")}
    ]
    assert (tmp_path / "c.png").read_bytes() == b"png"
    with pytest.raises(SystemExit, match="--what"):
        ppo_pointnav.keep(args.__class__(**{**vars(args), "what": ""}), runs, argv)
