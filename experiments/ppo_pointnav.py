"""PPO on PointNav with and without depth: learning curves and the fixed-episode evaluation.

For every condition and seed, ``simdepth train-agent`` trains a PPO agent (by default with
``--waypoint``: the policy sees the mapping planner's next waypoint on the map it builds
from the delivered depth, beside the depth image and the goal vector; ``--end-to-end`` drops
it), then ``simdepth eval-agent`` drives the trained agent through the same fixed evaluation
episodes as the baselines (unseen scenes, collisions end an episode). Conditions:

- ``exact``: the simulator's exact depth (``--obs true-depth``);
- ``no depth``: every depth pixel dropped (``--obs noisy-depth --noise-missing 1``): the
  same agent, the same map and planner, with nothing to see;
- ``predicted``: the shipped model of the environment's world (``--obs pred-depth
  --depth-checkpoint indoor`` or ``street``), through the depth engine (OpenVINO where the
  ``fast`` extra is installed); with ``--waypoint`` the planner maps the predicted depth.

Writes ``OUT/ppo_pointnav.md`` / ``.json`` (the evaluation per run, and mean and spread over
the seeds) and ``OUT/ppo_pointnav.png`` (success and SPL of the training episodes against
environment steps, a curve per run). Every command is printed and run as a subprocess; a
finished step is skipped, and a killed training, or one that a larger ``--steps`` extends,
continues (``--resume``) when run again::

    python -m experiments.ppo_pointnav --seeds 0 1 2 --steps 60000 --train-extra \
        --image-pool 4 --log-std-init -1 --shield --batch-size 256 --lr 2.5e-4
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from experiments.common import SIMDEPTH, EvalEpisodes, write_result
from simdepth.io import markdown_table
from simdepth.options import parse_dataclasses

CONDITIONS = {
    "exact": ["--obs", "true-depth"],
    "no depth": ["--obs", "noisy-depth", "--noise-std", "0", "--noise-std-per-m", "0",
                 "--noise-edge-dropout", "0", "--noise-missing", "1"],
    "predicted": ["--obs", "pred-depth"],  # + the world's shipped model (condition_args)
}  # fmt: skip
METRICS = ("success_rate", "collision_free_success", "spl", "collisions")


def slug(name: str) -> str:
    return name.replace(" ", "_")


def run(cmd: list[str]) -> None:
    print("+", " ".join(cmd), file=sys.stderr, flush=True)
    subprocess.run(cmd, check=True)


def condition_args(condition: str, env_id: str) -> list[str]:
    """train-agent's options of ``condition`` in ``env_id`` (``predicted``: the shipped model
    of its world)."""
    extra = []
    if condition == "predicted":
        extra = ["--depth-checkpoint", "street" if "Street" in env_id else "indoor"]
    return [*CONDITIONS[condition], *extra]


def train(folder: Path, condition: str, seed: int, args: PPOPointNavOptions) -> None:
    """Train one agent into ``folder``: skipped when it has finished ``args.steps``, resumed
    from its last.zip otherwise (a finished run trains on to a larger ``--steps``)."""
    done = folder / "summary.json"
    if (folder / "model.zip").is_file() and done.is_file():
        if json.loads(done.read_text(encoding="utf-8"))["steps"] >= args.steps:
            return
    cmd = [*SIMDEPTH, "train-agent", *condition_args(condition, args.env_id), "--env-id", args.env_id,
           "--steps", str(args.steps), "--envs", str(args.envs), "--vec", "dummy",
           "--max-episode-steps", str(args.max_episode_steps), "--terminate-on-collision",
           "--eval-every", str(args.eval_every), "--eval-episodes", "10",
           "--checkpoint-every", "5000", "--seed", str(seed), "--out", str(folder),
           "--waypoint" if args.waypoint else "--no-waypoint", *args.train_extra]  # fmt: skip
    if not args.progress:
        cmd.append("--no-progress")
    if (folder / "last.zip").is_file():
        cmd.append("--resume")
    run(cmd)


def evaluate(
    folder: Path, steps: int, args: PPOPointNavOptions, on_predicted: bool = False
) -> dict:
    """The summary of the agent trained for ``steps`` on the fixed evaluation episodes (kept
    in ``folder/eval{episodes}_step{steps}``); ``on_predicted``: driven zero-shot on the
    predicted depth of the world's shipped model instead of the depth it trained on."""
    out = folder / f"eval{args.episodes}_step{steps}{'_on_predicted' if on_predicted else ''}"
    done = out / "results.json"
    if not done.is_file():
        cmd = [*SIMDEPTH, "eval-agent", "--agent", str(folder), "--episodes", str(args.episodes),
               "--seed", str(args.seed), "--eval-scene-seeds", args.scene_seeds,
               "--video-episodes", "0", "--out", str(out)]  # fmt: skip
        if on_predicted:
            cmd += condition_args("predicted", args.env_id)
        if not args.progress:
            cmd.append("--no-progress")
        run(cmd)
    return json.loads(done.read_text(encoding="utf-8"))["summary"]


