"""The dataset generator: layout, determinism, resume after a kill, shards, bad input, CLI."""

from __future__ import annotations

import hashlib
import json
import os
import signal
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest
from _cli import run_cli, start_cli

from depth.readers.sim import SimDataset
from envs.generate import GenerateConfig, generate

SMALL = dict(scene="indoor", sequences=2, frames=4, height=48, width=64, seed=11)


def _digest(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file() and p.name != "manifest.json"
    }


def _cli(*args, **kw):
    return run_cli(*args, **kw)


def test_layout_and_reader(street_data):
    ds = SimDataset(street_data)
    assert ds.scene == "street" and ds.stereo and len(ds.sequences) == 3
    seq = ds.sequences[0]
    for side in ("l", "r"):
        assert ds.rgb(seq, 0, side).shape == (96, 320, 3)
        d = ds.depth(seq, 0, side)
        assert d.dtype == np.float32 and d.shape == (96, 320) and (d == 0).any() and (d > 0).any()
        assert ds.poses(seq, side).shape == (6, 4, 4)
    assert ds.intrinsics(seq).shape == (3, 3)
    assert ds.baseline(seq) == pytest.approx(0.54)
    assert len(ds.timestamps(seq)) == 6
    # splits: Monodepth2 lines, frames with both neighbours, test on its own sequence
    train, val, test = ds.split("train"), ds.split("val"), ds.split("test")
    assert {e[0] for e in train}.isdisjoint({e[0] for e in test})
    assert {e[0] for e in val}.isdisjoint({e[0] for e in test} | {e[0] for e in train})
    assert all(1 <= i <= 4 for _, i, _ in train) and {s for *_, s in train} == {"l", "r"}
    assert [i for s, i, _ in test] == list(range(6))
    manifest = json.loads((street_data / "manifest.json").read_text())
    assert manifest["complete"] and manifest["versions"]["mujoco"] == mujoco.__version__
    seeds = {v["split"]: v["scene_seed"] for v in manifest["sequences"].values()}
    assert len(set(seeds.values())) == 3
    # the saved scene reloads into the same world
    m = mujoco.MjModel.from_xml_path(str(ds.scene_xml(seq)))
    assert m.ngeom > 100 and m.ncam == 2


def test_static_frames_are_flagged_and_skipped(tmp_path):
    """A street run whose car stops: the stop frames are static and not in the train split."""
    from envs.trajectories import street_speed_profile

    # find a seed whose speed profile holds a stop within 40 frames
    seed = next(
        s
        for s in range(40)
        if (
            np.diff(street_speed_profile(np.random.default_rng([1000 * s, 2]), 40, 10.0)) < 0.01
        ).any()
    )
    generate(
        GenerateConfig(
            scene="street",
            sequences=1,
            frames=40,
            height=24,
            width=32,
            seed=seed,
            val_sequences=0,
            test_sequences=0,
        ),
        tmp_path,
        progress=False,
    )
    ds = SimDataset(tmp_path)
    static = ds.static_frames(ds.sequences[0])
    assert static
    P = ds.poses(ds.sequences[0])
    for i in static:
        assert np.linalg.norm(P[i, :3, 3] - P[i - 1, :3, 3]) < 0.01
    assert static.isdisjoint({i for _, i, _ in ds.split("train")})


def test_same_seed_same_bytes_other_seed_differs(tmp_path):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    generate(GenerateConfig(**SMALL), a, progress=False)
    generate(GenerateConfig(**SMALL), b, workers=2, progress=False)
    generate(GenerateConfig(**{**SMALL, "seed": 12}), c, progress=False)
    # seed 12 names its sequences indoor_012_*: compare frames by position
    c_named = c / "sequences"
    for p in sorted(c_named.iterdir()):
        p.rename(c_named / p.name.replace("_012_", "_011_"))
    da, db, dc = _digest(a), _digest(b), _digest(c)
    assert da == db  # identical, also with two worker processes
    frames = {k for k in da if "/image_02/" in k or "/depth_02/" in k}
    assert frames <= dc.keys() and all(da[k] != dc[k] for k in frames if "/image_02/" in k)


