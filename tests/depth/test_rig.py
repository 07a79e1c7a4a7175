"""A model knows its rig: the camera rig shipped and exported models record (``depth.rig``),
how a camera's rig is compared with it, and the warnings of the predicted-depth wrappers and
``simdepth eval-depth`` when a model is handed another rig's frames (none on its own rig)."""

from __future__ import annotations

import json
import math
import shutil
import warnings
from dataclasses import replace

import gymnasium as gym
import numpy as np
import pytest
import torch

import envs  # noqa: F401  (registers the SimDepth environments)
from depth.estimator import DepthEstimator
from depth.geometry import intrinsics_from_fovy
from depth.rig import (
    FIX,
    Rig,
    RigMismatchWarning,
    check_rig,
    compare_rigs,
    dataset_rig,
    training_rig,
)
from envs.generate import GenerateConfig, generate
from envs.rig import scene_rig
from envs.wrappers.prediction import PredictedDepth, PredictedDepthVector, env_camera_rig
from simdepth.cli import main

H, W = 96, 320


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(scope="module")
def street():
    """The shipped ``street`` model (trained on the street robot rig)."""
    return DepthEstimator.from_pretrained("street")


@pytest.fixture(scope="module")
def robot_data(tmp_path_factory):
    """One stereo street sequence of 3 frames from the robot's rig (the street model's own)."""
    out = tmp_path_factory.mktemp("robot_rig")
    cfg = GenerateConfig(
        scene="street", camera="robot", sequences=1, frames=3, height=H, width=W, stereo=True,
        seed=3,
    )  # fmt: skip
    generate(cfg, out, progress=False)
    return out


@pytest.fixture(scope="module")
def dataset_rig_data(robot_data, tmp_path_factory):
    """The same frames with a calib.json of the KITTI-like dataset rig (1.65 m, no pitch,
    fovy 29 deg): what ``generate --camera dataset`` writes, without rendering it."""
    out = tmp_path_factory.mktemp("dataset_rig") / "data"
    shutil.copytree(robot_data, out)
    rig = scene_rig("street", "dataset", H, W)
    for calib_path in (out / "sequences").glob("*/calib.json"):
        calib = json.loads(calib_path.read_text())
        calib.update(
            K=rig.K.tolist(), fovy_deg=rig.fovy_deg, camera_height=rig.camera_height,
            pitch_deg=rig.pitch_deg, baseline=rig.baseline,
        )  # fmt: skip
        calib_path.write_text(json.dumps(calib))
    return out


def _rig(fovy=40.0, height=H, width=W, **kw) -> Rig:
    kw = {"camera_height": 1.2, "pitch_deg": 15.0, "baseline": 0.54, **kw}
    return Rig.from_fovy(fovy, height, width, **kw)


# ------------------------------------------------------------------------------------------
# check_rig on hand-made rigs


def test_the_same_rig_has_no_differences_even_at_another_image_size():
    model = _rig()
    assert check_rig(model, model) == []
    assert check_rig(model, _rig(height=192, width=640)) == []  # resized to the model's size


def test_each_difference_beyond_its_tolerance_is_named():
    model = _rig()
    (d,) = check_rig(model, _rig(fovy=30.0))
    assert d.startswith("focal length") and "+36%" in d
    assert check_rig(model, _rig(fovy=40.6)) == []  # 1.9 % in focal length: within 2 %
    (d,) = check_rig(model, _rig(camera_height=1.30))
    assert d.startswith("camera height 1.30 m") and "1.20" in d
    assert check_rig(model, _rig(camera_height=1.24)) == []
    (d,) = check_rig(model, _rig(pitch_deg=17.5))
    assert d.startswith("pitch 17.5 deg")
    assert check_rig(model, _rig(pitch_deg=16.5)) == []
    (d,) = check_rig(model, replace(model, cy=60.0))
    assert d.startswith("principal point cy")
    # A squashed image (4:3 resized to the model's 10:3) changes fx alone.
    assert check_rig(model, Rig.from_fovy(40.0, 96, 128))[0].startswith("focal length fx")
    # Unknown values are not compared.
    assert check_rig(model, _rig(camera_height=None, pitch_deg=None)) == []


def test_the_baseline_is_information_only():
    c = compare_rigs(_rig(), _rig(baseline=0.20))
    assert c.same and c.differences == []
    assert len(c.notes) == 1 and "baseline 0.20 m" in c.notes[0] and "information" in c.notes[0]


