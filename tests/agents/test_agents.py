"""Agents: train-agent on every observation kind (tiny camera, a few hundred steps), save/load,
resume through the CLI, eval-agent against a hand-run of the same episodes, the baseline's
geometry against known depth and its success in an open room, bad input, and the demo."""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest
import torch
from _cli import run_cli

from agents.baseline import EvalConfig, GapFollower, GapFollowerConfig, evaluate_baseline
from agents.env_factory import make_eval_env
from agents.eval_agent import evaluate_agent, load_agent
from agents.observations import OBS_KINDS, PRED_KINDS, ObsConfig
from agents.train_agent import AgentConfig, train_agent
from depth.checkpoint import save_checkpoint
from depth.networks import build_depth_net
from simdepth.errors import UserError

ROOT = Path(__file__).resolve().parents[2]
#: One PPO run per kind but the stereo ones, whose training environments tests/envs/test_stereo.py
#: builds and steps (a PPO run on them adds nothing the pred-depth run does not cover).
RUN_KINDS = tuple(k for k in OBS_KINDS if k not in ("stereo-depth", "fused-depth"))
H, W = 48, 64  # camera; the tiny depth network runs at 96 x 128 (same aspect)
TINY_ENV = dict(height=H, width=W, texture_size=16, rooms="1x1", max_episode_steps=40)
TINY_PPO = dict(envs=2, vec="dummy", n_steps=64, batch_size=64, n_epochs=1, cnn_dim=32)


# Rendering and torch threads fight on a small machine (docs/environment.md).
pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def depth_ckpt(tmp_path_factory) -> Path:
    """An untrained, stereo-flagged (metric) tiny depth checkpoint."""
    torch.manual_seed(0)
    net = build_depth_net("resnet18", decoder="unet", full_scale=False)
    path = tmp_path_factory.mktemp("depth") / "tiny.pth"
    return save_checkpoint(path, net, height=96, width=128, use_stereo=True, max_depth=10.0)


def _obs(kind: str, ckpt: Path | None = None, **kw) -> ObsConfig:
    extra = {"depth_checkpoint": str(ckpt)} if kind in PRED_KINDS else {}
    return ObsConfig(obs=kind, **{**TINY_ENV, **extra, **kw})


@pytest.fixture(scope="module")
def runs(tmp_path_factory, depth_ckpt) -> dict[str, Path]:
    """One 128-step PPO run (a rollout and an evaluation) per observation kind."""
    root = tmp_path_factory.mktemp("agents")
    out = {}
    for kind in RUN_KINDS:
        cfg = AgentConfig(
            out=str(root / kind),
            steps=128,
            eval_every=128,
            eval_episodes=1,
            progress=False,
            **TINY_PPO,
        )
        summary = train_agent(_obs(kind, depth_ckpt), cfg)
        assert summary["steps"] >= 128
        out[kind] = root / kind
    return out


@pytest.mark.parametrize("kind", RUN_KINDS)
def test_train_agent_writes_a_complete_run(runs, kind):
    run = runs[kind]
    for name in ("config.json", "model.zip", "last.zip", "best_model.zip", "summary.json"):
        assert (run / name).is_file(), name
    assert list((run / "tb").rglob("events.out.tfevents*"))
    with np.load(run / "eval" / "evaluations.npz") as ev:
        assert "successes" in ev  # EvalCallback saw info["is_success"]
    model, obs = load_agent(run)
    expected = {"rgb": (3, H, W)}.get(kind, (1, H, W))
    image_key = "rgb" if kind == "rgb" else "depth"
    assert model.observation_space[image_key].shape == expected
    assert set(model.observation_space.spaces) == {image_key, "pointgoal"}
    assert obs.obs == kind
    if kind == "pred-depth":  # PPO ran on the depth engine: OpenVINO where the extra is in
        from agents.depth_source import load_depth_source
        from depth.engine import openvino_available

        assert obs.depth_engine == "auto"
        engine = load_depth_source(obs).estimator.engine
        assert engine == ("openvino" if openvino_available() else "torch")


