"""``simdepth generate``: render a KITTI-raw-like sequence dataset with exact depth and poses.

Layout (``docs/dataset.md``)::

    <out>/manifest.json
    <out>/splits/{train,val,test}_files.txt          Monodepth2 format: "<seq> <frame> l|r"
    <out>/sequences/<seq>/image_02/data/0000000000.png   left RGB (image_03: right, --stereo)
    <out>/sequences/<seq>/depth_02/data/0000000000.npy   float32 metres, 0 = sky (depth_03)
    <out>/sequences/<seq>/poses_02.txt                   T_world_cam, 12 numbers a line (poses_03)
    <out>/sequences/<seq>/calib.json, timestamps.txt, static_frames.txt, scene/scene.xml

Every file is written atomically. A frame is rendered from its pose alone, so ``--resume``
renders exactly the files that are missing and produces what a clean run would have.
"""

from __future__ import annotations

import math
import multiprocessing as mp
import os
import platform
import shutil
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from envs.io import atomic_write_json, atomic_write_npy, atomic_write_png, atomic_write_text

FORMAT_VERSION = 1
SPLITS = ("train", "val", "test")


@dataclass
class GenerateConfig:
    """What ``simdepth generate`` renders. The same config gives byte-identical datasets."""

    scene: str = "street"
    """scene family: street (KITTI-like) or indoor (NYUv2-like)"""
    sequences: int = 8
    """number of sequences (each on its own scene seed)"""
    frames: int = 100
    """frames per sequence"""
    height: int = 192
    """image height in pixels"""
    width: int = 640
    """image width in pixels"""
    stereo: bool = False
    """also render the right camera (image_03, depth_03, poses_03)"""
    camera: str = "dataset"
    """camera rig: ``dataset`` (KITTI-like street, NYUv2-like indoor) or ``robot`` (the
    navigation robot's, lower and pitched down: data for the depth models agents use)"""
    seed: int = 0
    """run seed; sequence k uses scene seed 1000 * seed + k"""
    fps: float = 10.0
    """frame rate (KITTI: 10)"""
    val_sequences: int | None = None
    """sequences held out for validation (None: 1 in 8, at least 1 when sequences >= 3)"""
    test_sequences: int | None = None
    """sequences held out for testing, on scene seeds disjoint from training (None: as val)"""
    baseline: float | None = None
    """stereo baseline in metres (None: 0.54 street, 0.20 indoor)"""
    shadows: bool = False
    """cast shadows (about half the render speed)"""
    texture_size: int = 256
    """side of each procedural texture, pixels"""
    color_jitter: float = 0.25
    """relative jitter of material base colours (raise it for an unseen-appearance test set)"""
    light_jitter: float = 0.3
    """relative jitter of light intensities and the sun's direction"""

    def validate(self) -> None:
        from envs.scenes import SCENES

        problems = []
        from envs.scenes.config import CAMERAS

        if self.scene not in SCENES:
            problems.append(f"unknown scene {self.scene!r} (choose from {', '.join(SCENES)})")
        if self.camera not in CAMERAS:
            problems.append(f"unknown --camera {self.camera!r} (choose from {', '.join(CAMERAS)})")
        for name in ("sequences", "height", "width"):
            if getattr(self, name) <= 0:
                problems.append(f"--{name} must be positive, got {getattr(self, name)}")
        if self.frames < 3:
            problems.append(
                f"--frames must be at least 3 (training needs frames -1, 0, +1), got {self.frames}"
            )
        if self.height > 4096 or self.width > 4096:
            problems.append(f"image size {self.height}x{self.width} exceeds 4096 pixels a side")
        if self.fps <= 0:
            problems.append(f"--fps must be positive, got {self.fps}")
        for name in ("color_jitter", "light_jitter"):
            if not 0 <= getattr(self, name) <= 1:
                problems.append(
                    f"--{name.replace('_', '-')} must be in [0, 1], got {getattr(self, name)}"
                )
        if self.baseline is not None and self.baseline <= 0:
            problems.append(f"--baseline must be positive, got {self.baseline}")
        if problems:
            raise ValueError("; ".join(problems))

    def held_out(self) -> tuple[int, int]:
        """``(val, test)`` sequence counts."""
        auto = max(1, round(self.sequences / 8)) if self.sequences >= 3 else 0
        val = auto if self.val_sequences is None else self.val_sequences
        test = auto if self.test_sequences is None else self.test_sequences
        if val + test >= self.sequences and self.sequences > 0 and (val or test):
            raise ValueError(
                f"{val} val + {test} test sequences leave none of {self.sequences} for training"
            )
        return val, test

    def sequence_names(self) -> list[str]:
        return [f"{self.scene}_{self.seed:03d}_{k:04d}" for k in range(self.sequences)]

    def scene_seed(self, k: int) -> int:
        return 1000 * self.seed + k

    def split_of(self, k: int) -> str:
        """train / val / test of sequence ``k``: the last sequences are test, those before val."""
        val, test = self.held_out()
        if k >= self.sequences - test:
            return "test"
        if k >= self.sequences - test - val:
            return "val"
        return "train"


