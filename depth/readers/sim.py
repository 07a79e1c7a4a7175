"""The layout of a dataset written by ``simdepth generate`` (``docs/dataset.md``) and its reader.

The path functions below are the one place that spells the layout: the generator writes with
them and :class:`SimDataset` reads with them::

    <root>/manifest.json
    <root>/splits/<split>_files.txt                       "<seq> <frame> l|r" a line
    <root>/sequences/<seq>/image_02/data/0000000000.png   left RGB (image_03: right camera)
    <root>/sequences/<seq>/depth_02/data/0000000000.npy   float32 metres, 0 = sky (depth_03)
    <root>/sequences/<seq>/poses_02.txt                   T_world_cam, 12 numbers a line (poses_03)
    <root>/sequences/<seq>/calib.json, timestamps.txt, static_frames.txt, scene/scene.xml

Reading::

    ds = SimDataset("data/street")
for seq, i, side in ds.split("test"):
    rgb, depth = ds.rgb(seq, i, side), ds.depth(seq, i, side)   # uint8 (H,W,3), float32 m
    K, T_world_cam = ds.intrinsics(seq), ds.pose(seq, i, side)
"""

from __future__ import annotations

import json
from functools import lru_cache
from pathlib import Path

import numpy as np

from simdepth.errors import SimdepthError
from simdepth.io import read_rgb

SIDES = {"l": "02", "r": "03", "02": "02", "03": "03"}
"""split-file side (``l``, ``r``) or camera folder suffix -> the camera's folder suffix"""


def sequences_dir(root: Path) -> Path:
    return root / "sequences"


def sequence_dir(root: Path, seq: str) -> Path:
    return root / "sequences" / seq


def split_file(root: Path, split: str) -> Path:
    return root / "splits" / f"{split}_files.txt"


def image_file(seq_dir: Path, camera: str, i: int) -> Path:
    """The RGB PNG of frame ``i`` of camera ``"02"`` (left) or ``"03"`` (right)."""
    return seq_dir / f"image_{camera}" / "data" / f"{i:010d}.png"


def depth_file(seq_dir: Path, camera: str, i: int) -> Path:
    """The exact depth ``.npy`` of frame ``i`` of camera ``"02"`` or ``"03"``."""
    return seq_dir / f"depth_{camera}" / "data" / f"{i:010d}.npy"


def poses_file(seq_dir: Path, camera: str) -> Path:
    return seq_dir / f"poses_{camera}.txt"


def split_line(seq: str, i: int, side: str) -> str:
    """One line of a split file: sequence, frame, ``l`` or ``r``."""
    return f"{seq} {i} {side}\n"


class DatasetError(SimdepthError, ValueError):
    """The folder is not a (complete) simdepth dataset; the message says what is wrong."""