def test_save_load_round_trip_gives_the_same_actions(runs, depth_ckpt):
    from stable_baselines3 import PPO

    run = runs["true-depth"]
    model = PPO.load(run / "model.zip", device="cpu")
    copy_path = run.parent / "copy.zip"
    model.save(copy_path)
    again = PPO.load(copy_path, device="cpu")
    env = make_eval_env(_obs("true-depth"))
    obs, _ = env.reset(seed=3)
    for _ in range(5):
        o = {k: obs[k] for k in ("depth", "pointgoal")}
        a1, _ = model.predict(o, deterministic=True)
        a2, _ = again.predict(o, deterministic=True)
        np.testing.assert_array_equal(a1, a2)
        obs, *_ = env.step(a1)
    env.close()
    for k, v in model.policy.state_dict().items():
        torch.testing.assert_close(v, again.policy.state_dict()[k])


def test_eval_agent_matches_a_hand_run(runs, tmp_path):
    run = runs["true-depth"]
    cfg = EvalConfig(
        episodes=2,
        seed=7,
        eval_scene_seeds="100",
        out=str(tmp_path),
        video_episodes=1,
        progress=False,
    )
    result = evaluate_agent(run, cfg)
    model, obs_cfg = load_agent(run)
    env = gym.make(
        "SimDepth/PointNav-Indoor-v0",
        height=H, width=W, texture_size=16, rooms=(1, 1), scene_seeds=(100,),
        obs_keys=("depth", "pointgoal"), max_episode_steps=obs_cfg.max_episode_steps,
        terminate_on_collision=True,  # as evaluation runs it
    )  # fmt: skip
    for i, row in enumerate(result["episodes"]):
        obs, info = env.reset(seed=7 + i)
        steps, done = 0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            done = terminated or truncated
        assert row["steps"] == steps
        assert row["success"] == info["is_success"]
        assert row["collisions"] == info["collisions"]
        assert row["spl"] == pytest.approx(info["spl"])
        assert row["path_length"] == pytest.approx(info["path_length"])
    env.close()
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["summary"]["episodes"] == 2
    assert "| episodes | success rate |" in (tmp_path / "results.md").read_text()
    cap = cv2.VideoCapture(str(tmp_path / "episodes.mp4"))
    ok, frame = cap.read()
    assert ok and frame.shape[0] == 3 * H  # RGB | seen depth | true depth, stacked
    assert int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == result["video"]["frames"]
    cap.release()


def test_eval_agent_zero_shot_on_predicted_depth(runs, depth_ckpt, tmp_path):
    """An agent trained on exact depth driven on predicted depth: the episodes it meets are
    the trained run's, the depth it sees is the network's."""
    cfg = EvalConfig(episodes=1, seed=7, eval_scene_seeds="100", out=str(tmp_path),
                     video_episodes=0, progress=False)  # fmt: skip
    on = {"obs": "pred-depth", "depth_checkpoint": str(depth_ckpt)}
    result = evaluate_agent(runs["true-depth"], cfg, on=on)
    saved = json.loads((tmp_path / "results.json").read_text())
    assert saved["about"]["obs"]["obs"] == "pred-depth"
    assert result["summary"]["episodes"] == 1
    exact = evaluate_agent(runs["true-depth"], replace(cfg, out=str(tmp_path / "exact")))
    assert exact["episodes"][0]["seed"] == result["episodes"][0]["seed"]
    with pytest.raises(UserError, match="cannot read"):
        evaluate_agent(runs["true-depth"], cfg, on={"obs": "rgb"})
    with pytest.raises(UserError, match="needs --depth-checkpoint"):
        evaluate_agent(runs["true-depth"], cfg, on={"obs": "pred-depth"})