@dataclass
class SequencePlan:
    """One sequence: its scene, trajectory and camera calibration (cheap to rebuild)."""

    name: str
    scene: object
    trajectory: object
    K: np.ndarray
    poses: dict[str, np.ndarray] = field(default_factory=dict)


def plan_sequence(cfg: GenerateConfig, k: int) -> SequencePlan:
    """Build sequence ``k``'s scene and trajectory and read its camera poses (no rendering)."""
    import mujoco

    from envs.camera import camera_intrinsics, camera_pose
    from envs.scenes import SceneConfig, build_scene
    from envs.trajectories import indoor_walk, street_drive, street_speed_profile

    seed = cfg.scene_seed(k)
    traj_rng = np.random.default_rng([seed, 2])
    scfg = SceneConfig(
        scene=cfg.scene,
        seed=seed,
        stereo=cfg.stereo,
        camera=cfg.camera,
        baseline=cfg.baseline,
        shadows=cfg.shadows,
        texture_size=cfg.texture_size,
        color_jitter=cfg.color_jitter,
        light_jitter=cfg.light_jitter,
    )
    if cfg.scene == "street":
        s = street_speed_profile(traj_rng, cfg.frames, cfg.fps)
        scfg.length = float(math.ceil(s[-1] + 120.0))  # the far plane (100 m) stays on the road
        scene = build_scene(scfg)
        traj = street_drive(scene.layout, traj_rng, s, cfg.fps)
    else:
        scene = build_scene(scfg)
        traj = indoor_walk(scene, traj_rng, cfg.frames, cfg.fps)
    data = mujoco.MjData(scene.model)
    cams = ["cam2", "cam3"] if cfg.stereo else ["cam2"]
    poses = {c: np.zeros((cfg.frames, 4, 4)) for c in cams}
    for i in range(cfg.frames):
        set_rig(scene.model, data, traj, i)
        for c in cams:
            poses[c][i] = camera_pose(data, c)
    K = camera_intrinsics(scene.model, "cam2", cfg.height, cfg.width)
    return SequencePlan(
        name=cfg.sequence_names()[k], scene=scene, trajectory=traj, K=K, poses=poses
    )


def set_rig(model, data, traj, i: int) -> None:
    """Place the camera rig at frame ``i`` of ``traj`` and update kinematics and cameras."""
    import mujoco

    data.mocap_pos[0] = traj.positions[i]
    data.mocap_quat[0] = traj.quat(i)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)


def _frame_files(seq_dir: Path, i: int, stereo: bool) -> list[Path]:
    sides = ("02", "03") if stereo else ("02",)
    return [
        p
        for s in sides
        for p in (
            seq_dir / f"image_{s}/data/{i:010d}.png",
            seq_dir / f"depth_{s}/data/{i:010d}.npy",
        )
    ]


def _poses_text(poses: np.ndarray) -> str:
    return "".join(" ".join(f"{v:.9e}" for v in T[:3].reshape(-1)) + "\n" for T in poses)