def test_robot_camera_rig_is_the_navigation_robots(tmp_path):
    """``--camera robot`` renders from the rig the PointNav robot carries, scene by scene."""
    from envs.nav_world import NavWorld

    cfg = GenerateConfig(**{**SMALL, "sequences": 1, "frames": 3, "camera": "robot"})
    generate(cfg, tmp_path / "r", progress=False)
    calib = json.loads(next((tmp_path / "r").rglob("calib.json")).read_text())
    world = NavWorld("indoor", cfg.scene_seed(0), texture_size=16)
    rig = world.scene.rig
    assert calib["camera_height"] == pytest.approx(rig.height, abs=1e-9)
    assert calib["pitch_deg"] == pytest.approx(rig.pitch_deg, abs=1e-9)
    assert calib["fovy_deg"] == pytest.approx(rig.fovy_deg, abs=1e-9)
    assert abs(rig.height - 1.0) <= 0.05 and abs(rig.pitch_deg - 15.0) <= 2.0
    with pytest.raises(ValueError, match="--camera"):
        GenerateConfig(camera="drone").validate()


def _closest_approach(cfg: GenerateConfig, k: int) -> float:
    """Nearest distance in the floor plane, over a sequence, from either camera to the scene's
    geometry between 5 cm and 2 m (a 2 cm occupancy grid's distance field)."""
    import cv2

    from envs.occupancy import occupancy_from_model
    from envs.plan import plan_sequence

    plan = plan_sequence(cfg, k)
    model = plan.scene.model
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    x0, y0, x1, y1 = plan.scene.layout["bounds"]
    grid = occupancy_from_model(
        model, data, (x0 - 0.5, y0 - 0.5, x1 + 0.5, y1 + 0.5), res=0.02, exclude_bodies=("rig",)
    )
    dist = cv2.distanceTransform((~grid.occupied).astype(np.uint8), cv2.DIST_L2, 5) * grid.res
    return min(
        float(dist[grid.to_cell(x, y)]) for pose in plan.poses.values() for x, y in pose[:, :2, 3]
    )


def test_robot_rig_walks_as_near_obstacles_as_the_robot_drives():
    """Indoors the robot's rig walks nearer to walls and furniture than the dataset rig (the
    navigating robot comes to 0.3 m of them), and neither camera ever enters the geometry."""
    near = {}
    for camera in ("robot", "dataset"):
        cfg = GenerateConfig(
            **{**SMALL, "frames": 100, "camera": camera, "stereo": True, "texture_size": 16}
        )
        near[camera] = [_closest_approach(cfg, k) for k in range(2)]
    assert min(near["robot"] + near["dataset"]) > 0.15, near
    assert max(near["robot"]) < min(near["dataset"]), near


def test_indoor_walk_plans_past_a_diagonal_pinch():
    """Scene 10010's free space, grown by the robot rig's clearance, is one 8-connected piece
    whose start corner reaches no goal through a diagonal pinch: the walk then takes the
    4-connected piece (this sequence had stopped a 32-sequence run)."""
    from envs.plan import plan_sequence

    cfg = GenerateConfig(
        scene="indoor", sequences=11, frames=100, height=48, width=64, seed=10, camera="robot"
    )
    plan = plan_sequence(cfg, 10)
    xy = plan.poses["cam2"][:, :2, 3]
    assert np.linalg.norm(np.diff(xy, axis=0), axis=1).sum() > 3.0


def test_indoor_plaster_has_fine_detail():
    """Painted indoor walls carry a fine grain on top of the mottling (the photometric loss
    needs detail at the camera's pixel), finite at the tiny sizes tests use."""
    from envs.textures import noise, plaster

    def fine(image):
        return np.abs(np.diff(image.astype(np.float32).mean(2), axis=1)).mean()

    rng = np.random.default_rng(0)
    assert fine(plaster(rng, 256)) > 3 * fine(noise(rng, 256))
    for size in (8, 16, 32):
        tex = plaster(rng, size)
        assert tex.shape == (size, size, 3) and tex.dtype == np.uint8 and tex.std() > 0


def test_resume_after_kill_gives_identical_files(tmp_path):
    cfg = [
        "generate",
        "--scene",
        "street",
        "--sequences",
        "2",
        "--frames",
        "16",
        "--height",
        "48",
        "--width",
        "64",
        "--seed",
        "5",
        "--no-progress",
    ]
    clean, killed = tmp_path / "clean", tmp_path / "killed"
    assert _cli(*cfg, "--out", str(clean)).returncode == 0
    proc = start_cli(*cfg, "--out", killed)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(killed.glob("sequences/*/image_02/data/*.png"))) < 6:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    n_before = len(list(killed.glob("sequences/*/image_02/data/*.png")))
    assert 0 < n_before < 32, "the kill should land mid-run"
    assert not json.loads((killed / "manifest.json").read_text())["complete"]
    # without --resume the non-empty folder is refused
    r = _cli(*cfg, "--out", str(killed))
    assert r.returncode == 2 and "--resume" in r.stderr
    r = _cli(*cfg, "--out", str(killed), "--resume")
    assert r.returncode == 0, r.stderr
    assert _digest(killed) == _digest(clean)
    assert json.loads((killed / "manifest.json").read_text())["complete"]
    assert not list(killed.rglob("*.tmp"))