def test_evaluation_renders_rgb_only_where_something_reads_it():
    # The lit pass is half of a step: a depth agent's evaluation without videos skips it.
    for kind, render, rgb in (("true-depth", False, False), ("true-depth", True, True),
                              ("rgb", False, True)):  # fmt: skip
        env = make_eval_env(_obs(kind, height=48, width=160), render=render)
        assert ("rgb" in env.observation_space.spaces) == rgb, (kind, render)
        obs, _ = env.reset(seed=0)
        assert ("rgb" in obs) == rgb
        env.close()


def test_baseline_geometry_against_known_depth():
    env = make_eval_env(_obs("true-depth", height=48, width=160))
    env.reset(seed=0)
    ctl = GapFollower()
    ctl.reset(env)
    base = env.unwrapped
    rig = base.world.scene.rig
    K, p = ctl.K, math.radians(rig.pitch_deg)
    v, u = np.mgrid[0:48, 0:160].astype(float)
    # A flat floor: the ray through each pixel meets z = 0 (rows below the horizon only).
    ray_down = (v - K[1, 2]) / K[1, 1]  # y (down) per unit of camera z
    drop = math.sin(p) + ray_down * math.cos(p)  # metres down per unit of z
    floor = np.where(drop > 1e-3, rig.height / np.maximum(drop, 1e-3), 0.0)
    floor[floor > 9.0] = 0.0  # beyond the 10 m range: no surface
    assert len(ctl.obstacles(floor.astype(np.float32))) == 0
    # A vertical wall 2 m ahead of the camera: the planar depth that puts every pixel's point
    # 2 m forward, i.e. 2 m + the mount's 0.155 m from the base centre.
    forward = math.cos(p) - ray_down * math.sin(p)  # metres forward per unit of z
    wall = (2.0 / forward).astype(np.float32)
    pts = ctl.obstacles(wall)
    assert len(pts) > 0
    np.testing.assert_allclose(pts[:, 0], 2.0 + 0.155, atol=1e-6)
    env.close()


def test_baseline_reaches_goals_in_an_open_room(tmp_path):
    obs = _obs("true-depth", height=48, width=160, max_episode_steps=200)
    cfg = EvalConfig(
        episodes=4,
        seed=1000,
        eval_scene_seeds="100-103",
        out=str(tmp_path),
        video_episodes=1,
        progress=False,
    )
    result = evaluate_baseline(obs, cfg, GapFollowerConfig())
    assert result["summary"]["success_rate"] >= 0.75
    assert result["summary"]["spl"] >= 0.6
    assert (tmp_path / "episodes.mp4").is_file()


def _cli(*args: str, cwd: Path, **env_extra: str) -> subprocess.CompletedProcess:
    return run_cli(*args, cwd=cwd, timeout=600, **env_extra)


def test_train_agent_cli_subprocess_envs_and_resume(tmp_path):
    run = tmp_path / "run"
    common = [
        "train-agent", "--obs", "noisy-depth", "--height", str(H), "--width", str(W),
        "--texture-size", "16", "--rooms", "1x1", "--max-episode-steps", "40", "--envs", "2",
        "--vec", "subproc", "--n-steps", "32", "--batch-size", "32", "--n-epochs", "1",
        "--cnn-dim", "32", "--eval-every", "0", "--no-progress", "--out", str(run),
    ]  # fmt: skip
    first = _cli(*common, "--steps", "64", cwd=ROOT)
    assert first.returncode == 0, first.stderr[-2000:]
    assert json.loads(first.stdout.strip().splitlines()[-1])["subprocess"] is True
    again = _cli(*common, "--steps", "64", cwd=ROOT)
    assert again.returncode == 2 and "--resume" in again.stderr
    (run / ".last.zip.4242.tmp").write_bytes(b"PK half a zip")  # a kill in mid-save leaves this
    resumed = _cli(*common, "--steps", "128", "--resume", cwd=ROOT)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "resumed" in resumed.stderr
    assert json.loads(resumed.stdout.strip().splitlines()[-1])["steps"] == 128
    assert not list(run.glob(".*.tmp")) and not (run / ".lock").exists()


