"""``simdepth record``: depth-training video from the robot's own driving.

Each sequence is one episode of a navigation environment (``SimDepth/PointNav-*``) driven by a
policy, rendered from the robot's stereo rig and written in the layout of ``simdepth
generate`` (``docs/dataset.md``): left and right RGB, exact depth of both cameras, their poses,
``calib.json`` with the rig, split files. ``SimDataset``, ``train-depth`` and ``eval-depth``
read it as they read a generated dataset.

| policy | drives |
|---|---|
| ``planner`` | the mapping planner on exact depth, toward the episode's goal |
| ``explore`` | :class:`agents.explore.ExplorePolicy`: at obstacles, stops close, backs off, turns on the spot |
| ``mixed`` | ``planner`` on even sequences, ``explore`` on odd ones |

Scene seeds of the evaluation block (:data:`agents.evaluation.EVALUATION_SCENES`) are refused,
so that no recording trains on an evaluation world; ``--evaluation`` records the fixed
evaluation episodes themselves instead (``reset(seed=eval_seed + k)`` on ``eval_scene_seeds``,
every sequence in the test split): the robot-frame test set of ``eval-depth --protocol robot``.

Sequence ``k`` is ``reset(seed=1000 * seed + k)`` on the scene seeds, its policy seeded from the
same number: a sequence is a function of the config, so ``--resume`` re-drives an interrupted
one and writes exactly the files that are missing; finished ones are skipped.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from depth.readers.sim import (
    depth_file,
    image_file,
    poses_file,
    sequence_dir,
    split_file,
    split_line,
)
from envs.plan import SPLITS, calibration, poses_text
from simdepth.errors import UserError
from simdepth.io import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_npy,
    atomic_write_png,
    atomic_write_text,
)

POLICIES: tuple[str, ...] = ("planner", "explore", "mixed")
FORMAT = "simdepth-sequences"


@dataclass
class RecordConfig:
    """What ``simdepth record`` drives and writes. The same config gives the same dataset."""

    env_id: str = "SimDepth/PointNav-Indoor-v0"
    """navigation environment id (its scene kind and robot rig)"""
    policy: str = "mixed"
    """who drives: planner (to the goal on exact depth), explore (at obstacles, turns and backs off in front of them) or mixed (the two in turn)"""
    sequences: int = 16
    """sequences (episodes) to record"""
    steps: int = 200
    """most steps of an episode (an episode also ends at its goal)"""
    scene_seeds: str = "200-263"
    """scenes to draw from (never the evaluation scenes, 100-199)"""
    seed: int = 0
    """sequence k is env.reset(seed=1000 * seed + k)"""
    evaluation: bool = False
    """record the fixed evaluation episodes instead (reset(seed=eval_seed + k) on eval_scene_seeds), all in the test split: the robot-frame test set"""
    eval_seed: int = 1000
    """with --evaluation: the first evaluation episode's seed (as baseline's --seed)"""
    eval_scene_seeds: str = "100-107"
    """with --evaluation: the evaluation scenes (as baseline's --eval-scene-seeds)"""
    val_sequences: int | None = None
    """sequences held out for validation (None: 1 in 8, at least 1 when there are 3 or more)"""
    height: int = 96
    """camera image height, pixels"""
    width: int = 320
    """camera image width, pixels"""
    texture_size: int = 128
    """scene texture side, pixels (the environment's default)"""
    textured_props: bool = False
    """street: props painted with textures instead of flat colours (envs.pointnav_config)"""

    def validate(self) -> None:
        import gymnasium as gym

        import envs  # noqa: F401  (registers the ids)
        from agents.evaluation import EVALUATION_SCENES
        from agents.observations import parse_seeds

        problems = []
        if self.env_id not in gym.registry or not self.env_id.startswith("SimDepth/PointNav"):
            problems.append(f"unknown --env-id {self.env_id!r}")
        if self.policy not in POLICIES:
            problems.append(f"unknown --policy {self.policy!r}; choose from {', '.join(POLICIES)}")
        if self.sequences < 1 or self.steps < 2:
            problems.append("--sequences must be >= 1 and --steps >= 2")
        if self.height < 8 or self.width < 8:
            problems.append("the camera must be at least 8x8 pixels")
        if not self.evaluation:
            taken = sorted(set(parse_seeds(self.scene_seeds)) & set(EVALUATION_SCENES))
            if taken:
                problems.append(
                    f"--scene-seeds {self.scene_seeds} include evaluation scenes "
                    f"({', '.join(map(str, taken[:5]))}{', ...' if len(taken) > 5 else ''}; "
                    f"the block {EVALUATION_SCENES.start}-{EVALUATION_SCENES.stop - 1} is kept "
                    "for evaluation): choose others, e.g. 200-263, or pass --evaluation to "
                    "record the evaluation episodes as a test set"
                )
        if self.val_sequences is not None and not 0 <= self.val_sequences < self.sequences:
            problems.append(f"--val-sequences must be in [0, {self.sequences - 1}]")
        if problems:
            raise UserError("; ".join(problems))

    @property
    def scene(self) -> str:
        return "street" if "Street" in self.env_id else "indoor"

    def sequence_names(self) -> list[str]:
        tag = "eval" if self.evaluation else f"rec{self.seed:03d}"
        return [f"{self.scene}_{tag}_{k:04d}" for k in range(self.sequences)]

    def split_of(self, k: int) -> str:
        if self.evaluation:
            return "test"
        val = self.val_sequences
        if val is None:
            val = max(1, round(self.sequences / 8)) if self.sequences >= 3 else 0
        return "val" if k >= self.sequences - val else "train"

    def policy_of(self, k: int) -> str:
        if self.policy == "mixed":
            return "planner" if k % 2 == 0 else "explore"
        return self.policy

    def episode_seed(self, k: int) -> int:
        return self.eval_seed + k if self.evaluation else 1000 * self.seed + k

    def manifest_config(self) -> dict:
        """The config as the manifest keeps it, with the keys a dataset reader needs."""
        return {**asdict(self), "scene": self.scene, "stereo": True, "camera": "robot"}


def make_env(cfg: RecordConfig):
    """The environment of ``cfg``: both cameras' RGB, the left one's exact depth (uint8 for
    the policies, float in ``info``), no collision ending an episode."""
    import gymnasium as gym

    from agents.observations import parse_seeds

    seeds = cfg.eval_scene_seeds if cfg.evaluation else cfg.scene_seeds
    return gym.make(
        cfg.env_id,
        height=cfg.height,
        width=cfg.width,
        obs_keys=("rgb", "depth", "pointgoal", "stereo_rgb"),
        scene_seeds=parse_seeds(seeds),
        texture_size=cfg.texture_size,
        textured_props=cfg.textured_props,
        info_depth_true=True,
        max_episode_steps=cfg.steps,
    )


def make_policy(name: str, seed: int):
    if name == "planner":
        from agents.planner import MappingPlanner

        return MappingPlanner()
    from agents.explore import ExplorePolicy

    return ExplorePolicy(seed=seed)


def _seq_dir(out: Path, name: str) -> Path:

    return sequence_dir(out, name)


def _frame_paths(seq: Path, i: int) -> list[Path]:
    return [f(seq, s, i) for s in ("02", "03") for f in (image_file, depth_file)]


def _calib(env, cfg: RecordConfig, T_world_cam2: np.ndarray, T_world_cam3: np.ndarray) -> dict:
    """``calib.json`` of a recorded sequence: the robot rig's K, pose and stereo geometry."""
    from depth.geometry import relative_pose
    from envs.camera import camera_intrinsics

    base = env.unwrapped
    K = camera_intrinsics(base.world.model, "robot/cam2", cfg.height, cfg.width)
    T23 = relative_pose(T_world_cam3, T_world_cam2)  # cam3 -> cam2 frame
    return calibration(K, cfg.height, cfg.width, base.world.scene.rig, 1.0 / base.control_dt, T23)


def _static(poses: list[np.ndarray]) -> list[int]:
    """Frames where the camera did not move at all since the previous one (under 1 cm and
    0.5°: a step that a collision stopped, or a stop). A turn on the spot is not static: its
    stereo pair still teaches depth."""
    out = []
    for i in range(1, len(poses)):
        d = np.linalg.norm(poses[i][:3, 3] - poses[i - 1][:3, 3])
        cos = (np.trace(poses[i - 1][:3, :3].T @ poses[i][:3, :3]) - 1.0) / 2.0
        if d < 0.01 and math.degrees(math.acos(np.clip(cos, -1.0, 1.0))) < 0.5:
            out.append(i)
    return out


def record_sequence(env, cfg: RecordConfig, k: int, out: Path) -> dict:
    """Drive sequence ``k`` and write its frames (only those not on disk yet) and metadata;
    returns its manifest entry."""
    from envs.camera import camera_pose

    name = cfg.sequence_names()[k]
    seq = _seq_dir(out, name)
    base = env.unwrapped
    policy = make_policy(cfg.policy_of(k), cfg.episode_seed(k))
    obs, info = env.reset(seed=cfg.episode_seed(k))
    policy.reset(env)
    poses2, poses3, collisions = [], [], 0
    done, i = False, 0
    while True:
        T2 = camera_pose(base.world.data, "robot/cam2")
        T3 = camera_pose(base.world.data, "robot/cam3")
        if i == 0:
            atomic_write_json(seq / "calib.json", _calib(env, cfg, T2, T3))
        poses2.append(T2)
        poses3.append(T3)
        files = _frame_paths(seq, i)
        if not all(p.exists() for p in files):
            right_depth = base._renderer.render_depth(base.world.data, "robot/cam3")
            atomic_write_png(image_file(seq, "02", i), obs["rgb"])
            atomic_write_npy(depth_file(seq, "02", i), info["depth_true"].astype(np.float32))
            atomic_write_png(image_file(seq, "03", i), obs["stereo_rgb"])
            atomic_write_npy(depth_file(seq, "03", i), right_depth.astype(np.float32))
        if done:
            break
        obs, _, terminated, truncated, info = env.step(policy(obs))
        collisions += int(info["collided"])
        done = terminated or truncated
        i += 1
    atomic_write_text(poses_file(seq, "02"), poses_text(poses2))
    atomic_write_text(poses_file(seq, "03"), poses_text(poses3))
    atomic_write_text(
        seq / "timestamps.txt", "".join(f"{t * base.control_dt:.6f}\n" for t in range(i + 1))
    )
    atomic_write_text(seq / "static_frames.txt", "".join(f"{s}\n" for s in _static(poses2)))
    scene_dir = seq / "scene"
    if not (scene_dir / "scene.xml").exists():
        for asset, data in base.world.scene.assets.items():
            atomic_write_bytes(scene_dir / asset, data)
        atomic_write_text(scene_dir / "scene.xml", base.world.scene.spec.to_xml())
    return {
        "scene_seed": int(info["scene_seed"]),
        "episode_seed": cfg.episode_seed(k),
        "policy": cfg.policy_of(k),
        "split": cfg.split_of(k),
        "frames": i + 1,
        "success": bool(info["is_success"]),
        "collisions": collisions,
        "complete": True,
    }


def depth_bands(root: str | Path, edges: tuple[float, ...], stride: int = 1) -> dict[str, float]:
    """Share of the left camera's pixels with a surface whose exact depth falls in each band
    ``edges[i]..edges[i + 1]`` (m), over every ``stride``-th frame of a dataset; the key
    ``"a-b"``. Pixels beyond the last edge count in none."""
    from depth.readers.sim import SimDataset

    ds = SimDataset(root)
    counts = np.zeros(len(edges) - 1)
    total = 0
    for seq in ds.sequences:
        for i in range(0, ds.num_frames(seq), stride):
            d = ds.depth(seq, i)
            d = d[d > 0]
            counts += np.histogram(d, edges)[0]
            total += d.size
    return {
        f"{a:g}-{b:g}": float(c / max(total, 1))
        for a, b, c in zip(edges[:-1], edges[1:], counts, strict=True)
    }


def write_splits(cfg: RecordConfig, out: Path, manifest: dict) -> None:
    """Split files over the finished sequences: train and val list frames with both
    neighbours that are not static, both cameras; test lists every frame, left camera."""
    lines: dict[str, list[str]] = {s: [] for s in SPLITS}
    for name, entry in manifest["sequences"].items():
        if not entry.get("complete"):
            continue
        n, split = int(entry["frames"]), entry["split"]
        if split == "test":
            lines["test"] += [split_line(name, i, "l") for i in range(n)]
            continue
        static_file = _seq_dir(out, name) / "static_frames.txt"
        static = {int(x) for x in static_file.read_text().split()}
        lines[split] += [
            split_line(name, i, s) for i in range(1, n - 1) if i not in static for s in "lr"
        ]
    for s in SPLITS:
        atomic_write_text(split_file(out, s), "".join(lines[s]))


def _open_manifest(cfg: RecordConfig, out: Path, resume: bool) -> dict:
    path = out / "manifest.json"
    if out.exists() and any(out.iterdir()):
        if not resume:
            raise UserError(
                f"output folder {out} is not empty: pass --resume to continue a recording "
                "there, or choose an empty or new --out"
            )
        try:
            old = json.loads(path.read_text())
        except (OSError, ValueError):
            raise UserError(
                f"{out} has no readable manifest.json: not a recording to resume"
            ) from None
        if old.get("format") != FORMAT or old.get("recorded") is not True:
            raise UserError(f"{out} is not a simdepth recording (its manifest says otherwise)")
        if old["config"] != cfg.manifest_config():
            diff = {
                k: (old["config"].get(k), v)
                for k, v in cfg.manifest_config().items()
                if old["config"].get(k) != v
            }
            raise UserError(
                f"--resume with a different config than {path}: "
                + ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in diff.items())
            )
        for tmp in out.rglob(".*.tmp"):  # writes a kill interrupted
            tmp.unlink(missing_ok=True)
        return old
    return {
        "format": FORMAT,
        "recorded": True,
        "config": cfg.manifest_config(),
        "sequences": {},
        "complete": False,
    }


