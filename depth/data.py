"""Training data: frame triplets (and stereo partners) from generated or KITTI-raw datasets.

Each item is a dict of tensors::

    color[f]      (3, h, w) float in [0, 1], f in frame_ids (0 target, -1 / +1 sources, "s")
    color_aug[f]  the same images colour-jittered: what the networks see (never the losses)
    K             (3, 3) intrinsics in pixels at the training size (h, w)
    stereo_T      (4, 4) T_t->s of the stereo partner (when "s" is asked for)
    depth_gt      (H, W) exact depth in metres (simulated data, when with_depth)
    hint          (1, h, w) depth hint in metres of the target frame (when ``hints`` is set):
                  semi-global matching on its stereo pair at the training size, 0 = no match

Images are decoded and resized once: ``preload=True`` keeps the uint8 frames of the split in
memory (shared with data-loader workers by fork), so the training loop only indexes arrays.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from depth.geometry import resize_intrinsics
from depth.stereo import StereoConfig, sgbm_depth

FrameId = int | str
OTHER_SIDE = {"l": "r", "r": "l"}
"""The stereo partner of each camera: left ``l``, right ``r``."""


@dataclass(frozen=True)
class Entry:
    """One split line: a target frame of a sequence, seen by the left (``l``) or right camera."""

    sequence: str
    frame: int
    side: str


# ------------------------------------------------------------------------------------------
# Colour jitter and flip (Monodepth2's augmentation, on the network inputs only)


@dataclass(frozen=True)
class ColorJitter:
    """Brightness, contrast, saturation factors in ``[1 - x, 1 + x]`` and hue shift in
    ``[-hue, hue]`` (fraction of a turn), applied in that order with probability ``p``."""

    brightness: float = 0.2
    contrast: float = 0.2
    saturation: float = 0.2
    hue: float = 0.1
    p: float = 0.5

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float, float] | None:
        if rng.random() >= self.p:
            return None
        b, c, s = (
            rng.uniform(1 - x, 1 + x) for x in (self.brightness, self.contrast, self.saturation)
        )
        return b, c, s, rng.uniform(-self.hue, self.hue)


def _gray(img: torch.Tensor) -> torch.Tensor:
    return (0.299 * img[0] + 0.587 * img[1] + 0.114 * img[2]).unsqueeze(0)


def adjust_hue(img: torch.Tensor, shift: float) -> torch.Tensor:
    """Rotate the hue of an RGB image ``(3, H, W)`` in [0, 1] by ``shift`` turns (HSV)."""
    r, g, b = img
    maxc, _ = img.max(0)
    minc, _ = img.min(0)
    v = maxc
    delta = maxc - minc
    s = torch.where(maxc > 0, delta / maxc.clamp_min(1e-12), torch.zeros_like(maxc))
    d = delta.clamp_min(1e-12)
    rc, gc, bc = (maxc - r) / d, (maxc - g) / d, (maxc - b) / d
    h = torch.where(maxc == r, bc - gc, torch.where(maxc == g, 2.0 + rc - bc, 4.0 + gc - rc))
    h = torch.where(delta > 0, (h / 6.0) % 1.0, torch.zeros_like(h))
    h = (h + shift) % 1.0
    i = torch.floor(h * 6.0)
    f = h * 6.0 - i
    p, q, t = v * (1 - s), v * (1 - s * f), v * (1 - s * (1 - f))
    i = i.long() % 6
    out_r = torch.stack([v, q, p, p, t, v])
    out_g = torch.stack([t, v, v, q, p, p])
    out_b = torch.stack([p, p, t, v, v, q])
    idx = i.unsqueeze(0)
    return torch.stack([o.gather(0, idx)[0] for o in (out_r, out_g, out_b)])


def apply_color_jitter(
    img: torch.Tensor, params: tuple[float, float, float, float] | None
) -> torch.Tensor:
    """The jitter ``params`` (from :meth:`ColorJitter.sample`) applied to ``(3, H, W)``."""
    if params is None:
        return img
    b, c, s, h = params
    img = (img * b).clamp(0, 1)
    img = ((img - _gray(img).mean()) * c + _gray(img).mean()).clamp(0, 1)
    gray = _gray(img)
    img = ((img - gray) * s + gray).clamp(0, 1)
    return adjust_hue(img, h).clamp(0, 1) if h else img


def flip_intrinsics(K: np.ndarray, width: int) -> np.ndarray:
    """``K`` of the horizontally mirrored image: ``x -> W - 1 - x``."""
    out = K.copy()
    out[0, 2] = width - 1 - K[0, 2]
    return out


def stereo_transform(side: str, baseline: float, flipped: bool) -> np.ndarray:
    """``T_t->s`` from the target camera to its rectified stereo partner.

    The right camera sits at +x = baseline in the left camera's frame (docs/conventions.md), so
    left->right maps x to x - b, right->left to x + b. A horizontal flip mirrors x, which swaps
    the sign (the flipped left image looks like a right image)."""
    sign = -1.0 if side == "l" else 1.0
    if flipped:
        sign = -sign
    T = np.eye(4)
    T[0, 3] = sign * baseline
    return T


# ------------------------------------------------------------------------------------------
# Datasets


class TripletDataset(Dataset, ABC):
    """Base: ``entries`` of target frames, frames read by :meth:`load_rgb`.

    Subclasses provide ``load_rgb(seq, frame, side) -> uint8 (H, W, 3)``, ``raw_K(seq)``
    (at the stored image size), ``raw_size(seq) -> (H, W)``, ``baseline(seq)`` and, for
    ground truth, ``load_depth(seq, frame, side)``."""

    def __init__(
        self,
        entries: list[Entry],
        height: int,
        width: int,
        frame_ids: tuple[FrameId, ...] = (0, -1, 1),
        train: bool = True,
        with_depth: bool = False,
        jitter: ColorJitter | None = ColorJitter(),
        flip_p: float = 0.5,
        seed: int = 0,
        hints: StereoConfig | None = None,
    ) -> None:
        if not entries:
            raise ValueError("the split is empty")
        self.entries, self.height, self.width = entries, int(height), int(width)
        self.frame_ids = tuple(frame_ids)
        self.train, self.with_depth = train, with_depth
        self.jitter = jitter if train else None
        self.flip_p = flip_p if train else 0.0
        self.seed, self.epoch = int(seed), 0
        self.hints = hints
        self._cache: dict[tuple[str, int, str], np.ndarray] = {}
        self._hint_cache: dict[tuple[str, int, str], np.ndarray] = {}

    # -- subclass interface
    @abstractmethod
    def load_rgb(self, seq: str, frame: int, side: str) -> np.ndarray:
        """uint8 ``(H, W, 3)`` at the stored size."""

    @abstractmethod
    def raw_K(self, seq: str) -> np.ndarray:
        """``K`` at the stored image size."""

    @abstractmethod
    def raw_size(self, seq: str) -> tuple[int, int]:
        """Stored image size ``(H, W)``."""

    @abstractmethod
    def baseline(self, seq: str) -> float:
        """Stereo baseline in metres."""

    @abstractmethod
    def paths(self, key: tuple[str, int, str]) -> list:
        """Files an item of ``key`` reads (checked at start-up)."""

    def load_depth(self, seq: str, frame: int, side: str) -> np.ndarray:
        raise TypeError(
            f"{type(self).__name__} has no ground-truth depth (with_depth=True needs one)"
        )

    # -- frames
    def train_K(self, seq: str) -> np.ndarray:
        """``K`` of sequence ``seq`` at the training size (unflipped)."""
        return resize_intrinsics(self.raw_K(seq), self.raw_size(seq), (self.height, self.width))

    def hint(self, e: Entry) -> np.ndarray:
        """The depth hint ``(h, w)`` float32 metres of target ``e``, unflipped (from the cache
        when preloaded): :func:`depth.stereo.sgbm_depth` on the target and its stereo partner
        at the training size. A right-camera target has its partner on the left: the mirrored
        pair puts it on the right, and the result is mirrored back."""
        key = (e.sequence, e.frame, e.side)
        cached = self._hint_cache.get(key)
        if cached is not None:
            return cached
        target = self.frame(key)
        partner = self.frame((e.sequence, e.frame, OTHER_SIDE[e.side]))
        fx, b = float(self.train_K(e.sequence)[0, 0]), self.baseline(e.sequence)
        if e.side == "l":
            return sgbm_depth(target, partner, fx, b, config=self.hints)
        mirrored = sgbm_depth(target[:, ::-1], partner[:, ::-1], fx, b, config=self.hints)
        return np.ascontiguousarray(mirrored[:, ::-1])

    def _sources(self, e: Entry) -> list[tuple[FrameId, tuple[str, int, str]]]:
        other = OTHER_SIDE[e.side]
        out = []
        for f in self.frame_ids:
            out.append(
                (
                    f,
                    (e.sequence, e.frame, other)
                    if f == "s"
                    else (e.sequence, e.frame + int(f), e.side),
                )
            )
        return out

    def frame(self, key: tuple[str, int, str]) -> np.ndarray:
        """uint8 ``(h, w, 3)`` at the training size (from the cache when preloaded)."""
        img = self._cache.get(key)
        if img is None:
            img = self.load_rgb(*key)
            if img.shape[:2] != (self.height, self.width):
                img = cv2.resize(img, (self.width, self.height), interpolation=cv2.INTER_AREA)
        return img

    def preload(self, progress: bool = True) -> None:
        """Decode and resize every frame the split needs, once, into memory; with ``hints``,
        match every target's hint once too (they depend on the frames only, not on the
        epoch's flips)."""
        from tqdm import tqdm

        keys = sorted({k for e in self.entries for _, k in self._sources(e)})
        for key in tqdm(
            keys, desc="preload frames", unit="frame", disable=not progress, leave=False
        ):
            if key not in self._cache:
                self._cache[key] = self.frame(key)
        if self.hints is None:
            return
        for e in tqdm(self.entries, desc="preload hints", unit="frame", disable=not progress,
                      leave=False):  # fmt: skip
            key = (e.sequence, e.frame, e.side)
            if key not in self._hint_cache:
                self._hint_cache[key] = self.hint(e)

    def set_epoch(self, epoch: int) -> None:
        """Per-epoch augmentation stream (items stay a pure function of seed, epoch, index)."""
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.entries)

    def __getitem__(self, index: int) -> dict:
        e = self.entries[index]
        rng = np.random.default_rng([self.seed, self.epoch, index])
        flipped = rng.random() < self.flip_p
        jitter = self.jitter.sample(rng) if self.jitter is not None else None
        K = self.train_K(e.sequence)
        hint = self.hint(e) if self.hints is not None else None
        if flipped:
            K = flip_intrinsics(K, self.width)
        item: dict = {"color": {}, "color_aug": {}, "index": index}
        for f, key in self._sources(e):
            img = self.frame(key)
            if flipped:
                img = img[:, ::-1]
            t = torch.from_numpy(np.ascontiguousarray(img)).permute(2, 0, 1).float() / 255.0
            item["color"][f] = t
            item["color_aug"][f] = apply_color_jitter(t, jitter)
        item["K"] = torch.from_numpy(K).float()
        if "s" in self.frame_ids:
            item["stereo_T"] = torch.from_numpy(
                stereo_transform(e.side, self.baseline(e.sequence), flipped)
            ).float()
        if hint is not None:
            hint = hint[:, ::-1] if flipped else hint
            item["hint"] = torch.from_numpy(np.ascontiguousarray(hint))[None]
        if self.with_depth:
            depth = self.load_depth(e.sequence, e.frame, e.side)
            item["depth_gt"] = torch.from_numpy(
                np.ascontiguousarray(depth[:, ::-1] if flipped else depth)
            )
        return item