def test_train_agent_resume_refuses_other_folders_and_changed_options(tmp_path, monkeypatch):
    from dataclasses import asdict, replace

    from agents.train_agent import AgentConfig, check_agent_folder
    from simdepth.errors import UserError

    obs, cfg = ObsConfig(), AgentConfig(out=str(tmp_path / "depth_run"))
    depth_run = tmp_path / "depth_run"
    depth_run.mkdir()
    (depth_run / "config.json").write_text('{"preset": "bdedepth", "backbone": "resnet18"}')
    with pytest.raises(UserError, match="not a train-agent run"):
        check_agent_folder(depth_run, obs, cfg, resume=True)
    assert "bdedepth" in (depth_run / "config.json").read_text()  # untouched
    with pytest.raises(UserError, match="no config.json"):
        check_agent_folder(tmp_path / "none", obs, cfg, resume=True)
    run = tmp_path / "agent"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"obs": asdict(obs), "agent": asdict(cfg)}))
    with pytest.raises(UserError, match="no last.zip"):
        check_agent_folder(run, obs, cfg, resume=True)
    (run / "last.zip").write_bytes(b"")
    check_agent_folder(run, obs, replace(cfg, steps=99_999, threads=2), resume=True)
    with pytest.raises(UserError, match=r"--height 96 -> 64, --lr 0.0003 -> 0.001"):
        check_agent_folder(run, replace(obs, height=64), replace(cfg, lr=1e-3), resume=True)
    with pytest.raises(UserError, match="not empty"):
        check_agent_folder(run, obs, cfg, resume=False)
    # A depth checkpoint given relative to the working directory is stored absolute, and the
    # same file named either way is the same option on resume.
    from agents.train_agent import portable

    (tmp_path / "m.pth").write_bytes(b"")
    monkeypatch.chdir(tmp_path)
    rel = replace(obs, obs="pred-depth", depth_checkpoint="m.pth")
    assert portable(rel).depth_checkpoint == str(tmp_path / "m.pth")
    assert (
        portable(replace(obs, obs="pred-depth", depth_checkpoint="indoor")).depth_checkpoint
        == "indoor"
    )
    (run / "config.json").write_text(json.dumps({"obs": asdict(rel), "agent": asdict(cfg)}))
    check_agent_folder(run, portable(rel), cfg, resume=True)


SIGTERM_RUN = """
import json, os, signal, sys
from agents import train_agent as ta
from agents.agent_config import AgentConfig
from agents.agent_io import read_agent_file
from agents.observations import ObsConfig
from simdepth.errors import Interrupted

real, calls = ta.SaveLast._on_step, {"n": 0}

def on_step(self):
    calls["n"] += 1
    if calls["n"] == 70:  # in the second rollout, between checkpoints
        os.kill(os.getpid(), signal.SIGTERM)
    return real(self)

out, env, ppo = sys.argv[1], json.loads(sys.argv[2]), json.loads(sys.argv[3])
obs = ObsConfig(obs="true-depth", **env)
cfg = AgentConfig(out=out, steps=192, eval_every=0, progress=False, checkpoint_every=10_000, **ppo)
ta.SaveLast._on_step = on_step
try:
    ta.train_agent(obs, cfg)
    print("not stopped")
except Interrupted as err:
    saved = read_agent_file(os.path.join(out, "last.zip"))[0]["num_timesteps"]
    print(json.dumps({"signum": err.signum, "message": str(err), "saved": saved,
                      "lock": os.path.exists(os.path.join(out, ".lock"))}))
ta.SaveLast._on_step = real
print(json.dumps({"resumed": ta.train_agent(obs, cfg, resume=True)["steps"]}))
"""


def test_sigterm_saves_the_agent_and_the_run_resumes(tmp_path):
    """In a process of its own, as a user's run is: the signal is the whole process's."""
    import signal

    out = tmp_path / "run"
    proc = subprocess.run(
        [sys.executable, "-c", SIGTERM_RUN, str(out), json.dumps(TINY_ENV), json.dumps(TINY_PPO)],
        capture_output=True, text=True, cwd=ROOT, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-3000:]
    stopped, resumed = (json.loads(line) for line in proc.stdout.strip().splitlines()[-2:])
    assert stopped["signum"] == signal.SIGTERM and "stopped by SIGTERM" in stopped["message"]
    assert 128 < stopped["saved"] < 192 and not stopped["lock"]
    assert resumed["resumed"] >= 192