def record(
    cfg: RecordConfig,
    out: str | Path,
    resume: bool = False,
    progress: bool = True,
    workers: int = 1,
):
    """Record the dataset of ``cfg`` into ``out``; returns the manifest. ``workers`` > 1
    drives that many sequences at once, each in its own process with its own environment:
    the same files as one worker writes (a sequence depends on the config alone)."""
    from tqdm import tqdm

    cfg.validate()
    if workers < 1:
        raise UserError(f"--workers must be 1 or more, got {workers}")
    out = Path(out)
    manifest = _open_manifest(cfg, out, resume)
    out.mkdir(parents=True, exist_ok=True)
    free = shutil.disk_usage(out).free
    need = cfg.sequences * (cfg.steps + 1) * 2 * cfg.height * cfg.width * (4 + 3 * 0.7)
    if free < need:
        raise UserError(f"not enough disk space in {out}: about {need / 1e9:.2f} GB needed")
    atomic_write_json(out / "manifest.json", manifest)
    names = cfg.sequence_names()
    todo = [k for k in range(cfg.sequences)
            if not manifest["sequences"].get(names[k], {}).get("complete")]  # fmt: skip
    t0 = time.perf_counter()
    bar = tqdm(total=cfg.sequences, initial=cfg.sequences - len(todo), desc=f"record {cfg.scene}",
               unit="seq", disable=not progress)  # fmt: skip
    try:
        for k, entry in _drive(cfg, todo, out, workers):
            manifest["sequences"][names[k]] = entry
            atomic_write_json(out / "manifest.json", manifest)
            bar.update()
    finally:
        bar.close()
    order = {name: i for i, name in enumerate(names)}  # workers finish in any order
    manifest["sequences"] = dict(sorted(manifest["sequences"].items(), key=lambda e: order[e[0]]))
    write_splits(cfg, out, manifest)
    manifest["complete"] = all(manifest["sequences"].get(n, {}).get("complete") for n in names)
    manifest["seconds"] = round(manifest.get("seconds", 0.0) + time.perf_counter() - t0, 2)
    from depth.protocols import ROBOT_BINS

    manifest["depth_bands"] = depth_bands(out, ROBOT_BINS[cfg.scene])
    atomic_write_json(out / "manifest.json", manifest)
    return manifest


