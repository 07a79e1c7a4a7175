"""Fixed-episode evaluation shared by ``simdepth eval-agent`` and ``simdepth baseline``:
success rate, SPL, collisions and path length over the same episodes for any policy, written
as ``results.json`` and ``results.md``, and a video of the first episodes.

Episode ``i`` of a run with seed ``S`` is ``env.reset(seed=S + i)`` on the scenes of
``scene_seeds``: the start, the goal and the scene follow from that seed alone, so every
policy (PPO on any observation kind, the baseline) meets the same episodes.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, Protocol

import cv2
import numpy as np

from agents.depth_source import DepthSource
from agents.env_factory import make_eval_env
from agents.observations import ObsConfig, max_depth_of, mean_or_nan
from simdepth.io import atomic_write_text, markdown_table

VIDEO_FILE = "episodes.mp4"
EVALUATION_SCENES = range(100, 200)
"""Scene seeds kept for evaluation (the fixed episodes' scenes, 100-107 by default, and the
rest of the block for new evaluations): ``simdepth record`` refuses them for training video."""
NEAR_FRACTION = 0.04
"""Near end of the video's depth colour scale as a fraction of ``max_depth`` (0.4 m indoors,
3.2 m on the street; the far end is ``max_depth``)."""


def delivered_depth_error(
    depth_obs: np.ndarray, truth: np.ndarray, encoding: str, max_depth: float
) -> tuple[float, float]:
    """How far the depth a policy was handed is from the exact depth of the same frame:
    ``(abs_rel, coverage)``, AbsRel over the pixels whose exact depth is valid (``MIN_DEPTH``
    to ``max_depth``) and that carry a reading, and the fraction of valid pixels that do (a
    dropped pixel reads 0). NaN and 0 where no pixel is valid."""
    from depth.metrics import MIN_DEPTH, valid_mask
    from envs.depth_encoding import decode_depth

    delivered = decode_depth(depth_obs, encoding, max_depth)
    valid = valid_mask(truth, MIN_DEPTH, max_depth)
    if not valid.any():
        return math.nan, 0.0
    reading = valid & (delivered > 0)
    coverage = float(reading.sum() / valid.sum())
    if not reading.any():
        return math.nan, coverage
    t = truth[reading].astype(np.float64)
    return float(np.mean(np.abs(delivered[reading] - t) / t)), coverage


class EpisodePolicy(Protocol):
    """What the evaluation drives: told of each new episode, then asked for actions."""

    def reset(self, env) -> None: ...

    def __call__(self, obs: dict[str, np.ndarray]) -> np.ndarray: ...


def _label(img: np.ndarray, text: str) -> np.ndarray:
    for colour, thick in (((0, 0, 0), 3), ((255, 255, 255), 1)):
        cv2.putText(img, text, (5, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, thick, cv2.LINE_AA)
    return img


def video_frame(
    obs: dict[str, np.ndarray], info: dict, top_down: np.ndarray, cfg: ObsConfig, caption: str
) -> np.ndarray:
    """One video frame, RGB uint8: a column of RGB | the depth the agent sees | the exact
    depth, beside the top-down map with the path driven (red) and the shortest path (blue)."""
    from depth.colormap import colorize_depth
    from envs.depth_encoding import decode_depth

    far = max_depth_of(cfg)
    near = NEAR_FRACTION * far
    seen = decode_depth(obs["depth"], "uint8", far)
    name = {"pred-depth": "predicted depth", "noisy-depth": "noisy depth"}.get(cfg.obs, "depth")
    if cfg.obs == "rgb":
        name = "depth (not seen by the agent)"
    panels = [
        _label(obs["rgb"].copy(), f"RGB  {caption}"),
        _label(colorize_depth(seen, near, far), name),
        _label(colorize_depth(info["depth_true"], near, far), "true depth"),
    ]
    column = np.concatenate(panels, 0)
    h = column.shape[0]
    # The map goes into an h x h square (letterboxed), so frames of all scenes share one size.
    scale = h / max(top_down.shape[:2])
    mh, mw = (max(2, round(n * scale)) for n in top_down.shape[:2])
    square = np.full((h, h, 3), 255, np.uint8)
    y0, x0 = (h - mh) // 2, (h - mw) // 2
    square[y0 : y0 + mh, x0 : x0 + mw] = cv2.resize(
        top_down, (mw, mh), interpolation=cv2.INTER_AREA
    )
    frame = np.concatenate([column, square], 1)
    # mp4v wants even sides.
    return np.ascontiguousarray(frame[: h - h % 2, : frame.shape[1] - frame.shape[1] % 2])


def write_video(path: Path, frames: list[np.ndarray], fps: float) -> dict[str, Any]:
    """Write ``frames`` (RGB, one size) as an mp4v MP4 and check it reads back."""
    h, w = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (w, h))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV cannot write {path} (no mp4v encoder?)")
    for f in frames:
        writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    writer.release()
    cap = cv2.VideoCapture(str(path))
    ok, first = cap.read()
    count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
    cap.release()
    if not ok or first.shape[:2] != (h, w):
        raise RuntimeError(f"{path} was written but does not read back as a video")
    return {"file": path.name, "frames": count, "size": [w, h], "fps": fps}


def run_episodes(
    cfg: ObsConfig,
    policy: EpisodePolicy,
    episodes: int,
    seed: int,
    scene_seeds: str | None = None,
    out: Path | None = None,
    video_episodes: int = 2,
    progress: bool = True,
    source: DepthSource | None = None,
) -> dict[str, Any]:
    """Drive ``policy`` through the fixed episodes ``seed .. seed + episodes - 1`` of ``cfg``
    (on ``scene_seeds`` instead of ``cfg``'s when given) and measure them.

    Returns ``{"summary": {...}, "episodes": [...]}`` with per-episode ``success``,
    ``collision_free`` (a success without a collision), ``collision_ended`` (a collision ended
    it: ``terminate_on_collision``), ``spl``, ``collisions``, ``path_length`` (m), ``steps``, ``start_distance`` and
    ``final_distance`` (shortest-path, m), and ``depth_abs_rel`` and ``depth_coverage``, the
    delivered depth's error against the exact depth averaged over the episode's frames (see
    :func:`delivered_depth_error`); with ``out`` and ``video_episodes > 0`` also writes
    ``out/episodes.mp4`` of the first episodes."""
    from tqdm import tqdm

    if scene_seeds is not None:
        cfg = replace(cfg, scene_seeds=scene_seeds)
    record = out is not None and video_episodes > 0
    env = make_eval_env(cfg, render=record, source=source)
    depth_space = env.observation_space["depth"]
    encoding = "uint8" if depth_space.dtype == np.uint8 else "float"
    max_depth = max_depth_of(cfg)
    frames: list[np.ndarray] = []
    rows = []
    start = time.perf_counter()
    steps_total = 0
    bar = tqdm(range(episodes), desc=f"episodes {cfg.obs}", unit="ep", disable=not progress)
    try:
        for i in bar:
            obs, info = env.reset(seed=seed + i)
            policy.reset(env)
            row = {"episode": i, "seed": seed + i, "scene_seed": info["scene_seed"]}
            row["start_distance"] = info["distance_to_goal"]
            filming = record and i < video_episodes
            steps, done = 0, False
            errors: list[tuple[float, float]] = []
            while not done:
                errors.append(delivered_depth_error(obs["depth"], info["depth_true"],
                                                    encoding, max_depth))  # fmt: skip
                if filming:
                    cap = f"ep {i} step {steps}"
                    frames.append(video_frame(obs, info, env.render(), cfg, cap))
                obs, _, terminated, truncated, info = env.step(policy(obs))
                steps += 1
                done = terminated or truncated
            if filming:
                frames.append(video_frame(obs, info, env.render(), cfg, f"ep {i} end"))
            steps_total += steps
            row.update(
                success=bool(info["is_success"]),
                collision_free=bool(info["is_success"]) and int(info["collisions"]) == 0,
                collision_ended=bool(info.get("collision_ended", False)),
                spl=float(info["spl"]),
                collisions=int(info["collisions"]),
                path_length=float(info["path_length"]),
                steps=steps,
                final_distance=float(info["distance_to_goal"]),
                depth_abs_rel=mean_or_nan(e[0] for e in errors if math.isfinite(e[0])),
                depth_coverage=mean_or_nan(e[1] for e in errors),
            )
            rows.append(row)
            bar.set_postfix(success=f"{np.mean([r['success'] for r in rows]):.2f}", refresh=False)
    finally:
        env.close()
    seconds = time.perf_counter() - start
    summary = {
        "episodes": len(rows),
        "success_rate": mean_or_nan(r["success"] for r in rows),
        "collision_free_success": mean_or_nan(r["collision_free"] for r in rows),
        "collision_ended": mean_or_nan(r["collision_ended"] for r in rows),
        "spl": mean_or_nan(r["spl"] for r in rows),
        "collisions": mean_or_nan(r["collisions"] for r in rows),
        "path_length": mean_or_nan(r["path_length"] for r in rows),
        "steps": mean_or_nan(r["steps"] for r in rows),
        "depth_abs_rel": mean_or_nan(
            r["depth_abs_rel"] for r in rows if math.isfinite(r["depth_abs_rel"])
        ),
        "depth_coverage": mean_or_nan(r["depth_coverage"] for r in rows),
        "seconds": seconds,
        "steps_per_s": steps_total / max(seconds, 1e-9),
    }
    result: dict[str, Any] = {"summary": summary, "episodes": rows}
    if record and frames:
        out.mkdir(parents=True, exist_ok=True)
        result["video"] = write_video(out / VIDEO_FILE, frames, fps=4.0)
    return result


SUMMARY_HEADER = [
    "episodes", "success rate", "collision-free success", "SPL", "collisions / episode",
    "ended by a collision", "path length [m]", "steps",
]  # fmt: skip
EPISODE_HEADER = [
    "episode", "seed", "scene", "start distance [m]", "success", "SPL", "collisions", "end",
    "path [m]", "steps",
]  # fmt: skip


def results_markdown(title: str, result: dict[str, Any], about: dict[str, Any]) -> str:
    """``results.md``: what ran, the summary, the episodes and the video."""
    s = result["summary"]
    lines = [f"# {title}", ""]
    lines += [f"- {k}: `{v}`" for k, v in about.items()]
    summary = [
        str(s["episodes"]), f"{s['success_rate']:.2f}", f"{s['collision_free_success']:.2f}",
        f"{s['spl']:.3f}", f"{s['collisions']:.1f}", f"{s['collision_ended']:.2f}",
        f"{s['path_length']:.2f}", f"{s['steps']:.0f}",
    ]  # fmt: skip
    episodes = []
    for r in result["episodes"]:
        end = "goal" if r["success"] else ("collision" if r["collision_ended"] else "time")
        episodes.append([
            str(r["episode"]), str(r["seed"]), str(r["scene_seed"]), f"{r['start_distance']:.2f}",
            "yes" if r["success"] else "no", f"{r['spl']:.3f}", str(r["collisions"]), end,
            f"{r['path_length']:.2f}", str(r["steps"]),
        ])  # fmt: skip
    lines += [
        "",
        *markdown_table(SUMMARY_HEADER, [summary]),
        "",
        *markdown_table(EPISODE_HEADER, episodes),
    ]
    if "video" in result:
        v = result["video"]
        lines += [
            "",
            f"Video of the first episodes: [{v['file']}]({v['file']}) ({v['frames']} frames; "
            "RGB | the depth the agent sees | true depth, beside the top-down map: path driven "
            "red, shortest path blue, goal green).",
        ]
    return "\n".join(lines) + "\n"


def write_results(
    out: Path, title: str, result: dict[str, Any], about: dict[str, Any]
) -> tuple[Path, Path]:
    """``out/results.json`` (``about`` + the result) and ``out/results.md``."""
    out.mkdir(parents=True, exist_ok=True)
    data = {"about": about, **result}
    atomic_write_text(out / "results.json", json.dumps(data, indent=2, allow_nan=True) + "\n")
    atomic_write_text(out / "results.md", results_markdown(title, result, about))
    return out / "results.json", out / "results.md"