class SimDataset:
    """Frames, exact depth, poses and intrinsics of a generated dataset."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        path = self.root / "manifest.json"
        if not path.exists():
            raise DatasetError(
                f"{self.root} is not a simdepth dataset (no manifest.json); "
                "create one with `simdepth generate --out DIR`"
            )
        self.manifest = json.loads(path.read_text())
        self.config = self.manifest["config"]
        self.scene = self.config["scene"]
        self.stereo = bool(self.config["stereo"])
        self.height, self.width = int(self.config["height"]), int(self.config["width"])

    @property
    def sequences(self) -> list[str]:
        """Names of the sequences on disk (complete or not), sorted."""
        return sorted(
            p.name for p in sequences_dir(self.root).iterdir() if (p / "calib.json").exists()
        )

    def split(self, name: str) -> list[tuple[str, int, str]]:
        """Entries ``(sequence, frame, side)`` of ``splits/<name>_files.txt``."""
        path = split_file(self.root, name)
        if not path.exists():
            raise DatasetError(f"no split {name!r} in {self.root} (expected {path})")
        entries = []
        for n, line in enumerate(path.read_text().splitlines(), 1):
            parts = line.split()
            if len(parts) != 3 or parts[2] not in ("l", "r"):
                raise DatasetError(f"{path}:{n}: expected '<seq> <frame> l|r', got {line!r}")
            entries.append((parts[0], int(parts[1]), parts[2]))
        return entries

    def _dir(self, seq: str) -> Path:
        d = sequence_dir(self.root, seq)
        if not d.is_dir():
            raise DatasetError(f"sequence {seq!r} not found in {self.root}")
        return d

    def _side(self, side: str) -> str:
        if side not in SIDES:
            raise ValueError(f"side must be 'l' or 'r', got {side!r}")
        s = SIDES[side]
        if s == "03" and not self.stereo:
            raise DatasetError(f"{self.root} has no right camera (generated without --stereo)")
        return s

    def num_frames(self, seq: str) -> int:
        return len(self.poses(seq))

    def image_path(self, seq: str, i: int, side: str = "l") -> Path:
        return image_file(self._dir(seq), self._side(side), i)

    def depth_path(self, seq: str, i: int, side: str = "l") -> Path:
        return depth_file(self._dir(seq), self._side(side), i)

    def rgb(self, seq: str, i: int, side: str = "l") -> np.ndarray:
        """RGB uint8 ``(H, W, 3)``; a file of another size than calib.json's is refused."""
        path = self.image_path(seq, i, side)
        return self._checked(path, read_rgb(path), seq)

    def depth(self, seq: str, i: int, side: str = "l") -> np.ndarray:
        """Exact planar depth, float32 metres ``(H, W)``, 0 where there is no surface; a file
        of another shape than calib.json's image size is refused."""
        path = self.depth_path(seq, i, side)
        try:
            depth = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise OSError(f"cannot read depth {path}: {err}") from err
        return self._checked(path, depth, seq)

    def _checked(self, path: Path, array: np.ndarray, seq: str) -> np.ndarray:
        calib = self.calib(seq)
        size = (int(calib["height"]), int(calib["width"]))
        if array.shape[:2] != size or array.ndim != (3 if path.suffix == ".png" else 2):
            raise OSError(
                f"{path} has shape {array.shape}, but {self._dir(seq) / 'calib.json'} says the "
                f"images are {size[0]}x{size[1]}: the file is not this dataset's; restore it, "
                "or generate the dataset again"
            )
        return array

    @lru_cache(maxsize=256)  # noqa: B019 - a dataset object lives as long as its users
    def poses(self, seq: str, side: str = "l") -> np.ndarray:
        """All ``T_world_cam`` of a sequence, ``(N, 4, 4)``."""
        path = poses_file(self._dir(seq), self._side(side))
        rows = np.loadtxt(path, ndmin=2).reshape(-1, 3, 4)
        out = np.tile(np.eye(4), (len(rows), 1, 1))
        out[:, :3] = rows
        return out

    def pose(self, seq: str, i: int, side: str = "l") -> np.ndarray:
        return self.poses(seq, side)[i]

    @lru_cache(maxsize=256)  # noqa: B019
    def calib(self, seq: str) -> dict:
        return json.loads((self._dir(seq) / "calib.json").read_text())

    def intrinsics(self, seq: str) -> np.ndarray:
        """``K`` (3x3, pixels) at the dataset's image size; the same for both cameras."""
        return np.array(self.calib(seq)["K"], dtype=np.float64)

    def baseline(self, seq: str) -> float:
        if not self.stereo:
            raise DatasetError(f"{self.root} has no stereo baseline (generated without --stereo)")
        return float(self.calib(seq)["baseline"])

    def static_frames(self, seq: str) -> set[int]:
        return {int(x) for x in (self._dir(seq) / "static_frames.txt").read_text().split()}

    def timestamps(self, seq: str) -> np.ndarray:
        return np.loadtxt(self._dir(seq) / "timestamps.txt", ndmin=1)

    def scene_xml(self, seq: str) -> Path:
        """``scene.xml`` of a sequence: ``mujoco.MjModel.from_xml_path`` reloads its world."""
        return self._dir(seq) / "scene" / "scene.xml"