class SimTripletDataset(TripletDataset):
    """Triplets from a dataset written by ``simdepth generate`` (its ``splits/<split>_files.txt``)."""

    def __init__(self, root: str | Path, split: str, height: int, width: int, **kw) -> None:
        from depth.readers.sim import SimDataset

        self.ds = SimDataset(root)
        entries = [Entry(*e) for e in self.ds.split(split)]
        if "s" in kw.get("frame_ids", ()) and not self.ds.stereo:
            raise ValueError(
                f"{root} has no right camera: generate it with --stereo for MS or S training"
            )
        super().__init__(entries, height, width, **kw)
        check_files(self)

    def load_rgb(self, seq, frame, side):
        return self.ds.rgb(seq, frame, side)

    def load_depth(self, seq, frame, side):
        return self.ds.depth(seq, frame, side)

    def raw_K(self, seq):
        return self.ds.intrinsics(seq)

    def raw_size(self, seq):
        return self.ds.height, self.ds.width

    def baseline(self, seq):
        return self.ds.baseline(seq)

    def paths(self, key):
        seq, frame, side = key
        return [self.ds.image_path(seq, frame, side)] + (
            [self.ds.depth_path(seq, frame, side)] if self.with_depth else []
        )


class KittiTripletDataset(TripletDataset):
    """Triplets from the KITTI raw layout ``<date>/<drive>_sync/image_0{2,3}/data/*.png|jpg``
    with Monodepth2 split files (``<date>/<drive>_sync <frame> l|r``); K and the stereo
    baseline come from each date's ``calib_cam_to_cam.txt``."""

    def __init__(
        self,
        root: str | Path,
        split_file: str | Path,
        height: int,
        width: int,
        ext: str = "png",
        **kw,
    ) -> None:
        self.root, self.ext = Path(root), ext
        lines = Path(split_file).read_text().split("\n")
        entries = []
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            parts = line.split()
            if len(parts) != 3 or parts[2] not in ("l", "r"):
                raise ValueError(
                    f"{split_file}:{n}: expected '<date>/<drive>_sync <frame> l|r', got {line!r}"
                )
            entries.append(Entry(parts[0], int(parts[1]), parts[2]))
        self._calib: dict[str, tuple[np.ndarray, float, tuple[int, int]]] = {}
        super().__init__(entries, height, width, **kw)
        check_files(self)

    def _image_path(self, seq, frame, side) -> Path:
        cam = "02" if side == "l" else "03"
        return self.root / seq / f"image_{cam}" / "data" / f"{frame:010d}.{self.ext}"

    def _calibration(self, seq):
        if seq not in self._calib:
            from depth.readers.kitti import read_kitti_calib

            date = seq.split("/")[0]
            c = read_kitti_calib(self.root / date, cam=2)
            self._calib[seq] = (np.asarray(c.K, dtype=np.float64), float(c.baseline), c.image_hw)
        return self._calib[seq]

    def load_rgb(self, seq, frame, side):
        from simdepth.io import read_rgb

        return read_rgb(self._image_path(seq, frame, side))

    def raw_K(self, seq):
        return self._calibration(seq)[0]

    def raw_size(self, seq):
        return self._calibration(seq)[2]

    def baseline(self, seq):
        return self._calibration(seq)[1]

    def paths(self, key):
        return [self._image_path(*key)]


def check_files(ds: TripletDataset, limit: int = 10) -> None:
    """Fail at start-up, listing missing files, if the split names frames that do not exist."""
    missing = []
    for e in ds.entries:
        for _, key in ds._sources(e):
            for p in ds.paths(key):
                if not Path(p).exists():
                    missing.append(str(p))
    if missing:
        shown = "\n  ".join(sorted(set(missing))[:limit])
        more = len(set(missing)) - limit
        raise FileNotFoundError(
            f"the split names {len(set(missing))} missing files:\n  {shown}"
            + (f"\n  ... and {more} more" if more > 0 else "")
        )


def collate(items: list[dict]) -> dict:
    """Stack a list of items into a batch (nested ``color`` dicts included)."""
    out: dict = {}
    for key in items[0]:
        if isinstance(items[0][key], dict):
            out[key] = {f: torch.stack([it[key][f] for it in items]) for f in items[0][key]}
        elif torch.is_tensor(items[0][key]):
            out[key] = torch.stack([it[key] for it in items])
        else:
            out[key] = torch.tensor([it[key] for it in items])
    return out


def steps_per_epoch(n_items: int, batch_size: int, world_size: int = 1) -> int:
    return max(1, math.floor(n_items / (batch_size * world_size)))