def _children(pid: int) -> set[int]:
    kids = set()
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.add(int(stat.parent.name))
    return kids


def test_workers_exit_when_generate_is_killed(tmp_path):
    proc = start_cli("generate", "--scene", "indoor", "--sequences", "4", "--frames", "400",
                     "--height", "48", "--width", "64", "--workers", "2", "--no-progress",
                     "--out", tmp_path / "o")  # fmt: skip
    deadline, workers = time.time() + 120, set()
    while time.time() < deadline and not any((tmp_path / "o").rglob("*.png")):
        time.sleep(0.1)
    workers = {k for k in _children(proc.pid) if "python" in Path(f"/proc/{k}/cmdline").read_text()}
    assert len(workers) >= 2, "the workers should be rendering"
    proc.kill()
    proc.wait()
    deadline = time.time() + 20
    while time.time() < deadline and any(Path(f"/proc/{k}").exists() for k in workers):
        time.sleep(0.2)
    alive = [k for k in workers if Path(f"/proc/{k}").exists()]
    for k in alive:  # do not leave them behind if the test fails
        os.kill(k, signal.SIGKILL)
    assert not alive, "workers kept rendering after generate was killed"


def test_shards_partition_the_run(tmp_path):
    full, s0, s1 = tmp_path / "full", tmp_path / "s0", tmp_path / "s1"
    cfg = {**SMALL, "sequences": 3}
    generate(GenerateConfig(**cfg), full, progress=False)
    generate(GenerateConfig(**cfg), s0, shard="0/2", progress=False)
    generate(GenerateConfig(**cfg), s1, shard="1/2", progress=False)
    d0 = {k: v for k, v in _digest(s0).items() if k.startswith("sequences")}
    d1 = {k: v for k, v in _digest(s1).items() if k.startswith("sequences")}
    assert d0.keys().isdisjoint(d1.keys())
    dfull = {k: v for k, v in _digest(full).items() if k.startswith("sequences")}
    assert {**d0, **d1} == dfull


@pytest.mark.parametrize(
    "args, message",
    [
        (["--height", "0"], "--height must be positive"),
        (["--width", "-5"], "--width must be positive"),
        (["--frames", "2"], "at least 3"),
        (["--sequences", "0"], "--sequences must be positive"),
        (["--shard", "3/2"], "--shard"),
        (["--workers", "0"], "--workers"),
        (
            ["--sequences", "2", "--val-sequences", "1", "--test-sequences", "1"],
            "none of 2 for training",
        ),
    ],
)
def test_bad_arguments_fail_before_work(tmp_path, args, message):
    r = _cli("generate", "--out", str(tmp_path / "o"), *args)
    assert r.returncode == 2 and message in r.stderr, r.stderr
    assert not (tmp_path / "o" / "sequences").exists()


def test_unknown_scene_and_non_empty_folder(tmp_path):
    r = _cli("generate", "--scene", "moon", "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and "unknown scene 'moon' (choose from street, indoor)" in r.stderr
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "notes.txt").write_text("mine")
    r = _cli("generate", "--out", str(tmp_path / "full"))
    assert r.returncode == 2 and "not empty" in r.stderr and "--overwrite" in r.stderr
    r = _cli("generate", "--out", str(tmp_path / "full"), "--resume")
    assert r.returncode == 2 and "not a simdepth dataset" in r.stderr


def test_resume_with_other_config_is_refused(tmp_path):
    generate(GenerateConfig(**SMALL), tmp_path, progress=False)
    with pytest.raises(ValueError, match="frames: 4 -> 5"):
        generate(GenerateConfig(**{**SMALL, "frames": 5}), tmp_path, resume=True, progress=False)


def test_overwrite_replaces_dataset_but_keeps_foreign_files(tmp_path):
    generate(GenerateConfig(**SMALL), tmp_path, progress=False)
    (tmp_path / "notes.txt").write_text("mine")
    generate(GenerateConfig(**{**SMALL, "sequences": 1}), tmp_path, overwrite=True, progress=False)
    assert len(SimDataset(tmp_path).sequences) == 1 and (tmp_path / "notes.txt").exists()
    # A user file inside the dataset's sequences/ survives too; a folder that is not a
    # simdepth dataset is refused and left as it was.
    (tmp_path / "sequences" / "mine.txt").write_text("mine")
    generate(GenerateConfig(**SMALL), tmp_path, overwrite=True, progress=False)
    assert (tmp_path / "sequences" / "mine.txt").read_text() == "mine"
    other = tmp_path / "other"
    (other / "sequences").mkdir(parents=True)
    (other / "sequences" / "keep.txt").write_text("keep")
    with pytest.raises(FileExistsError, match="not a simdepth dataset"):
        generate(GenerateConfig(**SMALL), other, overwrite=True, progress=False)
    assert (other / "sequences" / "keep.txt").read_text() == "keep"