def curves(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Training-episode success and SPL (SB3's last 100 episodes) after every rollout, from
    the run's TensorBoard log."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    out: dict[str, dict[int, float]] = {"success_rate": {}, "spl": {}}
    for log in sorted((folder / "tb").glob("*")):
        acc = EventAccumulator(str(log), size_guidance={"scalars": 0})
        acc.Reload()
        for key, tag in (("success_rate", "rollout/success_rate"), ("spl", "rollout/spl")):
            if tag in acc.Tags()["scalars"]:
                out[key].update({e.step: e.value for e in acc.Scalars(tag)})  # resumes: last
    return {k: sorted(v.items()) for k, v in out.items()}


def figure(runs: list[dict], title: str) -> np.ndarray:
    from depth.figures import scatter_plot

    runs = [r for r in runs if "zero-shot" not in r["condition"]]  # their curves are trained ones
    x_max = max([1] + [s for r in runs for s, _ in r["curves"]["success_rate"]])
    panels = []
    for key, label in (("success_rate", "success"), ("spl", "SPL")):
        series = [(f"{r['condition']} seed {r['seed']}",
                   [(s, v, "") for s, v in r["curves"][key]]) for r in runs]  # fmt: skip
        panels.append(scatter_plot(series, x_max=x_max, y_max=1.0, joined=True,
                                   x_label="environment steps", y_label=f"training {label}",
                                   title=f"{title}: {label} of the training episodes"))  # fmt: skip
    return np.concatenate(panels, axis=1)


def _fmt(v: float, digits: int = 2) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def tables(runs: list[dict]) -> str:
    head = ["condition", "seed", "steps", "success", "collision-free success", "SPL",
            "collisions / ep."]  # fmt: skip
    rows = [[r["condition"], str(r["seed"]), str(r["steps"]),
             *(_fmt(r["eval"][k], 3 if k == "spl" else 2) for k in METRICS)]
            for r in runs]  # fmt: skip
    text = "\n".join(markdown_table(head, rows))
    head = ["condition", "seeds", *("mean ± std " + k for k in ("success", "SPL"))]
    agg = [[cond, str(n), *(f"{m:.2f} ± {sd:.2f}" for m, sd in stats)]
           for cond, n, stats in seed_means(runs)]  # fmt: skip
    return text + "\n\n" + "\n".join(markdown_table(head, agg))


def seed_means(runs: list[dict]) -> list[tuple[str, int, list[tuple[float, float]]]]:
    """Per condition, in first-seen order: its number of seeds and the mean and standard
    deviation over them of success and SPL."""
    out = []
    for cond in dict.fromkeys(r["condition"] for r in runs):
        mine = [r["eval"] for r in runs if r["condition"] == cond]
        stats = [(float(np.mean([m[k] for m in mine])), float(np.std([m[k] for m in mine])))
                 for k in ("success_rate", "spl")]  # fmt: skip
        out.append((cond, len(mine), stats))
    return out


@dataclass
class PPOPointNavOptions(EvalEpisodes):
    """The conditions and seeds trained, their budget, and the evaluation episodes."""

    conditions: list[str] = field(
        default_factory=lambda: ["exact", "no depth"],
        metadata={"nargs": "+", "choices": list(CONDITIONS)},
    )
    """exact and no depth by default; predicted: the shipped model of the world"""
    seeds: list[int] = field(default_factory=lambda: [0, 1, 2], metadata={"nargs": "+"})
    """training seeds"""
    steps: int | None = None
    """environment steps per agent (default 100000; 128 with --quick)"""
    envs: int = 4
    """environments per agent (one process)"""
    eval_every: int = 10_000
    """train-agent's evaluations"""
    max_episode_steps: int = 300
    """time limit, steps"""
    waypoint: bool = field(default=True, metadata={"flag": "--end-to-end", "action": "store_false"})
    """no planner waypoint: depth and goal vector only"""
    train_extra: list[str] = field(default_factory=list, metadata={"nargs": argparse.REMAINDER})
    """more train-agent options, last on the line"""
    out: Path = Path("runs/ppo_pointnav")
    """output folder"""
    quick: bool = field(default=False, metadata={"action": "store_true"})
    """tiny budget: every stage, no meaning"""
    progress: bool = True
    """progress bars"""
    zero_shot: bool = field(default=False, metadata={"action": "store_true"})
    """also drive each agent not trained on predicted depth on it"""
    report: bool = field(default=False, metadata={"action": "store_true"})
    """train nothing: the tables and curves of the runs already trained"""
    keep: Path | None = None
    """also write the result file kept in the repository (experiments/results/ppo_*.json:
    per run its condition, seed, steps, minutes and evaluation, with --what, the command and
    the CPU; docs/status.md is generated from it); before --train-extra"""
    keep_figure: Path | None = None
    """with --keep: the curves copied here too (docs/images/...)"""
    what: str = ""
    """with --keep: what the runs are, a sentence for docs/status.md"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(p, PPOPointNavOptions, argv=argv)
    if args.quick:
        args.steps = args.steps or 128
        args.episodes, args.eval_every, args.seeds = 1, 0, args.seeds[:1]
        args.max_episode_steps = 20
        args.train_extra = [*args.train_extra, "--height", "48", "--width", "64",
                            "--texture-size", "16", "--n-steps", "32", "--batch-size", "32",
                            "--n-epochs", "1", "--cnn-dim", "32"]  # fmt: skip
    args.steps = args.steps or 100_000
    runs = []
    for cond in args.conditions:
        for seed in args.seeds:
            folder = args.out / f"{slug(cond)}__seed{seed}"
            if args.report and not (folder / "summary.json").is_file():
                print(f"{folder}: not trained, left out (--report)", file=sys.stderr)
                continue
            if not args.report:
                train(folder, cond, seed, args)
            summary = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
            runs.append({"condition": cond, "seed": seed, "run": str(folder),
                         "steps": summary["steps"], "minutes": summary["seconds"] / 60,
                         "eval": evaluate(folder, summary["steps"], args), "curves": curves(folder)})  # fmt: skip
            if args.zero_shot and cond != "predicted":
                runs.append({**runs[-1], "condition": f"{cond} → predicted (zero-shot)",
                             "eval": evaluate(folder, summary["steps"], args, on_predicted=True)})  # fmt: skip
    if not runs:
        raise SystemExit(f"no trained runs in {args.out}")
    from depth.figures import write_png

    kind = "waypoint" if args.waypoint else "end-to-end"
    title = f"PPO ({kind}), {args.env_id.split('/')[-1]}"
    write_png(args.out / "ppo_pointnav.png", figure(runs, title))
    budget = (
        "the runs as trained (steps in the table, options in each run's config.json)"
        if args.report
        else f"{args.steps} environment steps per agent"
    )
    text = (
        f"{title}: {budget}, evaluated on {args.episodes} "
        f"fixed episodes (seed {args.seed}, scenes {args.scene_seeds}), collisions end an "
        f"episode"
        + (
            ""
            if args.report
            else f"; train-agent options beyond the defaults: "
            f"`{' '.join(args.train_extra) or 'none'}`"
        )
        + f".\n\n{tables(runs)}\n\n![learning curves](ppo_pointnav.png)\n"
    )
    write_result(
        args.out,
        "ppo_pointnav",
        text,
        {"args": {k: str(v) for k, v in asdict(args).items()}, "runs": runs},
    )
    if args.keep is not None:
        keep(args, runs, argv if argv is not None else sys.argv[1:])
    return 0


def keep(args: PPOPointNavOptions, runs: list[dict], argv: list[str]) -> None:
    """The repository's copy of the result (``--keep``): the numbers without the curves and
    run folders, and the command without the options that only report."""
    import shutil

    from depth.hardware import cpu_description
    from simdepth.io import atomic_write_json

    if not args.what:
        raise SystemExit("--keep needs --what: a sentence saying what the runs are")
    words, skip = [], False
    for word in argv:
        if skip:
            skip = False
        elif word in ("--keep", "--keep-figure", "--what"):
            skip = True
        elif word not in ("--report", "--no-progress"):
            words.append(f'"{word}"' if " " in word else word)
    atomic_write_json(args.keep, {
        "what": args.what,
        "command": " ".join(["python -m experiments.ppo_pointnav", *words]),
        "cpu": cpu_description(),
        "runs": [{k: r[k] for k in ("condition", "seed", "steps", "minutes", "eval")} for r in runs],
    })  # fmt: skip
    print(f"kept {args.keep}")
    if args.keep_figure is not None:
        shutil.copy(args.out / "ppo_pointnav.png", args.keep_figure)
        print(f"kept {args.keep_figure}")


if __name__ == "__main__":
    raise SystemExit(main())
