"""The environments of an :class:`~agents.observations.ObsConfig`: SB3's vectorised training
environments (:func:`make_train_env`) and one for fixed-episode evaluation
(:func:`make_eval_env`)."""

from __future__ import annotations

import gymnasium as gym
import torch
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

import envs  # noqa: F401  (registers the SimDepth ids)
from agents.depth_source import DepthSource, load_depth_source
from agents.observations import ObsConfig, env_kwargs
from simdepth.errors import UserError


class VecKeepKeys(VecEnvWrapper):
    """Keep only ``keys`` of a ``Dict`` observation (terminal observations included): drops
    the ``rgb`` a predicted-depth agent's environment renders for the depth network."""

    def __init__(self, venv: VecEnv, keys: tuple[str, ...]) -> None:
        self.keys = tuple(keys)
        space = spaces.Dict({k: venv.observation_space[k] for k in self.keys})
        super().__init__(venv, observation_space=space)

    def reset(self):
        return {k: v for k, v in self.venv.reset().items() if k in self.keys}

    def step_wait(self):
        obs, rewards, dones, infos = self.venv.step_wait()
        for info in infos:
            if "terminal_observation" in info:
                info["terminal_observation"] = {
                    k: info["terminal_observation"][k] for k in self.keys
                }
        return {k: obs[k] for k in self.keys}, rewards, dones, infos


def _noise(env: gym.Env, cfg: ObsConfig, seed: int | None) -> gym.Env:
    from envs.wrappers import DepthNoise

    return DepthNoise(env, cfg.noise_config(), seed=seed)


def _stereo(env: gym.Env, cfg: ObsConfig, mode: str = "replace") -> gym.Env:
    """``env`` with its depth from the stereo pair (``stereo-depth``; ``fused-depth``: over an
    env whose depth is already the prediction, which it keeps where SGBM has no match, or,
    with ``mode="add"``, beside it as ``depth_stereo`` for :class:`VecFuseStereo`)."""
    from envs.wrappers import StereoDepth

    fill = "incoming" if cfg.obs == "fused-depth" and mode == "replace" else "none"
    try:
        return StereoDepth(env, fill=fill, mode=mode, encoding="uint8")
    except ValueError as err:
        env.close()
        raise UserError(str(err)) from None


def _predicted(env: gym.Env, source: DepthSource) -> gym.Env:
    """``env`` with its depth predicted from its ``rgb`` by ``source``'s model."""
    from envs.wrappers import PredictedDepth

    try:
        return PredictedDepth(env, source.estimator, scale=source.scale)
    except ValueError as err:
        env.close()
        raise UserError(str(err)) from None


def _waypoint(env: gym.Env, cfg: ObsConfig) -> gym.Env:
    """``env`` with the planner's waypoint (and shield) where ``cfg`` asks for them: on the
    depth the agent is handed, so after any noise or depth-prediction wrapper."""
    if not cfg.waypoint:
        return env
    from agents.planner import NOT_EXACT, PlannerConfig, network_settings
    from agents.waypoint import PlannerWaypoint

    # As the baselines drive: a network's depth (predicted, fused) with the world's filters
    # for its errors, stereo depth with the error allowance alone, exact depth as it is.
    if cfg.predicted:
        settings = network_settings(cfg.env_id)
    else:
        settings = NOT_EXACT if cfg.stereo else {}
    config = PlannerConfig(scan=False, **settings)
    return PlannerWaypoint(
        env, config, shield=cfg.shield, shield_steer=cfg.shield_steer, residual=cfg.residual
    )


