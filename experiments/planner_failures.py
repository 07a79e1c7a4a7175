"""Why the mapping planner fails on a depth that is not exact: phantom obstacles or missed ones.

The planner drives the fixed episodes on the delivered depth (predicted, stereo, noisy) with
the error allowance of depth that is not exact, while a second planner, its *shadow*, is
handed the exact depth of the same frames and the same actions, so that both map the same
views from the same poses. Every step compares

- the pixels: each pixel's class (floor, obstacle, above the obstacle band, no reading) from
  the delivered depth against the class from the exact depth, per band of exact distance:
  a *phantom* pixel is exact floor read as an obstacle, a *missed* one an exact obstacle read
  as floor or beyond the band;
- the maps: obstacle cells of the driving map that the shadow saw as floor (phantom cells),
  and obstacle cells of the shadow within reach that the driving map holds as free (missed
  cells);

and at the end of an episode, how it ended (goal, collision, time) and whether the shadow's
map had a path to the goal where the driving map had none (walled in by phantoms).

::

    python -m experiments.planner_failures --env-id SimDepth/PointNav-Indoor-v0 \\
        --obs pred-depth --depth-checkpoint indoor --episodes 20 --seed 3000 \\
        --scene-seeds 120-127 --out runs/failures_indoor

Writes ``OUT/planner_failures.json`` and ``.md``; with ``--last-frames N`` also
``OUT/end_SEED.png`` for each episode that does not reach its goal: its last N frames, a row
each, with the camera image, the exact depth and the depth as the driving map read it (after
its filters), to look at what the robot drove into or stopped at.
"""

from __future__ import annotations

import argparse
import json
import math
from collections import deque
from dataclasses import replace
from pathlib import Path

import numpy as np

from agents.planner import NOT_EXACT, MappingPlanner, PlannerConfig
from simdepth.io import atomic_write_png, atomic_write_text, markdown_table

BANDS = (0.0, 0.5, 1.0, 2.0, 3.0, math.inf)
"""Bands of exact distance (planar depth, m) of the pixel tables."""

CLASSES = ("floor", "obstacle", "high", "none")
"""A pixel's class: floor, in the obstacle band of heights, above it (or below the floor where
``below_floor`` makes that no evidence), no reading (dropped, or at the far end of the range)."""