def test_bad_input_is_a_clear_error(tmp_path):
    r = _cli("train-agent", "--obs", "pred-depth", "--out", str(tmp_path / "x"), cwd=ROOT)
    assert r.returncode == 2 and "--depth-checkpoint" in r.stderr
    r = _cli("baseline", "--obs", "rgb", "--episodes", "1", cwd=ROOT)
    assert r.returncode == 2 and "reads depth" in r.stderr
    r = _cli("eval-agent", "--agent", str(tmp_path), cwd=ROOT)
    assert r.returncode == 2 and "config.json" in r.stderr
    with pytest.raises(Exception, match="rooms"):
        ObsConfig(rooms="one")
    from simdepth.errors import UserError

    with pytest.raises(UserError, match="--device must be cpu or cuda, got 'tpu'"):
        ObsConfig(device="tpu")
    with pytest.raises(UserError, match="--collision-resolution must be >= 0"):
        ObsConfig(collision_resolution=-0.1)


def test_a_relative_scale_model_without_calibration_is_refused(tmp_path):
    from agents.depth_source import load_depth_source
    from simdepth.errors import UserError

    net = build_depth_net("resnet18", decoder="unet", full_scale=False)
    rel = save_checkpoint(tmp_path / "mono.pth", net, height=96, width=128, use_stereo=False)
    for scale in ("auto", "none"):
        with pytest.raises(UserError, match="--calibrate"):
            load_depth_source(_obs("pred-depth", rel, pred_scale=scale))
    # calibrated by a factor, or privileged, it runs
    assert load_depth_source(_obs("pred-depth", rel, depth_scale_factor=2.5)).scale == "none"
    privileged = load_depth_source(_obs("pred-depth", rel, pred_scale="median-true"))
    assert privileged.scale == "median-true"


def test_calibrate_scale_against_the_exact_depth(street_data, tmp_path, depth_ckpt, monkeypatch):
    """The calibration is the median over val images of median(true) / median(predicted);
    applied, it makes a relative-scale estimator's depth match the truth in median."""
    from agents.depth_source import calibrate_scale, load_depth_source
    from depth.estimator import DepthEstimator
    from depth.readers.sim import SimDataset
    from simdepth.errors import UserError

    torch.manual_seed(1)
    net = build_depth_net("resnet18", decoder="unet", full_scale=False)
    ckpt = save_checkpoint(tmp_path / "rel.pth", net, height=96, width=320, use_stereo=False)
    est = DepthEstimator.from_checkpoint(ckpt)
    factor = calibrate_scale(est, street_data)
    ds = SimDataset(street_data)
    by_hand = []
    for seq, i, side in ds.split("val"):
        gt, pred = ds.depth(seq, i, side), est.predict(ds.rgb(seq, i, side))[0]
        valid = (gt > 1e-3) & (gt < 80.0)
        by_hand.append(np.median(gt[valid]) / np.median(pred[valid]))
    assert factor == pytest.approx(float(np.median(by_hand)), rel=1e-5)

    cfg = ObsConfig(
        env_id="SimDepth/PointNav-Street-v0", obs="pred-depth", depth_checkpoint=str(ckpt),
        pred_scale="none", calibrate=str(street_data), depth_fast=False,
    )  # fmt: skip
    source = load_depth_source(cfg)
    calibrated = source.estimator
    assert source.scale == "none"
    assert calibrated.meta.depth_scale == pytest.approx(est.meta.depth_scale * factor)
    assert calibrate_scale(calibrated, street_data) == pytest.approx(1.0, rel=1e-4)
    # A second load (train-agent's evaluation environment) reuses the calibration.
    import agents.depth_source as depth_source

    def no_second_calibration(*args):
        raise AssertionError("calibrated twice")

    monkeypatch.setattr(depth_source, "calibrate_scale", no_second_calibration)
    again = load_depth_source(cfg).estimator
    assert again.meta.depth_scale == calibrated.meta.depth_scale

    with pytest.raises(UserError, match="not both"):
        ObsConfig(obs="pred-depth", depth_checkpoint=str(ckpt), calibrate="d",
                  depth_scale_factor=2.0)  # fmt: skip
    metric = ObsConfig(obs="pred-depth", depth_checkpoint=str(depth_ckpt), calibrate="d")
    with pytest.raises(UserError, match="needs no --calibrate"):
        load_depth_source(metric)