_worker_env = None  # a worker process's environment (``_drive`` with several workers)


def _worker_start(cfg: RecordConfig) -> None:
    global _worker_env
    _worker_env = make_env(cfg)


def _worker_sequence(cfg: RecordConfig, k: int, out: Path) -> tuple[int, dict]:
    return k, record_sequence(_worker_env, cfg, k, out)


def _drive(cfg: RecordConfig, todo: list[int], out: Path, workers: int):
    """Record sequences ``todo``, yielding ``(k, manifest entry)`` as each one finishes: in
    this process, or in ``workers`` processes (spawned: each opens its own GL context)."""
    if workers == 1 or len(todo) <= 1:
        env = make_env(cfg)
        try:
            for k in todo:
                yield k, record_sequence(env, cfg, k, out)
        finally:
            env.close()
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    n = min(workers, len(todo))
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(n, mp_context=ctx, initializer=_worker_start, initargs=(cfg,)) as pool:
        futures = [pool.submit(_worker_sequence, cfg, k, out) for k in todo]
        try:
            for future in as_completed(futures):
                yield future.result()
        finally:
            for future in futures:
                future.cancel()


# ------------------------------------------------------------------------------------------
# CLI


def add_arguments(p) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, RecordConfig)
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--resume", action="store_true", help="continue an interrupted recording")
    p.add_argument(
        "--workers", type=int, default=1,
        help="sequences driven at once, one process each (the same files as one)",
    )  # fmt: skip
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=True)


def run(args) -> int:
    from simdepth.options import dataclass_from_args

    cfg = dataclass_from_args(RecordConfig, args)
    manifest = record(
        cfg, args.out, resume=args.resume, progress=args.progress, workers=args.workers
    )
    seqs = manifest["sequences"].values()
    frames = sum(s["frames"] for s in seqs)
    bands = ", ".join(f"{k} m {v:.1%}" for k, v in manifest["depth_bands"].items())
    print(
        f"recorded {len(manifest['sequences'])} sequences, {frames} stereo frames, to "
        f"{args.out} in {manifest['seconds']:.1f} s ({sum(s['success'] for s in seqs)} reached "
        f"their goal, {sum(s['collisions'] > 0 for s in seqs)} collided); pixels by exact "
        f"depth: {bands}",
        file=sys.stderr,
    )
    return 0