def write_sequence_metadata(cfg: GenerateConfig, plan: SequencePlan, seq_dir: Path) -> None:
    """calib.json, poses, timestamps, static frames and the scene XML of one sequence."""
    from depth.geometry import relative_pose
    from envs.camera import FAR_M, NEAR_M

    rig = plan.scene.rig
    calib = {
        "K": plan.K.tolist(),
        "height": cfg.height,
        "width": cfg.width,
        "fovy_deg": rig.fovy_deg,
        "camera_height": rig.height,
        "pitch_deg": rig.pitch_deg,
        "near": NEAR_M,
        "far": FAR_M,
        "depth": "planar z-depth, float32 metres, 0 = no surface within far",
        "pixel_centre": "pixel (u, v) centre at x = u, y = v (OpenCV)",
        "fps": cfg.fps,
    }
    if cfg.stereo:
        T23 = relative_pose(plan.poses["cam3"][0], plan.poses["cam2"][0])  # cam3 -> cam2 frame
        calib["baseline"] = rig.baseline
        calib["T_cam2_cam3"] = np.round(T23, 9).tolist()
    atomic_write_json(seq_dir / "calib.json", calib)
    atomic_write_text(seq_dir / "poses_02.txt", _poses_text(plan.poses["cam2"]))
    if cfg.stereo:
        atomic_write_text(seq_dir / "poses_03.txt", _poses_text(plan.poses["cam3"]))
    atomic_write_text(
        seq_dir / "timestamps.txt", "".join(f"{t:.6f}\n" for t in plan.trajectory.timestamps)
    )
    atomic_write_text(
        seq_dir / "static_frames.txt", "".join(f"{i}\n" for i in plan.trajectory.static_frames())
    )
    scene_dir = seq_dir / "scene"
    for name, data in plan.scene.assets.items():
        if not (scene_dir / name).exists():
            from envs.io import atomic_write_bytes

            atomic_write_bytes(scene_dir / name, data)
    atomic_write_text(scene_dir / "scene.xml", plan.scene.spec.to_xml())


# ------------------------------------------------------------------------------------------
# Worker side


_worker_state: dict = {}


def _parent_death_signal(signum: int) -> bool:
    """Ask Linux to send ``signum`` to this process when its parent dies
    (``prctl(PR_SET_PDEATHSIG)``); False where there is no such call."""
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        return libc.prctl(1, int(signum)) == 0
    except (OSError, AttributeError):  # not glibc Linux
        return False


def _exit_with_parent() -> None:
    """Make this worker process end when the process that started it dies (a SIGKILL of
    ``generate`` would otherwise leave its workers rendering): Linux's parent-death signal,
    and elsewhere a thread that watches the parent's pid."""
    import signal
    import threading

    parent = os.getppid()
    if _parent_death_signal(signal.SIGTERM) and os.getppid() == parent:
        return

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True, name="exit-with-parent").start()


def _worker_init(cfg_dict: dict, out: str, queue, render_threads: int | None = None) -> None:
    if queue is not None:  # a pool worker, not the in-process single worker
        _exit_with_parent()
    if render_threads:
        # Mesa's llvmpipe rasterises with one thread per core by default; with one process
        # per core, extra threads only contend.
        os.environ["LP_NUM_THREADS"] = str(render_threads)
    import envs  # noqa: F401 - sets MUJOCO_GL

    _worker_state.update(
        cfg=GenerateConfig(**cfg_dict), out=Path(out), queue=queue, plan=None, renderer=None
    )


def render_chunk(k: int, start: int, stop: int) -> tuple[int, int, int]:
    """Render frames ``start:stop`` of sequence ``k`` that are not on disk yet.

    Returns ``(k, rendered, skipped)``. Runs in a worker (or in-process with one worker)."""
    import mujoco

    from envs.camera import CameraRenderer

    st = _worker_state
    cfg, out = st["cfg"], st["out"]
    seq_dir = out / "sequences" / cfg.sequence_names()[k]
    todo = [
        i
        for i in range(start, stop)
        if not all(p.exists() for p in _frame_files(seq_dir, i, cfg.stereo))
    ]
    meta_missing = start == 0 and not (seq_dir / "scene" / "scene.xml").exists()
    if not todo and not meta_missing:
        _progress(stop - start)
        return k, 0, stop - start
    plan = st["plan"]
    if plan is None or plan.name != cfg.sequence_names()[k]:
        if st["renderer"] is not None:
            st["renderer"].close()
        plan = plan_sequence(cfg, k)
        st["plan"] = plan
        st["renderer"] = CameraRenderer(plan.scene.model, cfg.height, cfg.width)
        st["data"] = mujoco.MjData(plan.scene.model)
    if start == 0:
        write_sequence_metadata(cfg, plan, seq_dir)
    renderer, data = st["renderer"], st["data"]
    cams = [("cam2", "02"), ("cam3", "03")] if cfg.stereo else [("cam2", "02")]
    _progress(stop - start - len(todo))
    for i in todo:
        set_rig(plan.scene.model, data, plan.trajectory, i)
        for cam, side in cams:
            frame = renderer.render(data, cam)
            atomic_write_png(seq_dir / f"image_{side}/data/{i:010d}.png", frame.rgb)
            atomic_write_npy(seq_dir / f"depth_{side}/data/{i:010d}.npy", frame.depth)
        _progress(1)
    return k, len(todo), stop - start - len(todo)