@pytest.mark.slow  # about 2-3 minutes on two shared cores
class _Straight:
    """Drives straight ahead, whatever it sees."""

    def reset(self, env) -> None:
        """Nothing to set up: it reads neither the calibration nor the goal."""

    def __call__(self, obs) -> np.ndarray:
        return np.array([1.0, 0.0], np.float32)


@pytest.mark.parametrize("terminate", [None, False])
def test_evaluation_ends_episodes_at_a_collision_unless_told_not_to(terminate):
    from agents.evaluation import run_episodes

    cfg = ObsConfig(height=H, width=W, texture_size=16, max_episode_steps=60,
                    terminate_on_collision=terminate)  # fmt: skip
    res = run_episodes(cfg, _Straight(), 3, seed=0, scene_seeds="100", progress=False)
    rows, s = res["episodes"], res["summary"]
    failed = [r for r in rows if not r["success"]]
    assert failed, "driving straight should fail some episodes"
    if terminate is None:  # evaluation's default, as Habitat's
        assert all(r["collision_ended"] and r["collisions"] == 1 for r in failed)
        assert all(r["steps"] < 60 for r in failed)
    else:  # the previous behaviour: bump along until the time limit
        assert not any(r["collision_ended"] for r in rows)
        assert any(r["collisions"] > 1 for r in failed)
    assert s["collision_free_success"] == np.mean(
        [r["success"] and r["collisions"] == 0 for r in rows]
    )
    assert s["collision_free_success"] <= s["success_rate"]


def test_demo_quick_end_to_end(tmp_path):
    # A stand-in for the shipped indoor model (a small random DepthNet at 320x96, exported as
    # simdepth ships models), so that the demo's rows for it run.
    from depth.pretrained import export_model

    run = tmp_path / "run" / "best.pth"
    save_checkpoint(run, build_depth_net("resnet18", "unet", False), height=96, width=320,
                    use_stereo=True, max_depth=10.0)  # fmt: skip
    export_model(run, "indoor", model_dir=tmp_path / "models")
    r = _cli("demo", "--quick", "--out", str(tmp_path / "demo"), cwd=ROOT,
             SIMDEPTH_MODEL_DIR=str(tmp_path / "models"))  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    report = Path(r.stdout.strip().splitlines()[-1])
    assert report.is_file()
    text = report.read_text()
    assert re.search(r"\d+ steps in \d+ s \(`simdepth train-depth", text)
    for heading in ("## Dataset", "## Depth against the exact depth", "## Navigation",
                    "## The shipped model `indoor` against the exact depth"):  # fmt: skip
        assert heading in text
    for row in ("true depth", "shipped model `indoor` (320x96 camera)", "the demo's 0.3-minute model",
                "no depth (every pixel dropped)"):  # fmt: skip
        assert f"| gap-following baseline, {row}" in text, row
        assert f"| mapping planner, {row}" in text, row
    folder = report.parent
    for name in ("contact_sheet.png", "eval_depth/examples.png", "eval_depth/abs_rel_vs_distance.png",
                 "eval_shipped/examples.png", "nav_baseline_pred-depth/episodes.mp4",
                 "video_frame.png", "timings.json"):  # fmt: skip
        assert (folder / name).is_file(), name
    results = json.loads((folder / "results.json").read_text())
    assert {"baseline shipped-depth", "baseline no-depth", "baseline planner_true-depth",
            "baseline planner_shipped-depth", "baseline planner_no-depth",
            "baseline planner_pred-depth"} <= set(results["navigation"])  # fmt: skip
    cap = cv2.VideoCapture(str(folder / "nav_baseline_pred-depth" / "episodes.mp4"))
    assert cap.isOpened() and cap.read()[0]
    cap.release()


