"""What a PPO training run is (:class:`AgentConfig`): PPO's hyperparameters and the run's
budget, folder and evaluations, as ``simdepth train-agent`` takes them and a run folder's
``config.json`` keeps them (read back by :mod:`agents.agent_io` and ``eval-agent``)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class AgentConfig:
    """PPO and the training run."""

    out: str = ""
    """run folder (default runs/agents/{env}__{obs}__{seed}__{time})"""
    steps: int = 20000
    """environment steps to train for (all environments together)"""
    envs: int = 4
    """parallel environments"""
    vec: str = "auto"
    """dummy (one process), subproc (one process per environment) or auto (subproc from 2 envs when the machine has 2+ cores)"""
    seed: int = 0
    """seed of PPO, the environments and the noise"""
    n_steps: int = 128
    """rollout steps per environment between updates"""
    batch_size: int = 64
    """minibatch size"""
    n_epochs: int = 4
    """passes over each rollout"""
    lr: float = 3e-4
    """Adam learning rate"""
    gamma: float = 0.99
    """discount"""
    gae_lambda: float = 0.95
    """GAE lambda"""
    clip_range: float = 0.2
    """PPO clip range"""
    ent_coef: float = 0.0
    """entropy bonus"""
    log_std_init: float = 0.0
    """initial log standard deviation of the Gaussian policy's actions (0: SB3's default, std 1 over actions in [-1, 1], near random driving; -1: std 0.37)"""
    cnn_dim: int = 256
    """features of the image CNN"""
    image_pool: int = 1
    """the CNN reads the image pooled by this factor (depth: the nearest reading of each block, so a thin obstacle stays; 4 turns 96x320 into 24x80, 16x less CNN work)"""
    eval_every: int = 5000
    """steps between evaluations (0: none)"""
    eval_episodes: int = 5
    """episodes per evaluation"""
    eval_scene_seeds: str = "100-107"
    """scenes of the periodic evaluation (disjoint from training by default)"""
    checkpoint_every: int = 5000
    """steps between last.zip checkpoints"""
    threads: int = 1
    """torch threads of the learner process"""
    progress: bool = True
    """progress bar"""
