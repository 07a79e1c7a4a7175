"""The registry of simdepth's shipped depth models: where their files are, their manifest,
and a model's name resolved to its checked file (:func:`model_path`, :func:`resolve`).

It imports nothing of the loaders, so the checkpoint reader, the estimator and the rig module
can all ask it; writing a model into it is ``depth.pretrained`` (``simdepth export-model``).
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from depth.networks.weights import CheckpointError

MODEL_DIR = Path(__file__).resolve().parent / "pretrained"
MANIFEST = "MANIFEST.json"
#: An environment variable naming another folder of models in place of the package's.
MODEL_DIR_VARIABLE = "SIMDEPTH_MODEL_DIR"


def models_folder(model_dir: str | os.PathLike[str] | None = None) -> Path:
    """``model_dir`` when given, else ``$SIMDEPTH_MODEL_DIR`` when set, else the package's."""
    if model_dir:
        return Path(model_dir)
    return Path(os.environ.get(MODEL_DIR_VARIABLE) or MODEL_DIR)


class PretrainedModelError(CheckpointError):
    """An unknown model name, or a shipped model file that is missing or damaged."""


def known_models(model_dir: Path | None = None) -> dict[str, dict]:
    """The manifest's entries: name -> ``{"file", "bytes", "sha256", "description", ...}``."""
    path = models_folder(model_dir) / MANIFEST
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as err:
        raise PretrainedModelError(
            f"{path} is not readable JSON ({err}); restore it with `git checkout -- {path}`"
        ) from None
    return dict(data.get("models", {}))


def looks_like_a_name(text: str) -> bool:
    """Whether ``text`` names a shipped model rather than a file (no separator, no weights
    suffix, and no such file)."""
    p = Path(text)
    return (
        os.sep not in text
        and "/" not in text
        and p.suffix not in (".pth", ".pt", ".ckpt")
        and not p.exists()
    )


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def model_path(name: str, model_dir: Path | None = None) -> Path:
    """The checked file of the shipped model ``name``.

    Raises ``PretrainedModelError`` for an unknown name (listing the known ones) and for a
    file whose size or SHA-256 is not the manifest's (saying how to restore it)."""
    models = known_models(model_dir)
    if name not in models:
        known = ", ".join(sorted(models)) or "none are shipped yet"
        raise PretrainedModelError(
            f"unknown depth model {name!r}: the shipped models are {known}; "
            "or give the path of a checkpoint file"
        )
    entry = models[name]
    path = models_folder(model_dir) / entry["file"]
    restore = (
        f"restore it with `git checkout -- {_shown(path)}` in a simdepth clone, or reinstall "
        "simdepth"
    )
    if not path.is_file():
        raise PretrainedModelError(f"the shipped model {name!r} is missing: {path}; {restore}")
    size = path.stat().st_size
    if size != entry["bytes"]:
        raise PretrainedModelError(
            f"the shipped model file {path} is damaged: {size} bytes where {entry['bytes']} "
            f"belong (truncated?); {restore}"
        )
    if _sha256(path) != entry["sha256"]:
        raise PretrainedModelError(
            f"the shipped model file {path} is damaged: its SHA-256 is not the manifest's; "
            f"{restore}"
        )
    return path


def _shown(path: Path) -> str:
    """``path`` relative to the current folder when it is below it."""
    try:
        return str(path.relative_to(Path.cwd()))
    except ValueError:
        return str(path)


def resolve(name_or_path: str | os.PathLike[str], model_dir: Path | None = None) -> Path:
    """A checkpoint path as given, or the checked file of a shipped model's name."""
    text = os.fspath(name_or_path)
    if looks_like_a_name(text):
        return model_path(text, model_dir)
    return Path(text)