def _progress(n: int) -> None:
    q = _worker_state.get("queue")
    if q is not None and n:
        q.put(n)
    elif "bar" in _worker_state and n:
        _worker_state["bar"].update(n)


# ------------------------------------------------------------------------------------------
# Main side


def _chunks(cfg: GenerateConfig, seqs: list[int], workers: int) -> list[tuple[int, int, int]]:
    """Work units: whole sequences, split when there are fewer sequences than 2 x workers."""
    parts = max(1, math.ceil(2 * workers / max(1, len(seqs)))) if workers > 1 else 1
    size = math.ceil(cfg.frames / parts)
    return [(k, a, min(cfg.frames, a + size)) for k in seqs for a in range(0, cfg.frames, size)]


def estimate_bytes(cfg: GenerateConfig, n_seqs: int) -> int:
    per_view = cfg.height * cfg.width * (4 + 3 * 0.7) + 600  # depth npy + PNG (typical ratio)
    return int(n_seqs * cfg.frames * per_view * (2 if cfg.stereo else 1) + n_seqs * 3e6)


def _versions() -> dict:
    import cv2
    import mujoco

    from envs import __name__ as _  # noqa: F401

    try:
        from importlib.metadata import version

        simdepth = version("simdepth")
    except Exception:  # noqa: BLE001 - running from a source tree without install
        simdepth = "source"
    return {
        "simdepth": simdepth,
        "format": FORMAT_VERSION,
        "mujoco": mujoco.__version__,
        "numpy": np.__version__,
        "opencv": cv2.__version__,
        "python": platform.python_version(),
    }


def write_splits(cfg: GenerateConfig, out: Path) -> None:
    """Monodepth2-format split files of the sequences present in ``out``. Train and val list
    frames with both neighbours that are not static; test lists every frame of the test
    sequences (left camera)."""
    lines = {s: [] for s in SPLITS}
    sides = ("l", "r") if cfg.stereo else ("l",)
    for k, name in enumerate(cfg.sequence_names()):
        if not (out / "sequences" / name / "calib.json").exists():
            continue  # another shard's sequence
        split = cfg.split_of(k)
        if split == "test":
            lines["test"] += [f"{name} {i} l\n" for i in range(cfg.frames)]
            continue
        static_file = out / "sequences" / name / "static_frames.txt"
        static = (
            {int(x) for x in static_file.read_text().split()} if static_file.exists() else set()
        )
        for i in range(1, cfg.frames - 1):
            if i not in static:
                lines[split] += [f"{name} {i} {s}\n" for s in sides]
    for s in SPLITS:
        atomic_write_text(out / "splits" / f"{s}_files.txt", "".join(lines[s]))


def parse_shard(text: str | None) -> tuple[int, int]:
    if not text:
        return 0, 1
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"--shard must look like i/N (e.g. 0/4), got {text!r}") from None
    if n < 1 or not 0 <= i < n:
        raise ValueError(f"--shard {text}: need 0 <= i < N")
    return i, n


def _clear_dataset(out: Path) -> None:
    """Delete the simdepth dataset in ``out`` for ``--overwrite``: the sequence folders its
    manifest lists, its split files, manifest and contact sheet, nothing else. A folder
    without a simdepth manifest is refused (``FileExistsError``): its files are not ours."""
    import json

    manifest_path = out / "manifest.json"
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, ValueError):
        manifest = None
    if not isinstance(manifest, dict) or manifest.get("format") != "simdepth-sequences":
        raise FileExistsError(
            f"--overwrite: {out} is not a simdepth dataset (no simdepth manifest.json), and "
            "simdepth replaces only what it wrote; choose an empty or new --out"
        )
    for name in manifest.get("sequences", {}):
        seq = out / "sequences" / str(name)
        if seq.is_dir() and seq.parent == out / "sequences":  # a plain name, not a path
            shutil.rmtree(seq)
    for split in SPLITS:
        (out / "splits" / f"{split}_files.txt").unlink(missing_ok=True)
    for folder in (out / "sequences", out / "splits"):
        if folder.is_dir() and not any(folder.iterdir()):
            folder.rmdir()
    (out / "contact_sheet.png").unlink(missing_ok=True)
    manifest_path.unlink()