def test_disk_space_is_checked_first(tmp_path, monkeypatch):
    import shutil

    from envs import generate as gen

    monkeypatch.setattr(shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10, 10, 1000))
    with pytest.raises(OSError, match="not enough disk space"):
        gen.generate(GenerateConfig(**SMALL), tmp_path / "o", progress=False)


def test_missing_gl_backend_names_packages(monkeypatch):
    from envs import gl

    monkeypatch.setattr(gl, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "osmesa")

    def fail(name):
        raise ImportError(f"no {name}")

    monkeypatch.setattr(gl.importlib, "import_module", fail)
    with pytest.raises(gl.GLBackendError, match="apt-get install libosmesa6"):
        gl.gl_context_class()


def test_show_writes_contact_sheet(street_data, tmp_path):
    out = tmp_path / "sheet.png"
    r = _cli("show", str(street_data), "--frames", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    import cv2

    img = cv2.imread(str(out))
    assert img.shape[1] == 2 * 640 + 4 and img.shape[0] > 2 * 3 * 100
    r = _cli("show", str(tmp_path))
    assert r.returncode == 2 and "not a simdepth dataset" in r.stderr


def test_cli_help_lists_commands():
    r = _cli("--help")
    assert r.returncode == 0 and "generate" in r.stdout and "show" in r.stdout


def test_every_command_prints_its_help(capsys):
    """In-process (a subprocess per command is slow); a literal '%' in an option's docstring
    once broke `simdepth baseline --help`."""
    from simdepth.cli import COMMANDS, main

    for name in COMMANDS:
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0, name
        assert "usage: simdepth " + name in capsys.readouterr().out


def test_unwritable_out_is_refused_before_any_work(tmp_path, capsys):
    """Every command with an ``--out`` checks it first: a path under a file, and one under a
    read-only file system (sysfs), are refused with the path named, before any work."""
    from simdepth.cli import main

    blocker = tmp_path / "a_file"
    blocker.write_text("")
    ckpt, data = str(tmp_path / "none.pth"), str(tmp_path / "nodata")
    commands = [
        ["generate", "--sequences", "1"],
        ["train-depth", "--data", data],
        ["eval-depth", "--checkpoint", str(blocker), "--data", str(tmp_path), "--protocol", "sim"],
        ["predict", str(tmp_path), "--checkpoint", ckpt],
        ["baseline", "--episodes", "1"],
        ["train-agent", "--steps", "8"],
        ["eval-agent", "--agent", str(tmp_path)],
        ["demo", "--quick"],
    ]
    for out, why in (
        (blocker / "run", "is a file, not a folder"),
        (Path("/sys/simdepth"), "cannot write"),
    ):
        for argv in commands:
            assert main([*argv, "--out", str(out)]) == 2, argv
            err = capsys.readouterr().err
            assert why in err and str(out) in err, (argv, err)
    assert blocker.read_text() == ""


def test_robot_drives_and_turns():
    from envs.robot import add_robot, wheel_speeds
    from envs.scenes.builder import RigConfig

    spec = mujoco.MjSpec()
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[20, 20, 0.1])
    add_robot(
        spec, pos=(1.0, 2.0, 0.0), yaw=0.5, rig=RigConfig(height=1.2, baseline=0.2, fovy_deg=50)
    )
    m = spec.compile()
    d = mujoco.MjData(m)
    d.ctrl[:] = wheel_speeds(0.5, 0.0)
    for _ in range(1500):
        mujoco.mj_step(m, d)
    moved = d.qpos[:2] - [1.0, 2.0]
    assert np.linalg.norm(moved) > 0.8
    assert abs(np.arctan2(moved[1], moved[0]) - 0.5) < 0.05  # straight ahead along its yaw
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "robot/cam2")
    assert 1.1 < d.cam_xpos[cam][2] < 1.3
    yaw0 = 2 * np.arctan2(d.qpos[6], d.qpos[3])
    d.ctrl[:] = wheel_speeds(0.0, 1.0)
    for _ in range(500):
        mujoco.mj_step(m, d)
    assert 2 * np.arctan2(d.qpos[6], d.qpos[3]) - yaw0 > 0.3  # counter-clockwise


def test_env_var_default_backend():
    assert os.environ.get("MUJOCO_GL") in ("egl", "osmesa")
