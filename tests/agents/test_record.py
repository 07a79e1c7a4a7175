"""``simdepth record``: episodes of the navigation environment written as a dataset that
``SimDataset`` reads back with the environment's exact depth and camera poses; refusals; a
recording interrupted mid-sequence resumes to the files of an unbroken one."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agents.record import RecordConfig, make_env, make_policy, record
from depth.readers.sim import SimDataset
from envs.camera import camera_pose
from simdepth.errors import UserError

SMALL = RecordConfig(sequences=3, steps=6, height=48, width=160, texture_size=32)


def _files(root: Path) -> dict[str, bytes]:
    return {
        str(p.relative_to(root)): p.read_bytes()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    out = tmp_path_factory.mktemp("rec")
    record(SMALL, out, progress=False)
    return out


def test_recording_holds_the_environments_exact_depth_and_poses(recording):
    ds = SimDataset(recording)
    assert ds.stereo and ds.sequences == SMALL.sequence_names()
    # Drive the first two sequences again (planner, explorer) and compare frame by frame.
    env = make_env(SMALL)
    try:
        for k in (0, 1):
            seq = SMALL.sequence_names()[k]
            policy = make_policy(SMALL.policy_of(k), SMALL.episode_seed(k))
            obs, info = env.reset(seed=SMALL.episode_seed(k))
            policy.reset(env)
            data = env.unwrapped.world.data
            n = ds.num_frames(seq)
            assert 2 <= n <= SMALL.steps + 1
            for i in range(n):
                np.testing.assert_array_equal(ds.depth(seq, i), info["depth_true"])
                np.testing.assert_array_equal(ds.rgb(seq, i), obs["rgb"])
                np.testing.assert_array_equal(ds.rgb(seq, i, "r"), obs["stereo_rgb"])
                np.testing.assert_allclose(
                    ds.pose(seq, i), camera_pose(data, "robot/cam2"), atol=1e-8
                )
                np.testing.assert_allclose(
                    ds.pose(seq, i, "r"), camera_pose(data, "robot/cam3"), atol=1e-8
                )
                if i + 1 < n:
                    obs, _, _, _, info = env.step(policy(obs))
            right = env.unwrapped._renderer.render_depth(data, "robot/cam3")
            np.testing.assert_array_equal(ds.depth(seq, n - 1, "r"), right)
    finally:
        env.close()


def test_recording_calibration_is_the_robot_rig(recording):
    ds = SimDataset(recording)
    seq = ds.sequences[0]
    calib = ds.calib(seq)
    assert 0.9 < calib["camera_height"] < 1.1 and 13 < calib["pitch_deg"] < 17
    # The height and pitch recorded are the left camera's above the floor, in every frame.
    poses = ds.poses(seq)
    np.testing.assert_allclose(poses[:, 2, 3], calib["camera_height"], atol=1e-6)
    pitch = np.degrees(np.arcsin(-poses[:, 2, 2]))  # the optical axis below the horizon
    np.testing.assert_allclose(pitch, calib["pitch_deg"], atol=1e-4)
    # The right camera sits the baseline to the right of the left one, in the left's frame.
    T23 = np.array(calib["T_cam2_cam3"])
    np.testing.assert_allclose(T23[:3, 3], [calib["baseline"], 0.0, 0.0], atol=1e-6)
    T = np.linalg.inv(ds.pose(seq, 0)) @ ds.pose(seq, 0, "r")
    np.testing.assert_allclose(T, T23, atol=1e-6)
    # A pixel's depth back-projected from the left camera lands, in the right camera, on the
    # pixel whose own exact depth agrees (the rig's geometry, not just its numbers).
    K = ds.intrinsics(seq)
    d = ds.depth(seq, 0)
    v, u = 30, 80
    p = np.linalg.inv(K) @ np.array([u, v, 1.0]) * d[v, u]
    q = np.linalg.inv(T23) @ np.append(p, 1.0)
    uv = K @ q[:3] / q[2]
    assert abs(ds.depth(seq, 0, "r")[round(uv[1]), round(uv[0])] - q[2]) < 0.05 * q[2]


def test_splits_and_manifest(recording):
    ds = SimDataset(recording)
    names = SMALL.sequence_names()
    val = {s for s, _, _ in ds.split("val")}
    train = {s for s, _, _ in ds.split("train")}
    assert val == {names[-1]} and train <= set(names[:-1]) and train
    assert ds.split("test") == []
    assert ds.manifest["complete"] and ds.manifest["recorded"]
    bands = ds.manifest["depth_bands"]
    assert list(bands) == ["0-0.5", "0.5-1", "1-2", "2-4", "4-10"]
    d = np.concatenate(
        [ds.depth(s, i).ravel() for s in ds.sequences for i in range(ds.num_frames(s))]
    )
    d = d[d > 0]
    assert bands["0.5-1"] == pytest.approx(((d >= 0.5) & (d < 1.0)).mean())
    assert sum(bands.values()) == pytest.approx((d < 10.0).mean())
    assert [e["policy"] for e in ds.manifest["sequences"].values()] == [
        "planner", "explore", "planner"
    ]  # fmt: skip


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(UserError, match="unknown --policy 'wander'.*planner, explore, mixed"):
        record(replace(SMALL, policy="wander"), tmp_path / "a", progress=False)
    with pytest.raises(UserError, match="evaluation scenes.*104.*--evaluation"):
        record(replace(SMALL, scene_seeds="104,300"), tmp_path / "b", progress=False)
    (tmp_path / "c").mkdir()
    (tmp_path / "c" / "mine.txt").write_text("not simdepth's")
    with pytest.raises(UserError, match="not empty"):
        record(SMALL, tmp_path / "c", progress=False)
    with pytest.raises(UserError, match="no readable manifest"):
        record(SMALL, tmp_path / "c", resume=True, progress=False)
    assert (tmp_path / "c" / "mine.txt").read_text() == "not simdepth's"


def test_evaluation_recording_is_the_fixed_episodes_in_the_test_split(tmp_path):
    cfg = replace(SMALL, evaluation=True, sequences=1, steps=2)
    record(cfg, tmp_path, progress=False)
    ds = SimDataset(tmp_path)
    entry = next(iter(ds.manifest["sequences"].values()))
    assert entry["episode_seed"] == 1000 and 100 <= entry["scene_seed"] <= 107
    assert len(ds.split("test")) == entry["frames"] and ds.split("train") == []


def test_an_interrupted_recording_resumes_to_the_unbroken_files(tmp_path, recording, monkeypatch):
    import agents.record as rec

    calls = {"n": 0}
    real = rec.make_policy

    class Dying:
        """The policy of ``make_policy``, killed at its ninth action (in the second sequence)."""

        def __init__(self, name, seed):
            self.policy = real(name, seed)

        def reset(self, env):
            self.policy.reset(env)

        def __call__(self, obs):
            calls["n"] += 1
            if calls["n"] == 9:
                raise KeyboardInterrupt
            return self.policy(obs)

    monkeypatch.setattr(rec, "make_policy", Dying)
    with pytest.raises(KeyboardInterrupt):
        record(SMALL, tmp_path, progress=False)
    done = SimDataset(tmp_path).manifest["sequences"]
    assert len(done) == 1  # the second sequence was cut short
    monkeypatch.setattr(rec, "make_policy", real)
    with pytest.raises(UserError, match="different config"):
        record(replace(SMALL, steps=7), tmp_path, resume=True, progress=False)
    record(SMALL, tmp_path, resume=True, progress=False)
    assert _files(tmp_path) == _files(recording)


def test_the_robot_protocol_scores_a_recording_per_near_band(tmp_path):
    import json
    import warnings

    from depth.protocols import ROBOT_BINS, get_protocol
    from depth.rig import RigMismatchWarning
    from simdepth.cli import main

    cfg = replace(SMALL, evaluation=True, sequences=1, steps=3, height=96, width=320)
    record(cfg, tmp_path / "rec", progress=False)
    protocol = get_protocol("robot", "indoor")
    assert protocol.name == "robot-indoor" and protocol.max_depth == 10.0
    ds = SimDataset(tmp_path / "rec")
    seq, i, _ = ds.split("test")[0]
    gt = ds.depth(seq, i)
    scored = protocol.evaluate(gt, gt, protocol.metric_config("S"))
    assert scored.metrics["abs_rel"] == pytest.approx(0.0)
    assert scored.n_pixels == ((gt > 1e-3) & (gt < 10.0)).sum()
    # The shipped indoor model on frames of its own rig: scored per band, and no rig warning.
    with warnings.catch_warnings():
        warnings.simplefilter("error", RigMismatchWarning)
        code = main(["eval-depth", "--checkpoint", "indoor", "--data", str(tmp_path / "rec"),
                     "--protocol", "robot", "--out", str(tmp_path / "rep"), "--no-progress"])  # fmt: skip
    assert code == 0
    report = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert report["protocol"]["name"] == "robot-indoor"
    assert report["eval"]["bin_edges"] == list(ROBOT_BINS["indoor"])
    assert report["n_images"] == len(ds.split("test"))
    assert 0 < report["metrics"]["abs_rel"] < 1


def test_workers_write_the_files_of_one(recording, tmp_path, monkeypatch):
    """Sequences driven in two processes at once, each with its own environment and GL
    context, are the files one process writes; so is the manifest's list of sequences."""
    import json

    import agents.record as rec

    def no_env_here(cfg):
        raise AssertionError("a sequence was driven in the main process")

    with monkeypatch.context() as m:  # the spawned workers import the module afresh
        m.setattr(rec, "make_env", no_env_here)
        manifest = record(SMALL, tmp_path, progress=False, workers=2)
    assert _files(tmp_path) == _files(recording)
    one = json.loads((recording / "manifest.json").read_text())
    assert manifest["sequences"] == one["sequences"] and manifest["complete"]
    record(SMALL, tmp_path, resume=True, progress=False, workers=1)  # another count resumes it
    assert _files(tmp_path) == _files(recording)
    with pytest.raises(UserError, match="--workers"):
        record(SMALL, tmp_path / "w0", progress=False, workers=0)