def test_a_focal_length_difference_alone_gets_the_rescaling_factor():
    model, camera = _rig(), _rig(fovy=30.0)
    c = compare_rigs(model, camera)
    assert c.focal_scale == pytest.approx(camera.fy / model.fy) and c.focal_scale > 1.3
    assert any("focal-length rescaling applies" in n for n in c.notes)
    # Not with another difference beside it: the factor would not correct the depth.
    assert compare_rigs(model, _rig(fovy=30.0, camera_height=1.65)).focal_scale is None
    assert compare_rigs(model, model).focal_scale is None


def test_the_training_spread_widens_the_tolerance():
    model = scene_rig("street", "robot", H, W)  # fovy 39-41, height 1.15-1.25, pitch 13-17
    assert model.focal_range[0] < model.fy < model.focal_range[1]
    for fovy in (39.0, 41.0):  # the edges of the per-scene jitter are the model's own rig
        assert check_rig(model, _rig(fovy=fovy, camera_height=1.25, pitch_deg=13.0)) == []
    assert check_rig(model, _rig(pitch_deg=18.9)) == []
    assert len(check_rig(model, _rig(pitch_deg=19.5))) == 1
    assert len(check_rig(model, _rig(fovy=43.0))) == 1


def test_the_dataset_rig_differs_from_the_robot_rig_in_focal_length_height_and_pitch():
    diffs = check_rig(scene_rig("street", "robot"), scene_rig("street", "dataset"))
    assert [d.split()[0] for d in diffs] == ["focal", "camera", "pitch"]


def test_a_rig_goes_through_plain_data_and_json():
    rig = scene_rig("indoor", "robot", H, W)
    assert Rig.from_dict(json.loads(json.dumps(rig.to_dict()))) == rig


# ------------------------------------------------------------------------------------------
# Shipped and exported models


def test_the_shipped_models_record_the_robot_rig_they_learnt_on(street):
    from depth.pretrained import known_models

    worlds = {"street": "street", "street_monodepth2": "street", "indoor": "indoor"}
    for name, entry in known_models().items():
        rig = Rig.from_dict(entry["rig"])
        robot = scene_rig(worlds[name], "robot", H, W)
        assert (rig.width, rig.height) == tuple(entry["input_size"]) == (W, H)
        assert check_rig(rig, robot) == [] and rig.fy == pytest.approx(robot.fy)
    assert street.rig is not None
    f = intrinsics_from_fovy(40.0, H, W)[1, 1]
    assert (street.rig.fx, street.rig.fy, street.rig.cx, street.rig.cy) == pytest.approx(
        (f, f, 159.5, 47.5)
    )
    assert (street.rig.camera_height, street.rig.pitch_deg, street.rig.fovy_deg) == (1.2, 15, 40)
    assert street.rig.baseline == 0.54


def test_a_model_without_a_recorded_rig_has_none(tmp_path):
    from depth.checkpoint import save_checkpoint
    from depth.networks import build_depth_net

    net = build_depth_net("resnet18", "unet", full_scale=False)
    path = save_checkpoint(tmp_path / "m.pth", net, height=64, width=96, use_stereo=True)
    assert DepthEstimator.from_checkpoint(path).rig is None


def test_export_takes_the_rig_from_the_training_data(robot_data, tmp_path, capsys):
    from depth import pretrained as P
    from depth.checkpoint import save_checkpoint
    from depth.networks import build_depth_net

    torch.manual_seed(0)
    net = build_depth_net("resnet18", "unet", full_scale=False)
    config = {"data": str(robot_data), "dataset": "sim", "train_split": "train"}
    run = save_checkpoint(tmp_path / "best.pth", net, height=48, width=160, use_stereo=True,
                          config=config)  # fmt: skip
    models = tmp_path / "models"
    main(["export-model", "--checkpoint", str(run), "--name", "mine",
          "--model-dir", str(models), "--storage", "float32"])  # fmt: skip
    out = capsys.readouterr().out
    assert "camera rig it learnt on: fx" in out and "px at 160x48" in out and "pitch" in out
    entry = P.known_models(models)["mine"]
    rig = Rig.from_dict(entry["rig"])
    calib = json.loads(next((robot_data / "sequences").glob("*/calib.json")).read_text())
    assert (rig.width, rig.height) == (160, 48)  # the intrinsics at the network's input size
    assert rig.fy == pytest.approx(calib["K"][1][1] / 2)
    assert rig.camera_height == pytest.approx(calib["camera_height"])
    assert rig.pitch_deg == pytest.approx(calib["pitch_deg"])
    assert rig.baseline == pytest.approx(0.54)
    est = DepthEstimator.from_checkpoint(models / "mine.pth")  # the file carries it too
    assert est.rig == rig

    # Training data that cannot be read: no rig, and the output says so.
    gone = save_checkpoint(tmp_path / "gone.pth", net, height=48, width=160, use_stereo=True,
                           config={**config, "data": str(tmp_path / "nowhere")})  # fmt: skip
    main(["export-model", "--checkpoint", str(gone), "--name", "gone",
          "--model-dir", str(models), "--storage", "float32"])  # fmt: skip
    out = capsys.readouterr().out
    assert "no camera rig recorded" in out and "nowhere: no such folder" in out
    entry = P.known_models(models)["gone"]
    assert "rig" not in entry and "no such folder" in entry["rig_unknown"]
    assert DepthEstimator.from_checkpoint(models / "gone.pth").rig is None


