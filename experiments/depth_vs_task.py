"""Task success against depth quality: a depth model's error read as a robot's success rate.

The mapping planner (``simdepth baseline --policy planner``; ``--policies planner gap`` adds
the gap follower) drives the same fixed evaluation episodes, collisions ending them, on

- the exact depth;
- the exact depth degraded step by step, one kind of error at a time: distance-proportional
  noise, dropped pixels, a global scale error and blur across object edges (the depth
  network's typical error), and with every pixel dropped (no depth at all);
- each predicted-depth model at hand: ``--models`` (checkpoint files or shipped names; a
  relative-scale one needs ``--calibrate DATA``) and every shipped model of the world.

For every condition it records success, collision-free success and SPL, and the error of the
depth the policy was handed against the exact depth of the same frames (AbsRel over the
pixels with a reading, and the fraction of pixels with one), then plots success and SPL
against AbsRel. On this project's CPU (docs/results.md)::

    python -m experiments.depth_vs_task --episodes 50 --models runs/street_bde/best.pth

``--quick`` is a tiny budget that shows every stage working. A killed run continues where it
stopped: each finished condition is kept in ``OUT/conditions/`` and reused by a later run of
the same episodes (the same ``--episodes``, ``--seed``, scenes, camera and time limit). Writes
``OUT/depth_vs_task.md``, ``.json`` and ``.png``.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from agents.planner import PlannerConfig
from experiments.common import EvalEpisodes, write_result
from simdepth.io import markdown_table
from simdepth.options import parse_dataclasses

_PLANNER = PlannerConfig()
"""The planner's defaults, the command's too."""

# Every degradation starts from the exact depth: the sensor-noise defaults of noisy-depth off.
CLEAN = dict(noise_std=0.0, noise_std_per_m=0.0, noise_missing=0.0, noise_edge_dropout=0.0)


@dataclass(frozen=True)
class Condition:
    """One depth the policy is handed: a name, its family (a plot series) and the
    ``ObsConfig`` fields that make it."""

    name: str
    family: str
    obs: dict = field(default_factory=dict)

    @property
    def slug(self) -> str:
        return re.sub(r"[^a-z0-9]+", "_", self.name.lower()).strip("_")


def _degraded(name: str, family: str, **noise: float) -> Condition:
    return Condition(name, family, {"obs": "noisy-depth", **CLEAN, **noise})


DEGRADATIONS = [
    Condition("exact", "exact", {"obs": "true-depth"}),
    *(_degraded(f"noise {p:g}%/m", "noise", noise_std_per_m=p / 100) for p in (5, 12.5, 15, 30)),
    *(_degraded(f"dropped {p}%", "dropped pixels", noise_missing=p / 100) for p in (50, 90)),
    *(_degraded(f"scale x{s:g}", "scale error", noise_scale=s) for s in (0.8, 0.9, 1.1, 1.25)),
    *(_degraded(f"blur {b:g} px", "edge blur", noise_blur=b) for b in (2.0, 6.0)),
    _degraded("no depth", "no depth", noise_missing=1.0),
]
QUICK_NAMES = ("exact", "noise 30%/m", "blur 6 px", "no depth")


def world_of(env_id: str) -> str:
    return "street" if "Street" in env_id else "indoor"


def model_conditions(models: list[str], env_id: str, calibrate: str) -> list[Condition]:
    """A predicted-depth condition per model given and per shipped model of the world."""
    from depth.pretrained import known_models

    world = world_of(env_id)
    names = list(models)
    names += [n for n in known_models() if world in n and n not in names]
    out = []
    for m in names:
        obs = {"obs": "pred-depth", "depth_checkpoint": m}
        if calibrate:
            obs["calibrate"] = calibrate
        shown = f"{Path(m).parent.name}/{Path(m).name}" if Path(m).suffix else m
        out.append(Condition(f"model {shown}", "predicted", obs))
    return out


def stereo_conditions(env_id: str, models: list[str]) -> list[Condition]:
    """Classical stereo (SGBM on the robot's pair), and stereo filled in by each predicted-depth
    model where it has no match (``fused-depth``)."""
    from depth.pretrained import known_models

    world = world_of(env_id)
    names = list(models) + [n for n in known_models() if n == world]
    fused = [Condition(f"fused {n}", "stereo", {"obs": "fused-depth", "depth_checkpoint": n})
             for n in names]  # fmt: skip
    return [Condition("stereo (SGBM)", "stereo", {"obs": "stereo-depth"}), *fused]


def run_condition(cond: Condition, policy: str, args, folder: Path) -> dict:
    """The summary of ``policy`` on ``cond``, from ``folder`` when already run."""
    from agents.baseline import EvalConfig, GapFollowerConfig, evaluate_baseline
    from agents.depth_source import load_depth_source
    from agents.observations import ObsConfig
    from simdepth.errors import UserError
    from simdepth.io import atomic_write_json

    done = folder / f"{policy}__{cond.slug}.json"
    settings = {k: getattr(args, k) for k in SETTINGS} | {"obs": cond.obs}
    if done.is_file():  # kept from an earlier run, if that ran these very episodes
        row = json.loads(done.read_text(encoding="utf-8"))
        # Rows from before a knob existed ran with its value of then (the map before the
        # floor's scale and the error-dependent range).
        then = {**planner_defaults(), "floor_scale": False, "obstacle_range": 0.0}
        kept = {**then, **row.get("settings", {})}
        if kept == settings:
            return row
    obs = ObsConfig(env_id=args.env_id, height=args.height, width=args.width,
                    max_episode_steps=args.max_episode_steps, texture_size=args.texture_size,
                    start_clearance=args.start_clearance, terminate_on_collision=True,
                    collision_resolution=args.collision_resolution,
                    **cond.obs)  # fmt: skip
    source = None
    if obs.predicted:
        try:
            source = load_depth_source(obs)
        except UserError as err:
            raise SystemExit(f"{cond.name}: {err}") from None
    ev = EvalConfig(episodes=args.episodes, seed=args.seed, eval_scene_seeds=args.scene_seeds,
                    video_episodes=0, progress=args.progress)  # fmt: skip
    planner = PlannerConfig(**{k: getattr(args, k) for k in PLANNER_KNOBS})
    result = evaluate_baseline(obs, ev, GapFollowerConfig(), source=source, policy=policy,
                               planner=planner)  # fmt: skip
    row = {"condition": cond.name, "family": cond.family, "policy": policy,
           **{k: result["summary"][k] for k in SUMMARY}, "settings": settings}  # fmt: skip
    folder.mkdir(parents=True, exist_ok=True)
    atomic_write_json(done, row)
    return row


PLANNER_KNOBS = ("depth_filter", "depth_error", "floor_scale", "obstacle_range")
"""The planner's settings the command takes (rows from before they existed had defaults)."""


def planner_defaults() -> dict:
    return {k: getattr(_PLANNER, k) for k in PLANNER_KNOBS}


SETTINGS = ("env_id", "episodes", "seed", "scene_seeds", "height", "width",
            "max_episode_steps", "texture_size", "start_clearance", "collision_resolution",
            *PLANNER_KNOBS)  # fmt: skip
"""What makes a condition's episodes and the planner: a kept result is reused only where
these agree."""
SUMMARY = ("episodes", "success_rate", "collision_free_success", "spl", "collisions",
           "depth_abs_rel", "depth_coverage", "steps_per_s")  # fmt: skip


def _fmt(v: float, digits: int = 2) -> str:
    return "–" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def table(rows: list[dict]) -> str:
    head = ["policy", "depth handed to it", "AbsRel", "pixels with a reading", "success",
            "collision-free success", "SPL", "collisions / ep."]  # fmt: skip
    cells = [[r["policy"], r["condition"], _fmt(r["depth_abs_rel"], 3),
              _fmt(r["depth_coverage"]), _fmt(r["success_rate"]),
              _fmt(r["collision_free_success"]), _fmt(r["spl"], 3), _fmt(r["collisions"])]
             for r in rows]  # fmt: skip
    return "\n".join(markdown_table(head, cells))


X_LABEL = "AbsRel of the depth handed to the policy"


def figure(rows: list[dict], title: str):
    """Success (left) and SPL (right) against the handed depth's AbsRel, a series per family."""
    import numpy as np

    from depth.figures import scatter_plot

    families = list(dict.fromkeys(r["family"] for r in rows if r["family"] != "no depth"))
    finite = [r["depth_abs_rel"] for r in rows if math.isfinite(r["depth_abs_rel"])]
    x_max = max(0.05, 1.1 * max(finite, default=0.05))
    panels = []
    for key, label in (("success_rate", "success rate"), ("spl", "SPL")):
        series = []
        for fam in families:
            points = [(r["depth_abs_rel"], r[key], f"{r['condition']} ({r['policy']})")
                      for r in rows if r["family"] == fam]  # fmt: skip
            series.append((fam, points))
        blind = [f"{r['policy']} {r[key]:.2f}" for r in rows if r["family"] == "no depth"]
        sub = f"; no depth: {', '.join(blind)}" if blind else ""
        panels.append(scatter_plot(series, x_max=x_max, y_max=1.0, x_label=X_LABEL,
                                   y_label=label, title=f"{title}: {label}{sub}"))  # fmt: skip
    return np.concatenate(panels, axis=1)


@dataclass
class DepthVsTaskOptions(EvalEpisodes):
    """The policies, the depth conditions, the episodes' camera and time limit, and the
    planner's settings."""

    policies: list[str] = field(default_factory=lambda: ["planner"], metadata={"nargs": "+"})
    """planner and/or gap"""
    models: list[str] = field(default_factory=list, metadata={"nargs": "*"})
    """depth checkpoints or shipped names"""
    conditions: list[str] | None = field(default=None, metadata={"nargs": "+"})
    """only these degradations"""
    stereo: bool = field(default=False, metadata={"action": "store_true"})
    """also classical stereo depth and stereo filled in by the models"""
    with_models: bool = field(
        default=True, metadata={"flag": "--no-models", "action": "store_false"}
    )
    """leave out the predicted-depth models (the shipped ones included)"""
    calibrate: str = ""
    """data set calibrating relative-scale models"""
    height: int = 96
    """camera height, pixels"""
    width: int = 320
    """camera width, pixels"""
    max_episode_steps: int = 500
    """time limit, steps"""
    texture_size: int = 128
    """scene texture side, pixels"""
    start_clearance: float = 0.0
    """starts this far from obstacles, m"""
    collision_resolution: float = 0.02
    """clearance-field cell collisions are tested on, m (0: the 0.1 m grid)"""
    depth_filter: int = _PLANNER.depth_filter
    """planner: median filter of the depth, pixels (0: none)"""
    depth_error: float = _PLANNER.depth_error
    """planner: relative depth error its floor test allows for"""
    floor_scale: bool = _PLANNER.floor_scale
    """planner: rescale the depth to the floor it sees"""
    obstacle_range: float | None = _PLANNER.obstacle_range
    """planner: map obstacles this far, m (0: no limit; default: range_error / depth_error)"""
    out: Path = Path("runs/depth_vs_task")
    """output folder"""
    quick: bool = field(default=False, metadata={"action": "store_true"})
    """tiny budget: every stage, no meaning"""
    progress: bool = True
    """progress bars"""
    figure_from: list[Path] | None = field(default=None, metadata={"nargs": "+", "metavar": "JSON"})
    """run nothing: redraw kept result files into OUT/depth_vs_task.png"""


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    (args,) = parse_dataclasses(p, DepthVsTaskOptions, argv=argv)
    if args.figure_from:
        figure_from_results(args.figure_from, args.out / "depth_vs_task.png")
        return 0
    from agents.baseline import POLICIES

    unknown = [x for x in args.policies if x not in POLICIES]
    if unknown:
        p.error(f"unknown policy {unknown}; the known ones: {', '.join(POLICIES)}")
    if args.episodes < 1:
        p.error("--episodes must be >= 1")
    conditions = DEGRADATIONS
    if args.conditions:
        conditions = [c for c in DEGRADATIONS if c.name in args.conditions]
        if len(conditions) != len(set(args.conditions)):
            known = ", ".join(repr(c.name) for c in DEGRADATIONS)
            p.error(f"unknown condition in {args.conditions}; the known ones: {known}")
    if args.quick:
        conditions = [c for c in conditions if c.name in QUICK_NAMES]
        args = replace(args, episodes=min(args.episodes, 2), max_episode_steps=30,
                            height=48, width=160, texture_size=16)  # fmt: skip
    if args.with_models:
        conditions = conditions + model_conditions(args.models, args.env_id, args.calibrate)
    if args.stereo:
        conditions = conditions + stereo_conditions(args.env_id, args.models)

    import torch

    torch.set_num_threads(1)  # rendering and torch threads fight otherwise
    folder = args.out / "conditions"
    rows = []
    for policy in args.policies:
        for cond in conditions:
            print(f"[{policy}] {cond.name}", file=sys.stderr, flush=True)
            rows.append(run_condition(cond, policy, args, folder))
    title = f"{world_of(args.env_id)}, {args.episodes} episodes"
    text = (
        f"Depth against task success: {args.env_id}, {args.episodes} fixed episodes (seed "
        f"{args.seed}, scenes {args.scene_seeds}), collisions end an episode, camera "
        f"{args.width}x{args.height}; planner depth filter {args.depth_filter} px, depth "
        f"error allowed {args.depth_error:g}, floor scale {'on' if args.floor_scale else 'off'}, "
        f"obstacle range {args.obstacle_range if args.obstacle_range is not None else 'auto'}.\n\n{table(rows)}\n\n![depth vs task](depth_vs_task.png)\n"
    )
    from depth.figures import write_png

    write_png(args.out / "depth_vs_task.png", figure(rows, title))
    write_result(args.out, "depth_vs_task", text, {"args": vars_json(args), "rows": rows})
    return 0


def family_of(condition: str) -> str:
    """The series a kept result row's condition belongs to (rows written before the family
    was recorded)."""
    for prefix, family in (("exact", "exact"), ("noise", "noise"), ("scale", "scale"),
                           ("model", "models"), ("stereo", "stereo"), ("fused", "stereo"),
                           ("no depth", "no depth")):  # fmt: skip
        if condition.startswith(prefix):
            return family
    return condition


def figure_from_results(paths: list[Path], out: Path) -> None:
    """Redraw the figure of each kept result file (``experiments/results/nav_map_*.json``,
    ``nav_fused.json``'s rows of the same world) beside one another into ``out``."""
    import numpy as np

    from depth.figures import write_png

    panels = []
    fused = Path(paths[0]).parent / "nav_fused.json"
    for path in paths:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        world = "street" if "street" in Path(path).name else "indoor"
        rows = [r for r in data["rows"] if r["policy"] == "planner"]
        if fused.is_file():
            rows += [{**r, "policy": "planner"} for r in json.loads(fused.read_text())["rows"]
                     if r["world"] == world]  # fmt: skip
        for r in rows:
            r["family"] = r.get("family") or family_of(r["condition"])
            if r["depth_abs_rel"] is None:
                r["depth_abs_rel"] = float("nan")
        order = ["exact", "noise", "scale", "stereo", "models", "no depth"]  # one colour each
        rows.sort(key=lambda r: order.index(r["family"]) if r["family"] in order else 99)
        panels.append(figure(rows, f"{world}, {rows[0]['episodes']} episodes"))
    write_png(out, np.concatenate(panels, axis=0))


def vars_json(args: DepthVsTaskOptions) -> dict:
    return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(args).items()}


if __name__ == "__main__":
    raise SystemExit(main())