def pixel_classes(planner: MappingPlanner, depth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each pixel's index into :data:`CLASSES` as ``planner``'s map reads ``depth_m`` (H, W,
    metres; 0 = no reading) with its error allowance (:meth:`MappingPlanner.point_classes`),
    and the flat map cell each obstacle pixel within its mapped range lands in (-1 for the
    others)."""
    s = planner._sensor
    z = depth_m.reshape(-1)
    out = np.full(z.size, 3, np.int8)
    cell = np.full(z.size, -1, np.int64)
    keep = (z > 0) & (z < 0.999 * s.max_depth)  # the pixels points_and_tolerance keeps
    pts, tol = s.points_and_tolerance(depth_m, planner.config.depth_error)
    on_floor, band = planner.point_classes(pts, tol)
    out[keep] = np.where(on_floor, 0, np.where(band, 1, 2))
    mapped = band & (np.hypot(pts[:, 0], pts[:, 1]) <= planner.config.mapped_range)
    cell[keep] = np.where(mapped, planner.flat_cells(pts[:, :2]), -1)
    return out.reshape(depth_m.shape), cell


RATIO_EDGES = np.exp(np.linspace(-0.5, 0.5, 41))
"""Bins of the delivered / exact depth ratio of obstacle pixels (log-spaced, ±0.5 in log)."""


def _ratio_bin(ratio: np.ndarray) -> np.ndarray:
    return np.searchsorted(RATIO_EDGES, ratio)


def _band_index(truth: np.ndarray) -> np.ndarray:
    return np.clip(np.searchsorted(BANDS, truth, side="right") - 1, 0, len(BANDS) - 2)


def _path_exists(planner: MappingPlanner) -> bool:
    """Whether A* finds a path from the robot to the goal on ``planner``'s grown map."""
    from agents.astar import astar

    start, goal = planner._cell(planner._pos), planner._cell(planner._goal_w)
    return any(astar(planner.blocked(k), start, goal) is not None for k in planner.inflations())


def run(args: argparse.Namespace) -> dict:
    from tqdm import tqdm

    from agents.depth_source import load_depth_source
    from agents.env_factory import make_eval_env
    from agents.observations import ObsConfig, max_depth_of
    from envs.depth_encoding import encode_depth

    cfg = ObsConfig(
        env_id=args.env_id, obs=args.obs, depth_checkpoint=args.depth_checkpoint,
        scene_seeds=args.scene_seeds, max_episode_steps=args.max_episode_steps,
        terminate_on_collision=True, **json.loads(args.obs_extra),
    )  # fmt: skip
    source = load_depth_source(cfg) if cfg.predicted else None
    env = make_eval_env(cfg, source=source)
    max_depth = max_depth_of(cfg)
    driving_cfg = replace(PlannerConfig(), **{**NOT_EXACT, **json.loads(args.planner)})
    nb = len(BANDS) - 1
    confusion = np.zeros((nb, len(CLASSES), len(CLASSES)), np.int64)  # band, exact, delivered
    sources = np.zeros((nb, len(CLASSES)), np.int64)  # band, exact class of phantom pixels
    ratio_hist = np.zeros((nb, len(RATIO_EDGES) + 1), np.int64)  # obstacle pixels' range ratio
    rows = []
    out = Path(args.out)
    for i in tqdm(range(args.episodes), desc="episodes", disable=not args.progress):
        obs, info = env.reset(seed=args.seed + i)
        drive, shadow = MappingPlanner(driving_cfg), MappingPlanner(PlannerConfig())
        drive.reset(env)
        shadow.reset(env)
        centres = None  # the map's cell centres, once the first frame has made the map
        steps, done, action = 0, False, None
        phantom_cells, missed_cells, walled, held, no_path = [], [], 0, 0, 0
        last: deque = deque(maxlen=args.last_frames)  # (rgb, exact, as mapped) per step
        while not done:
            truth = info["depth_true"]
            exact_obs = dict(obs, depth=encode_depth(truth, "uint8", max_depth))
            new_action = drive(obs)
            shadow.observe(exact_obs, last_action=action)
            action = new_action
            # Each pixel as each map read it (the driving one after its filter and rescale).
            ce, _ = pixel_classes(shadow, shadow.mapped_depth)
            cd, cells = pixel_classes(drive, drive.mapped_depth)
            band = _band_index(np.where(truth > 0, truth, max_depth))
            np.add.at(confusion, (band.ravel(), ce.ravel(), cd.ravel()), 1)
            # The driving frame's obstacle pixels that land on floor the shadow has seen,
            # by what the exact depth says they are and by its band.
            hit = cells.ravel() >= 0
            on_floor = np.zeros(hit.shape, bool)
            on_floor[hit] = shadow._hits.ravel()[cells.ravel()[hit]] < 0
            np.add.at(sources, (band.ravel()[on_floor], ce.ravel()[on_floor]), 1)
            obstacle = (ce == 1) & (cd == 1) & (truth > 0)
            np.add.at(
                ratio_hist,
                (band[obstacle], _ratio_bin(drive.mapped_depth[obstacle] / truth[obstacle])),
                1,
            )
            centres = _cell_centres(shadow) if centres is None else centres
            near = np.hypot(centres[0] - shadow._pos[0], centres[1] - shadow._pos[1]) <= args.reach
            phantom = drive._occupied & ~shadow._occupied & (shadow._hits < 0)
            missed = shadow._occupied & ~drive._occupied & near
            phantom_cells.append(int(phantom.sum()))
            missed_cells.append(int(missed.sum()))
            if steps % args.path_every == 0 and not _path_exists(drive) and _path_exists(shadow):
                walled += 1
            held += drive._held > 0
            no_path += drive._no_path
            if args.last_frames:
                last.append((obs.get("rgb"), truth, drive.mapped_depth))
            obs, _, terminated, truncated, info = env.step(action)
            steps += 1
            done = terminated or truncated
        end = (
            "goal"
            if info["is_success"]
            else ("collision" if info.get("collision_ended") else "time")
        )
        # The robot's clearance in each map (m, up to 1) from the pose of the last frame, before
        # the last step was driven.
        clearance = (drive._clearance(drive._pos), shadow._clearance(shadow._pos))
        if last and end != "goal":
            out.mkdir(parents=True, exist_ok=True)
            write_frames(out / f"end_{args.seed + i}.png", last, args.frame_range)
        rows.append({
            "episode": i, "seed": args.seed + i, "scene_seed": int(info["scene_seed"]),
            "end": end, "steps": steps,
            "map_clearance_last": round(clearance[0], 3),
            "exact_clearance_last": round(clearance[1], 3),
            "phantom_cells_mean": float(np.mean(phantom_cells)),
            "phantom_cells_max": int(np.max(phantom_cells)),
            "missed_cells_near_mean": float(np.mean(missed_cells)),
            "walled_in_checks": walled, "held_steps": int(held), "no_path_steps": int(no_path),
            "path_length": float(info["path_length"]),
            "checks": math.ceil(steps / args.path_every),
        })  # fmt: skip
    env.close()
    return {"config": vars(args), "bands": list(BANDS[:-1]), "classes": list(CLASSES),
            "confusion": confusion.tolist(), "phantom_sources": sources.tolist(),
            "ratio_edges": RATIO_EDGES.tolist(), "obstacle_ratio_hist": ratio_hist.tolist(),
            "episodes": rows}  # fmt: skip


def write_frames(path: Path, frames, depth_range: float) -> None:
    """One row per frame of ``frames`` ((rgb or None, exact depth, depth as the driving map
    read it), oldest first): the camera image, the exact depth and the mapped depth, both
    coloured from near (blue) to ``depth_range`` m and beyond (red); no reading black."""
    import cv2

    def colour(depth: np.ndarray) -> np.ndarray:
        level = (np.clip(depth / depth_range, 0.0, 1.0) * 255).astype(np.uint8)
        image = cv2.applyColorMap(level, cv2.COLORMAP_TURBO)[..., ::-1]  # BGR to RGB
        image[depth <= 0] = 0
        return image

    rows = [
        np.concatenate([*([] if rgb is None else [rgb]), colour(exact), colour(mapped)], 1)
        for rgb, exact, mapped in frames
    ]
    atomic_write_png(path, np.ascontiguousarray(np.concatenate(rows, 0)))


def _cell_centres(planner: MappingPlanner) -> tuple[np.ndarray, np.ndarray]:
    """The map's cell centres ``(x, y)``, m, each (n, n), once ``planner`` has a map."""
    n = planner._hits.shape[0]
    r = planner.config.map_resolution
    jj, ii = np.meshgrid(np.arange(n), np.arange(n))
    return planner._x0 + (jj + 0.5) * r, planner._y0 + (ii + 0.5) * r


def _quantiles(hist: np.ndarray, centres: np.ndarray, qs) -> list[float]:
    if hist.sum() == 0:
        return [math.nan] * len(qs)
    cdf = np.cumsum(hist) / hist.sum()
    return [float(centres[np.searchsorted(cdf, q)]) for q in qs]


def report(result: dict) -> str:
    conf = np.array(result["confusion"], np.float64)
    lines = ["# Planner failures", "", f"- config: `{json.dumps(result['config'])}`", ""]
    header = ["exact band [m]", "pixels", "floor→obstacle (phantom)", "obstacle→floor (missed)",
              "obstacle→none", "obstacle kept", "floor kept"]  # fmt: skip
    rows = []
    edges = [*result["bands"], math.inf]
    for b in range(conf.shape[0]):
        c = conf[b]
        floor, obst = c[0].sum(), c[1].sum()
        rows.append([
            f"{edges[b]:g}–{edges[b + 1]:g}", f"{int(c.sum())}",
            f"{c[0, 1] / max(floor, 1):.3f}", f"{c[1, 0] / max(obst, 1):.3f}",
            f"{c[1, 3] / max(obst, 1):.3f}", f"{c[1, 1] / max(obst, 1):.3f}",
            f"{c[0, 0] / max(floor, 1):.3f}",
        ])  # fmt: skip
    lines += markdown_table(header, rows)
    src = np.array(result["phantom_sources"], np.float64)
    hist = np.array(result["obstacle_ratio_hist"], np.float64)
    centres = np.concatenate(
        [
            [0.5],
            np.sqrt(np.array(result["ratio_edges"])[:-1] * np.array(result["ratio_edges"])[1:]),
            [1.7],
        ]
    )
    lines += [
        "",
        "Obstacle pixels of the driving frame that land on floor the exact map has "
        "seen (what makes phantom cells), by the exact depth's class, and the range "
        "ratio (delivered / exact) of pixels both read as obstacle:",
        "",
    ]
    header = ["exact band [m]", "phantom pixels", "exact floor", "exact obstacle",
              "exact high", "ratio p10", "median", "p90"]  # fmt: skip
    rows = []
    for b in range(src.shape[0]):
        q = _quantiles(hist[b], centres, (0.1, 0.5, 0.9))
        rows.append([f"{edges[b]:g}–{edges[b + 1]:g}", f"{int(src[b].sum())}",
                     *(f"{src[b, k] / max(src[b].sum(), 1):.2f}" for k in range(3)),
                     *(f"{v:.2f}" for v in q)])  # fmt: skip
    lines += markdown_table(header, rows)
    eps = result["episodes"]
    lines += ["", "| end | episodes | phantom cells (mean) | missed near cells (mean) | "
              "walled-in checks share | steps held by the step check | steps without a path | path [m] |",
              "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for end in ("goal", "collision", "time"):
        sel = [e for e in eps if e["end"] == end]
        if not sel:
            continue
        walled = sum(e["walled_in_checks"] for e in sel) / max(sum(e["checks"] for e in sel), 1)
        lines.append(
            f"| {end} | {len(sel)} | {np.mean([e['phantom_cells_mean'] for e in sel]):.1f} | "
            f"{np.mean([e['missed_cells_near_mean'] for e in sel]):.1f} | {walled:.2f} | "
            f"{np.mean([e['held_steps'] for e in sel]):.0f} | "
            f"{np.mean([e['no_path_steps'] for e in sel]):.0f} | "
            f"{np.mean([e['path_length'] for e in sel]):.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--env-id", default="SimDepth/PointNav-Indoor-v0")
    p.add_argument("--obs", default="pred-depth")
    p.add_argument("--depth-checkpoint", default="indoor")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seed", type=int, default=3000)
    p.add_argument("--scene-seeds", default="120-127")
    p.add_argument("--max-episode-steps", type=int, default=300)
    p.add_argument("--reach", type=float, default=1.5, help="missed cells within this, m")
    p.add_argument("--path-every", type=int, default=10, help="steps between path checks")
    p.add_argument("--planner", default="{}", help="JSON of PlannerConfig fields")
    p.add_argument("--obs-extra", default="{}", help="JSON of ObsConfig fields")
    p.add_argument(
        "--last-frames",
        type=int,
        default=0,
        help="write OUT/end_SEED.png, the last N frames of each episode that does "
        "not reach its goal (camera, exact depth, mapped depth)",
    )
    p.add_argument(
        "--frame-range",
        type=float,
        default=5.0,
        help="the depth at the far end of those pictures' colours, m",
    )
    p.add_argument("--out", default="runs/planner_failures")
    p.add_argument("--no-progress", dest="progress", action="store_false")
    args = p.parse_args(argv)
    if args.last_frames < 0 or args.frame_range <= 0:
        p.error("--last-frames must be >= 0 and --frame-range > 0")
    result = run(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "planner_failures.json", json.dumps(result, indent=1) + "\n")
    text = report(result)
    atomic_write_text(out / "planner_failures.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