def generate(
    cfg: GenerateConfig,
    out: str | Path,
    workers: int = 1,
    shard: str | None = None,
    overwrite: bool = False,
    resume: bool = False,
    progress: bool = True,
) -> dict:
    """Render the dataset of ``cfg`` into ``out``; returns the manifest.

    Raises ``ValueError`` for bad arguments, ``FileExistsError`` for a non-empty ``out``
    without ``overwrite``/``resume``, and ``OSError`` when the disk is too small."""
    from tqdm import tqdm

    cfg.validate()
    val, test = cfg.held_out()
    shard_i, shard_n = parse_shard(shard)
    if workers < 1:
        raise ValueError(f"--workers must be >= 1, got {workers}")
    if overwrite and resume:
        raise ValueError("use either --overwrite or --resume, not both")
    out = Path(out)
    manifest_path = out / "manifest.json"
    if out.exists() and any(out.iterdir()):
        if resume:
            if not manifest_path.exists():
                raise FileExistsError(
                    f"{out} has no manifest.json: it is not a simdepth dataset to resume"
                )
            import json

            old = json.loads(manifest_path.read_text())
            # Options added after a dataset was made had their default value then.
            old_cfg = {**asdict(GenerateConfig()), **old.get("config", {})}
            if old_cfg != asdict(cfg):
                diff = {
                    k: (old_cfg.get(k), v) for k, v in asdict(cfg).items() if old_cfg.get(k) != v
                }
                raise ValueError(
                    f"--resume with a different config than {manifest_path}: "
                    + ", ".join(f"{k}: {a!r} -> {b!r}" for k, (a, b) in diff.items())
                )
        elif overwrite:
            _clear_dataset(out)
        else:
            raise FileExistsError(
                f"output folder {out} is not empty: pass --overwrite to replace it or --resume to continue"
            )
    out.mkdir(parents=True, exist_ok=True)
    if resume:  # temporary files of writes that a kill interrupted
        for tmp in out.rglob(".*.tmp"):
            tmp.unlink(missing_ok=True)
    seqs = [k for k in range(cfg.sequences) if k % shard_n == shard_i]
    need = estimate_bytes(cfg, len(seqs))
    free = shutil.disk_usage(out).free
    if free < need:
        raise OSError(
            f"not enough disk space in {out}: about {need / 1e9:.2f} GB needed, "
            f"{free / 1e9:.2f} GB free; free some space or generate fewer/smaller frames"
        )

    # A GL context must work before any worker starts.
    from envs.gl import gl_context_class

    gl_context_class()
    manifest = {
        "format": "simdepth-sequences",
        "config": asdict(cfg),
        "shard": f"{shard_i}/{shard_n}",
        "sequences": {
            name: {
                "scene_seed": cfg.scene_seed(k),
                "split": cfg.split_of(k),
                "frames": cfg.frames,
                "complete": False,
            }
            for k, name in enumerate(cfg.sequence_names())
            if k in seqs
        },
        "splits": {"val_sequences": val, "test_sequences": test},
        "versions": _versions(),
        "complete": False,
    }
    atomic_write_json(manifest_path, manifest)
    chunks = _chunks(cfg, seqs, workers)
    total = len(seqs) * cfg.frames
    t0 = time.perf_counter()
    rendered = 0
    bar = tqdm(
        total=total,
        unit="frame",
        desc=f"generate {cfg.scene}",
        disable=not progress,
        dynamic_ncols=True,
    )
    remaining = {k: sum(1 for c in chunks if c[0] == k) for k in seqs}

    def done(result):
        nonlocal rendered
        k, n_rendered, _ = result
        rendered += n_rendered
        remaining[k] -= 1
        if remaining[k] == 0:
            manifest["sequences"][cfg.sequence_names()[k]]["complete"] = True
            atomic_write_json(manifest_path, manifest)

    try:
        if workers == 1:
            _worker_init(asdict(cfg), str(out), None)
            _worker_state["bar"] = bar
            for c in chunks:
                done(render_chunk(*c))
        else:
            ctx = mp.get_context("spawn")
            queue = ctx.Queue()
            threads = max(1, (os.cpu_count() or 1) // workers)
            init_args = (asdict(cfg), str(out), queue, threads)
            with ctx.Pool(workers, initializer=_worker_init, initargs=init_args) as pool:
                pending = [pool.apply_async(render_chunk, c) for c in chunks]
                while pending:
                    while not queue.empty():
                        bar.update(queue.get())
                    for r in [r for r in pending if r.ready()]:
                        pending.remove(r)
                        done(r.get())
                    time.sleep(0.05)
                while not queue.empty():
                    bar.update(queue.get())
    except OSError as err:
        if getattr(err, "errno", None) == 28:
            raise OSError(
                f"disk full while writing {out}: free space, then run again with --resume"
            ) from err
        raise
    finally:
        bar.close()
        _worker_state.clear()
    write_splits(cfg, out)
    manifest["complete"] = all(s["complete"] for s in manifest["sequences"].values())
    manifest["seconds"] = round(time.perf_counter() - t0, 2)
    manifest["frames_rendered"] = rendered
    atomic_write_json(manifest_path, manifest)
    return manifest


# ------------------------------------------------------------------------------------------
# CLI


def add_arguments(p) -> None:
    d = GenerateConfig()
    p.add_argument("--scene", default=d.scene, choices=["street", "indoor"], help="scene family")
    p.add_argument("--sequences", type=int, default=d.sequences, help="number of sequences")
    p.add_argument("--frames", type=int, default=d.frames, help="frames per sequence")
    p.add_argument("--height", type=int, default=d.height, help="image height, pixels")
    p.add_argument("--width", type=int, default=d.width, help="image width, pixels")
    p.add_argument("--stereo", action="store_true", help="also render the right camera")
    p.add_argument(
        "--camera",
        default=d.camera,
        choices=["dataset", "robot"],
        help="camera rig: dataset (KITTI/NYUv2-like) or robot (the navigation robot's)",
    )
    p.add_argument(
        "--baseline",
        type=float,
        default=None,
        help="stereo baseline, m (default: 0.54 street, 0.2 indoor)",
    )
    p.add_argument("--seed", type=int, default=d.seed, help="run seed")
    p.add_argument("--fps", type=float, default=d.fps, help="frames per second")
    p.add_argument(
        "--val-sequences",
        type=int,
        default=None,
        help="held-out validation sequences (default 1 in 8)",
    )
    p.add_argument(
        "--test-sequences", type=int, default=None, help="held-out test sequences (default 1 in 8)"
    )
    p.add_argument("--shadows", action="store_true", help="cast shadows (slower)")
    p.add_argument(
        "--texture-size", type=int, default=d.texture_size, help="procedural texture size, pixels"
    )
    p.add_argument(
        "--color-jitter", type=float, default=d.color_jitter, help="material colour jitter"
    )
    p.add_argument(
        "--light-jitter", type=float, default=d.light_jitter, help="light intensity jitter"
    )
    p.add_argument("--workers", type=int, default=1, help="worker processes")
    p.add_argument("--shard", default=None, help="generate only part i of N of the run, as i/N")
    p.add_argument("--out", required=True, help="output folder")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--overwrite", action="store_true", help="replace an existing dataset in --out")
    g.add_argument("--resume", action="store_true", help="continue an interrupted run in --out")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args) -> int:
    from envs.errors import UserError

    cfg = GenerateConfig(
        scene=args.scene,
        sequences=args.sequences,
        frames=args.frames,
        height=args.height,
        width=args.width,
        stereo=args.stereo,
        camera=args.camera,
        seed=args.seed,
        fps=args.fps,
        val_sequences=args.val_sequences,
        test_sequences=args.test_sequences,
        baseline=args.baseline,
        shadows=args.shadows,
        texture_size=args.texture_size,
        color_jitter=args.color_jitter,
        light_jitter=args.light_jitter,
    )
    from envs.gl import GLBackendError

    try:
        manifest = generate(
            cfg,
            args.out,
            workers=args.workers,
            shard=args.shard,
            overwrite=args.overwrite,
            resume=args.resume,
            progress=not args.no_progress,
        )
    except (ValueError, FileExistsError, GLBackendError) as err:
        raise UserError(str(err)) from None
    except OSError as err:
        raise UserError(str(err)) from None
    n = sum(1 for s in manifest["sequences"].values() if s["complete"])
    print(
        f"wrote {n} sequences x {cfg.frames} frames to {args.out} in {manifest['seconds']:.1f} s "
        f"({manifest['frames_rendered']} frames rendered)",
        file=sys.stderr,
    )
    return 0