class _EnvFactory:
    """A picklable ``() -> env`` for SB3's subprocess environments (one training env)."""

    def __init__(self, cfg: ObsConfig, seed: int, threads: int = 1) -> None:
        self.cfg, self.seed, self.threads = cfg, seed, threads

    def __call__(self) -> gym.Env:
        from stable_baselines3.common.monitor import Monitor

        torch.set_num_threads(self.threads)  # renderer and torch threads fight otherwise
        cfg = self.cfg
        if cfg.obs == "pred-depth":
            keys: tuple[str, ...] = ("rgb", "pointgoal")
            extra = {"info_depth_true": cfg.pred_scale == "median-true"}
        elif cfg.stereo:  # StereoDepth adds the depth (fused-depth: VecFuseStereo fuses it)
            keys = ("rgb", "stereo_rgb", "pointgoal")
            extra = {"info_depth_true": cfg.predicted and cfg.pred_scale == "median-true"}
        else:
            keys, extra = (cfg.image_key, "pointgoal"), {}
        extra = {"terminate_on_collision": bool(cfg.terminate_on_collision), **extra}
        env = gym.make(cfg.env_id, **env_kwargs(cfg, keys, **extra))
        if cfg.obs == "noisy-depth":
            env = _noise(env, cfg, self.seed)
        elif cfg.predicted and cfg.waypoint:
            # The planner maps the predicted depth, so it is predicted here, in each
            # environment (its own process with subprocess environments), not batched.
            env = _predicted(env, load_depth_source(cfg))
            if cfg.stereo:
                env = _stereo(env, cfg)
        elif cfg.stereo:
            env = _stereo(env, cfg, mode="add" if cfg.obs == "fused-depth" else "replace")
        env = _waypoint(env, cfg)
        env = Monitor(env, info_keywords=("is_success", "spl", "collisions"))
        env.reset(seed=self.seed)
        env.action_space.seed(self.seed)
        return env


def make_train_env(cfg: ObsConfig, n_envs: int, seed: int, subprocess: bool) -> VecEnv:
    """The vectorised training environments of ``cfg`` (policy keys only), seeded ``seed +
    rank``; predicted depth runs once per step for all of them in this process."""
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    fns = [_EnvFactory(cfg, seed + rank) for rank in range(n_envs)]
    venv: VecEnv = SubprocVecEnv(fns, start_method="spawn") if subprocess else DummyVecEnv(fns)
    venv.seed(seed)
    if cfg.predicted and not cfg.waypoint:  # with the waypoint, each env predicts its own
        from agents.vec_depth import VecFuseStereo, VecPredictedDepth

        source = load_depth_source(cfg)
        try:
            venv = VecPredictedDepth(venv, source.estimator, scale=source.scale)
        except ValueError as err:
            venv.close()
            raise UserError(str(err)) from None
        if cfg.obs == "fused-depth":
            venv = VecFuseStereo(venv)
    if cfg.predicted or cfg.stereo:  # drop the images the depth was made from
        venv = VecKeepKeys(venv, cfg.policy_keys)
    return venv


def make_eval_env(
    cfg: ObsConfig, render: bool = False, source: DepthSource | None = None
) -> gym.Env:
    """One environment of ``cfg`` for fixed-episode evaluation: the delivered ``depth``
    (true, noisy, predicted, stereo or fused) and ``pointgoal``, the exact depth in
    ``info["depth_true"]``, and with ``render`` the top-down map and ``rgb`` for the videos.
    ``rgb`` is rendered only where something reads it (a video, the depth network, an RGB
    agent, the stereo matcher with ``stereo_rgb``): it is half of a step's time.
    ``source``: an already loaded :class:`~agents.depth_source.DepthSource` to reuse."""
    rgb = render or cfg.obs in ("pred-depth", "rgb") or cfg.stereo
    keys = ("rgb", "depth", "pointgoal") if rgb else ("depth", "pointgoal")
    if cfg.stereo:
        keys = ("rgb", "stereo_rgb", "depth", "pointgoal")
    kwargs = env_kwargs(
        cfg,
        keys,
        info_depth_true=True,
        render_mode="rgb_array" if render else None,
        terminate_on_collision=cfg.terminate_on_collision is not False,
    )
    env = gym.make(cfg.env_id, **kwargs)
    if cfg.obs == "noisy-depth":
        env = _noise(env, cfg, None)
    elif cfg.predicted:
        env = _predicted(env, source or load_depth_source(cfg))
    if cfg.stereo:  # fused-depth: over the prediction, kept where SGBM has no match
        env = _stereo(env, cfg)
    return _waypoint(env, cfg)