def test_training_checkpoints_carry_the_rig(robot_data, tmp_path):
    from depth.checkpoint import load_checkpoint
    from depth.networks import build_depth_net
    from depth.train import TrainConfig, save_run_checkpoint

    cfg = TrainConfig(data=str(robot_data), height=64, width=192)
    net = build_depth_net("resnet18", "unet", full_scale=False)
    path = tmp_path / "best.pth"
    save_run_checkpoint(path, cfg, net, None, None, 1, 0, 1.0, None, resume_state=False)
    ck = load_checkpoint(path)
    assert Rig.from_dict(ck.extra["rig"]) == training_rig({"data": str(robot_data)}, 64, 192)[0]
    assert DepthEstimator.from_checkpoint(path).rig.height == 64
    assert training_rig({"data": "x", "dataset": "kitti"}, 48, 160)[0] is None


# ------------------------------------------------------------------------------------------
# Warnings: the predicted-depth wrappers


def _rig_warnings(record) -> list[str]:
    return [str(w.message) for w in record if issubclass(w.category, RigMismatchWarning)]


def test_no_warning_on_the_models_own_rig(street):
    env = gym.make("SimDepth/PointNav-Street-v0", obs_keys=("rgb",), scene_seeds=(0, 1))
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        wrapped = PredictedDepth(env, street)
        wrapped.reset(seed=0, options={"scene_seed": 0})
        camera = env_camera_rig(wrapped)  # the loaded world's jittered rig
        wrapped.reset(options={"scene_seed": 1})
    assert _rig_warnings(record) == []
    assert camera is not None and camera.source.endswith("scene seed 0")
    assert wrapped.prediction.rig_comparison.same and wrapped.prediction.depth_factor == 1.0
    wrapped.close()


def test_a_model_on_another_rig_warns_with_both_rigs_and_the_fix(street):
    env = gym.make("SimDepth/PointNav-Indoor-v0", obs_keys=("rgb",))
    with pytest.warns(RigMismatchWarning) as record:
        wrapped = PredictedDepth(env, street)  # before any reset: the indoor robot rig
    (message,) = _rig_warnings(record)
    assert issubclass(RigMismatchWarning, UserWarning)
    assert "focal length" in message and "camera height" in message
    header = next(line for line in message.splitlines() if line.split()[:1] == ["model"])
    assert header.split() == ["model", "environment", "camera"]  # side by side
    assert "131.9, 131.9" in message and "102.9, 102.9" in message  # street's fy, indoor's
    assert FIX in message and "simdepth train-depth" in message
    # Warned once: a reset loading a world of the same rig does not repeat it.
    with warnings.catch_warnings(record=True) as again:
        warnings.simplefilter("always")
        wrapped.reset(seed=0)
    assert _rig_warnings(again) == []
    wrapped.close()


def test_the_vector_wrapper_warns_too(street):
    vec = gym.make_vec("SimDepth/PointNav-Indoor-v0", num_envs=1, vectorization_mode="sync",
                       obs_keys=("rgb",))  # fmt: skip
    with pytest.warns(RigMismatchWarning, match="environment camera"):
        PredictedDepthVector(vec, street)
    vec.close()
    own = gym.make_vec("SimDepth/PointNav-Street-v0", num_envs=1, vectorization_mode="sync",
                       obs_keys=("rgb",))  # fmt: skip
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        PredictedDepthVector(own, street)
    assert _rig_warnings(record) == []
    own.close()


