"""Shared fixtures: tiny generated datasets (built once per test session)."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from envs.generate import GenerateConfig, generate  # noqa: E402

TINY = dict(
    sequences=3,
    frames=6,
    height=96,
    width=320,
    stereo=True,
    seed=7,
    val_sequences=1,
    test_sequences=1,
)


def _generated(tmp_path_factory, scene: str, **config):
    out = tmp_path_factory.mktemp(scene)
    generate(GenerateConfig(scene=scene, **{**TINY, **config}), out, progress=False)
    return out


@pytest.fixture(scope="session")
def street_data(tmp_path_factory):
    """A generated street dataset: 3 stereo sequences x 6 frames at 96x320."""
    return _generated(tmp_path_factory, "street")


@pytest.fixture(scope="session")
def street_train_data(tmp_path_factory):
    """A generated street dataset with a little more to train on: 5 stereo sequences x 10
    frames at 96x320 (3 training sequences, 48 training images: 12 steps an epoch at batch 4)."""
    return _generated(tmp_path_factory, "street", sequences=5, frames=10)


@pytest.fixture(scope="session")
def indoor_data(tmp_path_factory):
    """A generated indoor dataset: 3 stereo sequences x 6 frames at 96x320."""
    return _generated(tmp_path_factory, "indoor")


@pytest.fixture(scope="session")
def street_robot_data(tmp_path_factory):
    """:func:`street_data` from the navigation robot's camera rig (the view the shipped models
    were trained on and the agents see)."""
    return _generated(tmp_path_factory, "street", camera="robot")


@pytest.fixture(scope="session")
def indoor_robot_data(tmp_path_factory):
    """:func:`indoor_data` from the navigation robot's camera rig."""
    return _generated(tmp_path_factory, "indoor", camera="robot")


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a test module (restored after it)."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture
def inference_on_one_thread():
    """For a module of inference tests (``pytestmark = pytest.mark.usefixtures(...)``): one
    torch thread and no autograd, restored after each test, so that other modules keep both."""
    import torch
    from _depth_helpers import one_torch_thread

    with one_torch_thread(), torch.no_grad():
        yield
