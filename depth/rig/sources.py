"""Where rigs come from: a generated dataset's ``calib.json`` files, a training run's data,
and a checkpoint file (or the manifest of the shipped models beside it)."""

from __future__ import annotations

import functools
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from depth.rig.camera_rig import Rig, RigError


def dataset_rig(root: str | os.PathLike[str], split: str | None = None) -> Rig:
    """The rig of a generated (or recorded) dataset: every sequence's ``calib.json``, or
    only those of ``split`` (``splits/<split>_files.txt``) when given and present, merged
    (:func:`merge_rigs`). Raises :class:`RigError` when there is none."""
    root = Path(root)
    seq_root = root / "sequences"
    if not root.exists():
        raise RigError(f"{root}: no such folder")
    if not seq_root.is_dir():
        raise RigError(f"{root} has no sequences/ folder (not a simdepth dataset)")
    names = sorted(p.name for p in seq_root.iterdir() if (p / "calib.json").is_file())
    if split:
        split_path = root / "splits" / f"{split}_files.txt"
        if split_path.is_file():
            wanted = {line.split()[0] for line in split_path.read_text().splitlines() if line}
            names = [n for n in names if n in wanted] or names
    if not names:
        raise RigError(f"{root}: no sequences/<seq>/calib.json to read the rig from")
    calibs = []
    for n in names:
        path = seq_root / n / "calib.json"
        try:
            calibs.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, json.JSONDecodeError) as err:
            raise RigError(f"{path} is not readable JSON ({err})") from None
    return Rig.from_calibs(calibs, source=str(root))


@functools.lru_cache(maxsize=8)
def _cached_dataset_rig(root: str, split: str | None, mtime: float) -> Rig:
    return dataset_rig(root, split)


def training_rig(config: Mapping[str, Any], height: int, width: int) -> tuple[Rig | None, str]:
    """The rig of a training run's data, from its config (``TrainConfig`` as plain data:
    ``dataset``, ``data``, ``train_split``), with intrinsics at the network's ``height`` x
    ``width``. Returns ``(rig, "")``, or ``(None, why it is unknown)``."""
    data = config.get("data")
    if not data:
        return None, "the checkpoint's training config names no --data"
    if config.get("dataset", "sim") != "sim":
        return None, (
            f"the training data {data} is a {config.get('dataset')} dataset; only generated "
            "(sim) datasets record their rig in calib.json"
        )
    split = config.get("train_split") or None
    try:
        seq = Path(data) / "sequences"
        rig = _cached_dataset_rig(str(data), split, seq.stat().st_mtime if seq.exists() else 0)
    except (RigError, OSError) as err:
        return None, f"the training data's calib.json cannot be read: {err}"
    return rig.resized(int(height), int(width)), ""


def checkpoint_rig(path: Path, extra: Mapping[str, Any]) -> Rig | None:
    """The rig a checkpoint file records (its ``rig`` entry), else the one the manifest
    beside it records for it (a shipped model, ``depth.pretrained``), else None."""
    raw = extra.get("rig")
    if isinstance(raw, Mapping):
        try:
            return Rig.from_dict(raw)
        except RigError:
            raw = None  # a malformed entry in the file: the manifest's, if any, stands instead
    from depth.registry import MANIFEST

    manifest = Path(path).parent / MANIFEST
    if not manifest.is_file():
        return None
    try:
        models = json.loads(manifest.read_text(encoding="utf-8")).get("models", {})
    except (OSError, json.JSONDecodeError, AttributeError):
        return None
    for entry in models.values():
        if isinstance(entry, Mapping) and entry.get("file") == Path(path).name:
            raw = entry.get("rig")
            if isinstance(raw, Mapping):
                try:
                    return Rig.from_dict(raw)
                except RigError:
                    return None
    return None
