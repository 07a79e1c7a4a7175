"""Agent files that run no code: PPO agents are rebuilt from simdepth's own configuration and
given the tensors of a saved ``.zip``, never unpickled.

stable-baselines3 writes an agent as a zip: ``data`` (JSON, in which the spaces, the policy
class, its keyword arguments, the schedules and the buffers are cloudpickle blobs), and
``policy.pth`` and ``policy.optimizer.pth`` (``torch.save`` of state dicts). ``PPO.load``
unpickles the blobs, so a crafted ``model.zip`` runs any code it carries. Here a ``train-agent``
run's agent is made the way training made it (:func:`new_model`, from the run's
``config.json``: its observation, its network size, its hyper-parameters), and only three things
come from the file: the policy's and the optimizer's tensors, through
``torch.load(weights_only=True)``, and the plain JSON numbers of its progress (steps done,
updates made). The pickled blobs are never read. A file whose tensors do not fit the
configured network, or that holds anything but tensors where they belong, is refused with a
message.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path
from typing import TYPE_CHECKING

import gymnasium as gym
import torch

from simdepth.errors import UserError

if TYPE_CHECKING:
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecEnv

    from agents.agent_config import AgentConfig
    from agents.observations import ObsConfig

PROGRESS_KEYS = ("num_timesteps", "_n_updates", "_episode_num")
"""The plain JSON numbers of a saved agent that resume carries over."""


class _Spaces(gym.Env):
    """An environment that only has the spaces of the policy's observation and action; the
    network is built from them (nothing is rendered)."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space) -> None:
        self.observation_space, self.action_space = observation_space, action_space

    def reset(self, *, seed=None, options=None):
        raise RuntimeError("a spaces-only environment does not run")

    def step(self, action):
        raise RuntimeError("a spaces-only environment does not run")


def policy_spaces_env(obs: ObsConfig) -> VecEnv:
    """A vectorised environment with the spaces the policy of ``obs`` sees (the training
    environment's policy keys), for building a network to load weights into."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.observations import env_kwargs

    env = gym.make(obs.env_id, **env_kwargs(obs, (obs.image_key, "pointgoal")))  # no scene
    spaces = (env.observation_space, env.action_space)
    env.close()
    if obs.waypoint:
        from agents.waypoint import with_waypoint

        spaces = (with_waypoint(spaces[0], obs.residual), spaces[1])
    return DummyVecEnv([lambda: _Spaces(*spaces)])


def new_model(agent: AgentConfig, venv: VecEnv, tensorboard_log: str | None = None) -> PPO:
    """The PPO agent ``train-agent`` trains for ``agent``'s settings on ``venv``."""
    from stable_baselines3 import PPO

    from agents.extractor import DepthGoalExtractor

    return PPO(
        "MultiInputPolicy",
        venv,
        n_steps=agent.n_steps,
        batch_size=agent.batch_size,
        n_epochs=agent.n_epochs,
        learning_rate=agent.lr,
        gamma=agent.gamma,
        gae_lambda=agent.gae_lambda,
        clip_range=agent.clip_range,
        ent_coef=agent.ent_coef,
        policy_kwargs=dict(
            features_extractor_class=DepthGoalExtractor,
            features_extractor_kwargs=dict(cnn_dim=agent.cnn_dim, pool=agent.image_pool),
            log_std_init=agent.log_std_init,
        ),
        tensorboard_log=tensorboard_log,
        seed=agent.seed,
        device="cpu",
        verbose=0,
    )


def _tensors(archive: zipfile.ZipFile, name: str, path: Path) -> dict:
    try:
        with archive.open(name) as f:
            state = torch.load(f, map_location="cpu", weights_only=True)
    except KeyError:
        raise UserError(f"{path}: no {name} in it (not a stable-baselines3 agent file?)") from None
    except Exception as err:  # noqa: BLE001 - weights_only refuses anything but tensors
        raise UserError(
            f"{path}: {name} holds more than tensors and is not loaded ({type(err).__name__}: "
            f"{str(err).splitlines()[0] if str(err) else ''}); simdepth never unpickles agent "
            "files"
        ) from None
    if not isinstance(state, dict):
        raise UserError(f"{path}: {name} is not a state dict")
    return state


def read_agent_file(path: str | Path) -> tuple[dict, dict, dict | None]:
    """``(progress, policy_state, optimizer_state)`` of a saved agent, read without running
    any code from it: the plain numbers of :data:`PROGRESS_KEYS` from ``data`` (JSON), the
    tensors through ``torch.load(weights_only=True)``."""
    path = Path(path)
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError) as err:
        raise UserError(f"{path}: not a readable agent file ({err})") from None
    with archive:
        names = set(archive.namelist())
        progress = {}
        if "data" in names:
            try:
                data = json.loads(archive.read("data").decode("utf-8"))
            except (UnicodeDecodeError, json.JSONDecodeError) as err:
                raise UserError(f"{path}: its data entry is not JSON ({err})") from None
            progress = {
                k: int(data[k])
                for k in PROGRESS_KEYS
                if isinstance(data.get(k), int) and not isinstance(data.get(k), bool)
            }
        policy = _tensors(archive, "policy.pth", path)
        optimizer = (
            _tensors(archive, "policy.optimizer.pth", path)
            if "policy.optimizer.pth" in names
            else None
        )
    return progress, policy, optimizer


def load_into(model: PPO, path: str | Path, with_optimizer: bool = False) -> PPO:
    """``model`` (built by :func:`new_model`) with the policy tensors of the agent file
    ``path``, and with ``with_optimizer`` the optimizer's state and the training progress."""
    progress, policy, optimizer = read_agent_file(path)
    try:
        model.policy.load_state_dict(policy)
    except RuntimeError as err:
        raise UserError(
            f"{path}: its network does not match the run's config.json ({str(err).splitlines()[0]})"
        ) from None
    if with_optimizer:
        if optimizer is None:
            raise UserError(f"{path}: no optimizer state to resume from")
        try:
            model.policy.optimizer.load_state_dict(optimizer)
        except (ValueError, KeyError, RuntimeError) as err:
            raise UserError(f"{path}: its optimizer state does not fit ({err})") from None
        for key, value in progress.items():
            setattr(model, key, value)
    return model
