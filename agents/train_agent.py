"""``simdepth train-agent``: PPO (stable-baselines3, ``MultiInputPolicy``) on PointNav with true,
noisy or BDEdepth-predicted depth, or RGB, beside the goal vector.

    simdepth train-agent --obs true-depth --steps 20000 --envs 4 --out runs/agents/true
    simdepth train-agent --obs pred-depth --depth-checkpoint runs/indoor/best.pth --steps 20000

Read top to bottom: the config, seeding, environments, the model (or the resumed one), the
callbacks, the loop. The run folder (default ``runs/agents/{env}__{obs}__{seed}__{time}``):

| file | what |
|---|---|
| ``config.json`` | the observation and training configs (what ``eval-agent`` rebuilds from) |
| ``model.zip`` | the final agent (stable-baselines3's format; simdepth loads only its tensors: :mod:`agents.agent_io`) |
| ``last.zip`` | the latest agent, every ``--checkpoint-every`` steps (``--resume`` continues it) |
| ``best_model.zip``, ``eval/evaluations.npz`` | ``EvalCallback``: best mean reward, success rates |
| ``tb/`` | TensorBoard: SB3's scalars, ``eval/success_rate``, the hyper-parameters |
| ``summary.json`` | steps, wall time, steps/s, the last evaluation |
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from agents.agent_config import AgentConfig  # noqa: F401  (re-exported)
from agents.env_factory import make_train_env
from agents.observations import ObsConfig, parse_seeds
from simdepth.errors import Interrupted, UserError


def run_name(obs: ObsConfig, cfg: AgentConfig) -> str:
    env = obs.env_id.split("/")[-1].split("-v")[0]
    return f"{env}__{obs.obs}__{cfg.seed}__{int(time.time())}"


class ProgressBar(BaseCallback):
    """A tqdm bar over environment steps (SB3's own needs ``rich``)."""

    def __init__(self, total: int) -> None:
        super().__init__()
        self.total = total

    def _on_training_start(self) -> None:
        from tqdm import tqdm

        self.bar = tqdm(
            total=self.total, initial=self.num_timesteps, unit="step", desc="train-agent"
        )

    def _on_step(self) -> bool:
        self.bar.update(self.training_env.num_envs)
        buf = self.model.ep_info_buffer
        if buf:
            self.bar.set_postfix(
                ep_rew=f"{np.mean([e['r'] for e in buf]):.2f}",
                success=f"{np.mean([e.get('is_success', 0) for e in buf]):.2f}",
                refresh=False,
            )
        return True

    def _on_training_end(self) -> None:
        self.bar.close()


class SaveLast(BaseCallback):
    """Save the agent to ``path`` every ``every`` steps (atomically: a temporary file, then
    ``os.replace``), so ``--resume`` finds a complete file after a kill."""

    def __init__(self, path: Path, every: int, stop=None) -> None:
        super().__init__()
        self.path, self.every, self._next = path, every, 0
        self.stop = stop  # an simdepth.io.StopSignals: a SIGINT / SIGTERM ends the training

    def _on_training_start(self) -> None:
        self._next = self.num_timesteps + self.every

    def _on_step(self) -> bool:
        if self.every and self.num_timesteps >= self._next:
            self.save()
            self._next += self.every
        return self.stop is None or self.stop.signum is None

    def save(self) -> None:
        # The temporary name remove_stale_temporaries() knows (``.NAME.<id>.tmp``).
        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self.model.save(tmp)
        os.replace(tmp, self.path)


class HParams(BaseCallback):
    """Record the hyper-parameters in TensorBoard's HPARAMS tab once training starts, and the
    episodes' success rate and SPL (from ``Monitor``) after every rollout."""

    def __init__(self, hparams: dict) -> None:
        super().__init__()
        self.hparams = hparams

    def _on_training_start(self) -> None:
        from stable_baselines3.common.logger import HParam

        metrics = {"rollout/ep_rew_mean": 0.0, "eval/success_rate": 0.0}
        self.logger.record(
            "hparams", HParam(self.hparams, metrics), exclude=("stdout", "log", "json", "csv")
        )

    def _on_rollout_end(self) -> None:
        buf = self.model.ep_info_buffer
        if buf:
            self.logger.record("rollout/success_rate", np.mean([e["is_success"] for e in buf]))
            self.logger.record("rollout/spl", np.mean([e["spl"] for e in buf]))

    def _on_step(self) -> bool:
        return True


def _flat_hparams(obs: ObsConfig, cfg: AgentConfig) -> dict:
    out = {}
    for prefix, d in (("obs", asdict(obs)), ("ppo", asdict(cfg))):
        for k, v in d.items():
            out[f"{prefix}/{k}"] = v if isinstance(v, int | float | str | bool) else str(v)
    return out


#: Options a resumed ``train-agent`` run may change: they do not change what it trains
#: (``steps`` only moves where it ends: PPO's learning rate here is constant).
RESUME_MAY_CHANGE = ("out", "steps", "vec", "threads", "checkpoint_every", "progress")


def portable(obs: ObsConfig) -> ObsConfig:
    """``obs`` with its file paths (depth checkpoint, calibration data) made absolute, so that
    the run's config.json still finds them from another working directory (a shipped model's
    name stays a name)."""
    from dataclasses import replace

    return replace(obs, **{k: _absolute(getattr(obs, k)) for k in _PATH_OPTIONS})


_PATH_OPTIONS = ("depth_checkpoint", "calibrate")


def _absolute(value: str) -> str:
    """An existing file or folder's absolute path; anything else (a model name, "") as is."""
    return str(Path(value).resolve()) if value and Path(value).exists() else value


def check_agent_folder(out: Path, obs: ObsConfig, cfg: AgentConfig, resume: bool) -> None:
    """Refuse a start in a non-empty folder, and a ``--resume`` of a folder that is not a
    train-agent run with a ``last.zip``, or with options that would change the run."""
    config = out / "config.json"
    if not resume:
        if out.exists() and any(out.iterdir()):
            raise UserError(f"run folder {out} is not empty: pass --resume or choose another --out")
        return
    try:
        old = json.loads(config.read_text())
    except FileNotFoundError:
        raise UserError(
            f"--resume: {out} is not a train-agent run (no config.json); drop --resume to "
            "start a new run in an empty folder"
        ) from None
    except (OSError, ValueError) as err:
        raise UserError(f"--resume: cannot read {config}: {err}") from None
    if not isinstance(old, dict) or set(old) != {"obs", "agent"}:
        raise UserError(
            f"--resume: {out} is not a train-agent run ({config} is another command's); "
            "choose the agent run's own folder"
        )
    if not (out / "last.zip").is_file():
        raise UserError(
            f"--resume: {out} has no last.zip (stopped before its first checkpoint); nothing "
            "to resume: start afresh in an empty folder, without --resume"
        )
    for key in _PATH_OPTIONS:  # runs made before paths were stored absolute
        old["obs"][key] = _absolute(old["obs"].get(key, ""))
    diff = [
        f"--{k.replace('_', '-')} {a!r} -> {b!r}"
        for part, given in (("obs", asdict(portable(obs))), ("agent", asdict(cfg)))
        for k, b in given.items()
        if (a := old[part].get(k, b)) != b and not (part == "agent" and k in RESUME_MAY_CHANGE)
    ]
    if diff:
        raise UserError(
            f"--resume with options that change the run in {out}: {', '.join(diff)}; resume "
            "with the run's own options (config.json) or start a new run (options a resume "
            f"may change: {', '.join(RESUME_MAY_CHANGE)})"
        )


def train_agent(obs: ObsConfig, cfg: AgentConfig, resume: bool = False) -> dict:
    """Train (or resume) a PPO agent; returns the run's summary. The run folder is locked
    (``.lock``) while it trains."""
    import torch
    from stable_baselines3.common.utils import set_random_seed

    from simdepth.io import FolderLocked, RunLock, atomic_write_json, remove_stale_temporaries

    # -- seeding first
    set_random_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    out = Path(cfg.out or Path("runs/agents") / run_name(obs, cfg))
    obs = portable(obs)
    check_agent_folder(out, obs, cfg, resume)  # before anything is written
    lock = RunLock(out, "train-agent")
    try:
        lock.acquire()
    except FolderLocked as err:
        raise UserError(str(err)) from None
    try:
        # What a kill in the middle of a save left (the complete last.zip is beside it).
        remove_stale_temporaries(out, ("last.zip",))
        atomic_write_json(out / "config.json", {"obs": asdict(obs), "agent": asdict(cfg)})
        return _train_agent(obs, cfg, out, resume)
    finally:
        lock.release()


def _environments(obs: ObsConfig, cfg: AgentConfig):
    """``(venv, eval_env, subprocess)``: the training environments (in subprocesses where
    ``--vec`` asks, or ``auto`` finds several of them and several cores) and, with
    ``--eval-every``, the evaluation environment on the eval scenes (else None)."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecTransposeImage

    from agents.env_factory import _EnvFactory

    subprocess = cfg.vec == "subproc" or (
        cfg.vec == "auto" and cfg.envs > 1 and (os.cpu_count() or 1) > 1
    )
    venv = make_train_env(obs, cfg.envs, cfg.seed, subprocess)
    eval_env = None
    if cfg.eval_every:
        from dataclasses import replace

        eval_obs = replace(obs, scene_seeds=cfg.eval_scene_seeds)
        parse_seeds(cfg.eval_scene_seeds)
        if obs.predicted or obs.stereo:  # the images the depth is made from are dropped
            eval_env = make_train_env(eval_obs, 1, cfg.seed + 10_000, subprocess=False)
        else:
            eval_env = DummyVecEnv([_EnvFactory(eval_obs, cfg.seed + 10_000)])
        eval_env = VecTransposeImage(eval_env)  # as PPO wraps the training environments
    return venv, eval_env, subprocess


def _callbacks(
    obs: ObsConfig, cfg: AgentConfig, out: Path, saver: SaveLast, eval_env
) -> list[BaseCallback]:
    """What runs beside PPO's loop: ``saver`` (``last.zip``), the hyper-parameters for
    TensorBoard, the progress bar, and SB3's ``EvalCallback`` where there is ``eval_env``."""
    from stable_baselines3.common.callbacks import EvalCallback

    callbacks: list[BaseCallback] = [saver, HParams(_flat_hparams(obs, cfg))]
    if cfg.progress:
        callbacks.append(ProgressBar(cfg.steps))
    if eval_env is not None:
        callbacks.append(
            EvalCallback(
                eval_env,
                n_eval_episodes=cfg.eval_episodes,
                eval_freq=max(1, cfg.eval_every // cfg.envs),
                best_model_save_path=str(out),
                log_path=str(out / "eval"),
                deterministic=True,
                verbose=0,
            )
        )
    return callbacks


def _summary(out: Path, model, start_steps: int, seconds: float, subprocess: bool) -> dict:
    """What ``summary.json`` holds: the steps, wall time and speed of this session, and the
    last evaluation (``eval/evaluations.npz``) where there is one."""
    summary = {
        "run": str(out),
        "steps": int(model.num_timesteps),
        "seconds": seconds,
        "steps_per_s": (model.num_timesteps - start_steps) / max(seconds, 1e-9),
        "subprocess": subprocess,
    }
    evals = out / "eval" / "evaluations.npz"
    if evals.exists():
        with np.load(evals) as ev:
            summary["last_eval"] = {
                "step": int(ev["timesteps"][-1]),
                "mean_reward": float(ev["results"][-1].mean()),
                "success_rate": float(ev["successes"][-1].mean()) if "successes" in ev else None,
            }
    return summary


def _train_agent(obs: ObsConfig, cfg: AgentConfig, out: Path, resume: bool) -> dict:
    from agents.agent_io import load_into, new_model
    from simdepth.io import StopSignals, atomic_write_json

    venv, eval_env, subprocess = _environments(obs, cfg)

    # -- the model, or the one to resume
    last = out / "last.zip"
    model = new_model(cfg, venv, tensorboard_log=str(out / "tb"))
    if resume and last.exists():  # its tensors and progress; nothing in it is unpickled
        load_into(model, last, with_optimizer=True)
        print(f"resumed {last} at step {model.num_timesteps}", file=sys.stderr)

    stop = StopSignals()
    saver = SaveLast(last, cfg.checkpoint_every, stop)
    callbacks = _callbacks(obs, cfg, out, saver, eval_env)

    # -- the loop
    start_steps = model.num_timesteps
    t0 = time.perf_counter()
    remaining = max(0, cfg.steps - start_steps)
    try:
        with stop:  # SIGINT / SIGTERM: the step ends, last.zip is saved (finally, below)
            if remaining:
                model.learn(
                    total_timesteps=remaining,
                    callback=callbacks,
                    reset_num_timesteps=not (resume and start_steps > 0),
                    tb_log_name="ppo",
                )
    finally:
        seconds = time.perf_counter() - t0
        if model.num_timesteps > start_steps:
            saver.save()
        venv.close()
        if eval_env is not None:
            eval_env.close()
    if stop.signum is not None:
        raise Interrupted(
            f"stopped by {signal.Signals(stop.signum).name} at step {model.num_timesteps}: "
            f"saved {last}; run the same command with --resume to continue",
            stop.signum,
        )
    model.save(out / "model.zip")
    summary = _summary(out, model, start_steps, seconds, subprocess)
    atomic_write_json(out / "summary.json", summary)
    return summary


@dataclass
class AgentResume:
    """Whether ``simdepth train-agent`` starts a run or continues one."""

    resume: bool = False
    """continue the run in --out from last.zip"""


def add_arguments(p: argparse.ArgumentParser) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, ObsConfig)
    add_dataclass_arguments(p, AgentConfig)
    add_dataclass_arguments(p, AgentResume)


def run(args: argparse.Namespace) -> int:
    from simdepth.options import dataclass_from_args

    obs = dataclass_from_args(ObsConfig, args)
    cfg = dataclass_from_args(AgentConfig, args)
    if cfg.steps < 1 or cfg.envs < 1 or cfg.n_steps < 2 or cfg.batch_size < 2:
        raise UserError("--steps and --envs must be >= 1, --n-steps and --batch-size >= 2")
    if cfg.vec not in ("auto", "dummy", "subproc"):
        raise UserError(f"--vec must be auto, dummy or subproc, got {cfg.vec!r}")
    if args.resume and not cfg.out:
        raise UserError("--resume needs the --out of the run to continue")
    summary = train_agent(obs, cfg, resume=args.resume)
    print(json.dumps(summary))
    return 0