def test_demo_reuses_a_finished_depth_run_and_says_so(tmp_path):
    """A second ``simdepth demo`` reuses its depth run: the report gives the step, validation
    and training time the run logged, and where it came from; an unfinished run (no
    checkpoint, or no validation yet) is trained again."""
    from agents.demo import reused_training, training_took

    run = tmp_path / "depth_full"
    run.mkdir()
    assert reused_training(run) is None
    (run / "log.jsonl").write_text(
        json.dumps({"step": 95, "abs_rel": 0.6, "train_seconds": 150.2}) + "\n"
        + json.dumps({"step": 190, "abs_rel": 0.5, "train_seconds": 301.7}) + "\n"
        + '{"step": 2'  # a line a kill cut short
    )  # fmt: skip
    (run / "last.pth").write_bytes(b"x")
    assert reused_training(run) is None  # no best.pth: not finished
    (run / "best.pth").write_bytes(b"x")
    trained = reused_training(run)
    assert trained["step"] == 190 and trained["val"]["abs_rel"] == 0.5
    assert training_took(trained) == f"in 302 s, reused from {run}"
    assert training_took({"train_seconds": 12.4}) == "in 12 s"  # a fresh run
    (run / "log.jsonl").write_text(json.dumps({"step": 190, "abs_rel": 0.5}) + "\n")
    assert training_took(reused_training(run)) == f"in an earlier run, reused from {run}"


def test_delivered_depth_error_against_exact_values():
    from agents.evaluation import delivered_depth_error
    from envs.depth_encoding import encode_depth

    truth = np.full((4, 6), 2.0, np.float32)
    truth[0, 0] = 0.0  # no surface: not counted
    delivered = encode_depth(truth * 1.25, "float", 10.0)
    abs_rel, coverage = delivered_depth_error(delivered, truth, "float", 10.0)
    assert abs_rel == pytest.approx(0.25) and coverage == 1.0
    delivered[1, :, 0] = 0.0  # a dropped row: 6 of the 23 valid pixels
    abs_rel, coverage = delivered_depth_error(delivered, truth, "float", 10.0)
    assert abs_rel == pytest.approx(0.25) and coverage == pytest.approx(17 / 23)
    assert np.isnan(delivered_depth_error(delivered * 0, truth, "float", 10.0)[0])