def test_the_stable_baselines3_vector_wrapper_warns_too(street):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.vec_depth import VecPredictedDepth

    for env_id, warns in (
        ("SimDepth/PointNav-Indoor-v0", True),
        ("SimDepth/PointNav-Street-v0", False),
    ):
        venv = DummyVecEnv([lambda env_id=env_id: gym.make(env_id, obs_keys=("rgb",))])
        with warnings.catch_warnings(record=True) as record:
            warnings.simplefilter("always")
            VecPredictedDepth(venv, street)
        assert bool(_rig_warnings(record)) == warns, env_id
        venv.close()


def test_focal_length_rescaling_corrects_the_depth_where_only_the_focal_length_differs(street):
    """A street world from the robot's rig with only the field of view changed (40 -> 30
    deg): the warning names the factor ``tan(20) / tan(15)`` and ``rescale_focal`` multiplies
    the delivered depth by it. Whether that helps depends on the model: the model before depth
    hints put everything 1.36 times too close there (AbsRel 0.24, 0.11 rescaled, scene seed 3's
    first view); the depth-hint `street` model does not (0.158 plain, 0.176 rescaled), so the
    test checks that the factor is applied, not that it helps (docs/models.md)."""
    import mujoco

    env = gym.make("SimDepth/PointNav-Street-v0", obs_keys=("rgb",), scene_seeds=(3,),
                   info_depth_true=True, depth_encoding="float")  # fmt: skip
    env.reset(seed=0)
    model = env.unwrapped.world.model
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "robot/cam2")
    model.cam_fovy[cam] = 30.0
    with pytest.warns(RigMismatchWarning, match="focal-length rescaling applies"):
        wrapped = PredictedDepth(
            env, street, mode="add", encoding="float", depth_error=True, rescale_focal=True
        )
    factor = wrapped.prediction.depth_factor
    assert factor == pytest.approx(math.tan(math.radians(20.0)) / math.tan(math.radians(15.0)))
    rescaled, plain = [], []
    obs, info = wrapped.reset(seed=0)
    for _ in range(3):
        obs, _, _, _, info = wrapped.step(np.array([0.3, 0.0], np.float32))
        rescaled.append(info["depth_error"]["abs_rel"])
        pred = obs["depth_pred"][..., 0] / np.float32(factor)  # (H, W, 1) float metres
        plain.append(wrapped.prediction.errors(pred[None], info["depth_true"][None])[0]["abs_rel"])
    assert all(np.isfinite(plain)) and all(np.isfinite(rescaled))
    assert abs(np.mean(rescaled) - np.mean(plain)) > 0.01, (plain, rescaled)
    wrapped.close()


# ------------------------------------------------------------------------------------------
# Warnings: simdepth eval-depth


def _eval(data, out) -> int:
    return main(["eval-depth", "--checkpoint", "street", "--data", str(data), "--protocol",
                 "sim", "--split", "train", "--max-images", "1", "--figures", "0",
                 "--out", str(out), "--no-progress"])  # fmt: skip


def test_eval_depth_warns_on_frames_of_the_dataset_rig(dataset_rig_data, tmp_path, capsys):
    assert dataset_rig(dataset_rig_data).camera_height == pytest.approx(1.65)
    with pytest.warns(RigMismatchWarning) as record:
        assert _eval(dataset_rig_data, tmp_path / "rep") == 0
    (message,) = _rig_warnings(record)
    assert "camera height 1.65 m against the model's 1.20" in message
    assert "pitch 0.0 deg" in message
    header = next(line for line in message.splitlines() if line.split()[:1] == ["model"])
    assert header.split() == ["model", "dataset"]
    assert "the data's camera rig is not the one street learnt on" in capsys.readouterr().out
    rig = json.loads((tmp_path / "rep" / "metrics.json").read_text())["eval"]["rig"]
    assert len(rig["differences"]) == 3 and rig["model"]["camera_height"] == 1.2


def test_eval_depth_is_quiet_on_the_models_own_rig(robot_data, tmp_path, capsys):
    with warnings.catch_warnings(record=True) as record:
        warnings.simplefilter("always")
        assert _eval(robot_data, tmp_path / "rep") == 0
    assert _rig_warnings(record) == []
    assert "camera rig" not in capsys.readouterr().out
    rig = json.loads((tmp_path / "rep" / "metrics.json").read_text())["eval"]["rig"]
    assert rig["differences"] == []