@pytest.mark.slow  # 71 s of the default suite on an AVX2-only CPU; make test-slow runs it
def test_depth_vs_task_runs_end_to_end(tmp_path):
    out = tmp_path / "dvt"
    argv = [sys.executable, "-m", "experiments.depth_vs_task", "--quick", "--no-progress",
            "--episodes", "1", "--out", str(out)]  # fmt: skip
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    rows = {x["condition"]: x for x in json.loads((out / "depth_vs_task.json").read_text())["rows"]}
    # and a predicted-depth row for each shipped model of the (indoor) world
    from depth.pretrained import known_models

    shipped = {f"model {n}" for n in known_models() if "indoor" in n}
    assert set(rows) == {"exact", "noise 30%/m", "blur 6 px", "no depth"} | shipped
    for name in shipped:
        assert 0 < rows[name]["depth_abs_rel"] < 1.5 and rows[name]["depth_coverage"] > 0.99
    assert rows["exact"]["depth_abs_rel"] < 0.02  # the uint8 encoding's rounding only
    assert rows["noise 30%/m"]["depth_abs_rel"] > 0.1
    assert rows["no depth"]["depth_coverage"] == 0.0 and rows["exact"]["depth_coverage"] > 0.99
    assert (out / "depth_vs_task.png").is_file()
    assert "| planner | exact |" in (out / "depth_vs_task.md").read_text()
    # A second run reuses the finished conditions rather than driving them again.
    done = {p: p.stat().st_mtime_ns for p in (out / "conditions").iterdir()}
    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert r.returncode == 0, r.stderr[-3000:]
    assert done == {p: p.stat().st_mtime_ns for p in (out / "conditions").iterdir()}
    # Other episodes (here two, not one) are driven afresh.
    r = subprocess.run([*argv, "--conditions", "exact", "--episodes", "2"], cwd=ROOT,
                       capture_output=True, text=True, timeout=600, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    exact = out / "conditions" / "planner__exact.json"
    assert exact.stat().st_mtime_ns != done[exact]
    assert json.loads(exact.read_text())["episodes"] == 2
    # So is another planner (the rows are keyed by its settings too).
    before = exact.stat().st_mtime_ns
    r = subprocess.run([*argv, "--conditions", "exact", "--episodes", "2", "--depth-filter", "3"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    assert exact.stat().st_mtime_ns != before
    assert json.loads(exact.read_text())["settings"]["depth_filter"] == 3


class _Marker:
    """Unpickled, it creates the file ``path``: the stand-in for code hidden in a file."""

    def __init__(self, path: Path) -> None:
        self.path = str(path)

    def __reduce__(self):
        return (open, (self.path, "w"))


def _rewrite_zip(src: Path, dst: Path, replace: dict[str, bytes]) -> None:
    import zipfile

    with zipfile.ZipFile(src) as a, zipfile.ZipFile(dst, "w") as b:
        for name in a.namelist():
            b.writestr(name, replace.get(name, a.read(name)))


def test_agent_files_are_loaded_without_running_code_from_them(runs, tmp_path):
    import base64
    import contextlib
    import pickle
    import shutil
    import zipfile

    from stable_baselines3 import PPO

    from simdepth.errors import UserError

    run = tmp_path / "run"
    shutil.copytree(runs["true-depth"], run)
    marker = tmp_path / "ran"
    with zipfile.ZipFile(run / "model.zip") as z:
        data = json.loads(z.read("data"))
    blob = base64.b64encode(pickle.dumps(_Marker(marker))).decode()
    data["observation_space"] = {":type:": "<class 'x'>", ":serialized:": blob}
    _rewrite_zip(runs["true-depth"] / "model.zip", run / "model.zip",
                 {"data": json.dumps(data).encode()})  # fmt: skip
    with contextlib.suppress(Exception):  # stable-baselines3's own loader runs the payload
        PPO.load(run / "model.zip", device="cpu")
    assert marker.exists()
    marker.unlink()
    model, _ = load_agent(run)  # ours does not, and gives the same agent
    assert not marker.exists()
    reference, _ = load_agent(runs["true-depth"])
    for k, v in reference.policy.state_dict().items():
        torch.testing.assert_close(model.policy.state_dict()[k], v)
    # A payload where the tensors belong is refused by torch's weights_only loader.
    evil = tmp_path / "evil.pth"
    torch.save({"w": _Marker(marker)}, evil)
    _rewrite_zip(runs["true-depth"] / "model.zip", run / "model.zip",
                 {"policy.pth": evil.read_bytes()})  # fmt: skip
    with pytest.raises(UserError, match="more than tensors"):
        load_agent(run)
    assert not marker.exists()
    (run / "model.zip").write_bytes(b"not a zip")
    with pytest.raises(UserError, match="not a readable agent file"):
        load_agent(run)


def test_the_collision_test_is_chosen_per_evaluation():
    from agents.env_factory import make_eval_env

    for resolution, geometric in ((0.02, True), (0.0, False)):
        cfg = ObsConfig(collision_resolution=resolution, rooms="1x1", scene_seeds="100",
                        texture_size=16)  # fmt: skip
        env = make_eval_env(cfg)
        env.reset(seed=0)
        assert (env.unwrapped.world._collision is not None) == geometric
        env.close()
