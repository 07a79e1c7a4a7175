"""simdepth's own trained depth models, shipped with the package and loadable by name.

>>> from depth import DepthEstimator
>>> est = DepthEstimator.from_pretrained("indoor")      # or from_checkpoint("indoor")

A shipped model is a checkpoint of the DepthNet alone with its weights stored in 8 bits (its
convolution weights quantized per output channel, everything else in half precision), in
``depth/pretrained/`` (the usual layout, so every loader reads it), listed in
``depth/pretrained/MANIFEST.json`` with its size and SHA-256. Both are checked before a model
is loaded, so a damaged or truncated file is named together with the way to restore it rather
than failing deep inside ``torch.load``. Wherever simdepth takes a checkpoint path it also
takes a model name: a string without a path separator or a ``.pth`` / ``.pt`` suffix that is
not an existing file.

``simdepth export-model --checkpoint RUN/best.pth --name NAME`` writes such a file from a
training run and records it in the manifest, with the camera rig it learnt on (``rig``:
``depth.rig.Rig`` as plain data, read from the training data's calib.json), which
``DepthEstimator.rig`` gives back and the predicted-depth wrappers and ``eval-depth`` compare
with the camera they are given.
"""

from __future__ import annotations

import json
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from depth.registry import (  # noqa: F401  (the registry's names, as imported from here)
    MANIFEST,
    MODEL_DIR,
    MODEL_DIR_VARIABLE,
    PretrainedModelError,
    _sha256,
    _shown,
    known_models,
    looks_like_a_name,
    model_path,
    models_folder,
    resolve,
)

if TYPE_CHECKING:
    from depth.rig import Rig


def _write_json_atomic(path: Path, data: dict) -> None:
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, sort_keys=True)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def export_model(
    checkpoint: str | os.PathLike[str],
    name: str,
    model_dir: Path | None = None,
    description: str = "",
    storage: str = "int8",
    calibrate: str | os.PathLike[str] | None = None,
    rig: Rig | None = None,
) -> Path:
    """Write ``model_dir/{name}.pth`` from a training checkpoint (the DepthNet only, with the
    checkpoint's metadata, training config, step and validation numbers) and record it in the
    manifest. Returns the file.

    ``storage`` is how the weights are written (``depth.checkpoint.STORAGES``): ``int8``, the
    default, keeps a ResNet18 DepthNet with the full-scale branch and the grid decoder at about
    18 MB (its convolution weights quantized per output channel, the rest in half precision);
    ``float16`` makes it 36 MB. Refuses to replace a file the manifest does not list (simdepth
    did not write it).

    ``calibrate``: a generated dataset whose ``val`` split gives one metres-per-unit factor
    (:func:`depth.evaluation.calibrate_scale`, median over its images of the median true /
    predicted depth), multiplied into the file's ``depth_scale`` and recorded in the
    manifest: for a model whose own scale is not the world's (an M model, or an MS one whose
    stereo term has not yet anchored it).

    ``rig``: the camera rig the model learnt on; None takes the checkpoint's own ``rig``
    entry, else reads it from the training data (``depth.rig.training_rig``: the
    ``calib.json`` of the training split's sequences of the config's ``--data``). It is
    written into the file and the manifest entry (``"rig"``); when it cannot be found the
    entry says why under ``"rig_unknown"`` and the model warns about no camera."""
    from depth.checkpoint import STORAGES, load_checkpoint, save_checkpoint
    from depth.rig import Rig, RigError, training_rig

    if storage not in STORAGES:
        raise PretrainedModelError(f"storage must be one of {', '.join(STORAGES)}, got {storage!r}")

    if not name.isidentifier():
        raise PretrainedModelError(f"a model name is a Python identifier, got {name!r}")
    model_dir = models_folder(model_dir)
    model_dir.mkdir(parents=True, exist_ok=True)
    out = model_dir / f"{name}.pth"
    models = known_models(model_dir)
    if out.exists() and models.get(name, {}).get("file") != out.name:
        raise PretrainedModelError(
            f"{out} exists and is not a model simdepth exported; move it away or pick another name"
        )
    ck = load_checkpoint(checkpoint)
    net = ck.build_depth_net()
    m = ck.meta
    factor = 1.0
    if calibrate:
        from depth.estimator import DepthEstimator
        from depth.evaluation import calibrate_scale

        factor = calibrate_scale(DepthEstimator(net, m, fast=False), calibrate)
    rig_unknown = ""
    if rig is None and isinstance(ck.extra.get("rig"), dict):
        try:
            rig = Rig.from_dict(ck.extra["rig"])
        except RigError as err:
            rig_unknown = f"the checkpoint's rig entry is unreadable ({err})"
    if rig is None and not rig_unknown:
        rig, rig_unknown = training_rig(m.config, m.height, m.width)
    if rig is not None:
        rig = rig.resized(m.height, m.width)
    extra = {k: ck.extra[k] for k in ("step", "val") if k in ck.extra}
    if rig is not None:
        extra["rig"] = rig.to_dict()
    save_checkpoint(
        out, net, height=m.height, width=m.width, use_stereo=m.use_stereo,
        min_depth=m.min_depth, max_depth=m.max_depth, depth_scale=m.depth_scale * factor,
        config=m.config, extra=extra, storage=storage,
    )  # fmt: skip
    models[name] = {
        "file": out.name,
        "storage": storage,
        "bytes": out.stat().st_size,
        "sha256": _sha256(out),
        "description": description,
        "scale": m.scale,
        "input_size": [m.width, m.height],
        "source": str(checkpoint),
    }
    if calibrate:
        models[name]["calibration"] = {"data": str(calibrate), "split": "val", "factor": factor}
    if rig is not None:
        models[name]["rig"] = rig.to_dict()
    else:
        models[name]["rig_unknown"] = rig_unknown
    _write_json_atomic(model_dir / MANIFEST, {"models": models})
    return out


# ------------------------------------------------------------------------------------------
# CLI: simdepth export-model


@dataclass
class ExportModelOptions:
    """The options of ``simdepth export-model``."""

    checkpoint: str | None = None
    """a training run's checkpoint (best.pth)"""
    name: str | None = None
    """the model's name, e.g. street or indoor"""
    description: str = ""
    """one line for the manifest"""
    model_dir: str | None = None
    """where shipped models live (default: $SIMDEPTH_MODEL_DIR, else the package's
    depth/pretrained)"""
    storage: str = field(default="int8", metadata={"choices": ("int8", "float16", "float32")})
    """how the weights are stored (int8: convolution weights per output channel, 18 MB for the
    BDEdepth ResNet18 DepthNet; float16: 36 MB)"""
    calibrate: str = ""
    """a generated dataset whose val split calibrates a metres-per-unit factor into the file
    (for a model whose own scale is not the world's)"""
    list: bool = False
    """list the shipped models and stop"""


def add_arguments(p) -> None:
    from simdepth.options import add_dataclass_arguments

    add_dataclass_arguments(p, ExportModelOptions)


def _rig_line(entry: dict) -> str:
    """The camera rig a manifest entry records, on one line (or why none is recorded)."""
    if "rig" not in entry:
        return f"not recorded ({entry.get('rig_unknown', 'unknown')})"
    from depth.rig import Rig

    return Rig.from_dict(entry["rig"]).describe()


def run(args) -> int:
    from simdepth.errors import UserError

    model_dir = Path(args.model_dir) if args.model_dir else None
    if args.list:
        models = known_models(model_dir)
        if not models:
            print("no shipped depth models")
        for name, e in sorted(models.items()):
            print(
                f"{name:10s} {e['bytes'] / 2**20:6.1f} MB  {e['scale']:8s} "
                f"{e['input_size'][0]}x{e['input_size'][1]}  {e.get('description', '')}"
            )
            print(" " * 12 + "rig: " + _rig_line(e))
        return 0
    if not args.checkpoint or not args.name:
        raise UserError("give --checkpoint and --name (or --list)")
    out = export_model(
        args.checkpoint, args.name, model_dir, args.description, args.storage,
        args.calibrate or None,
    )  # fmt: skip
    print(f"wrote {out} ({out.stat().st_size / 2**20:.1f} MB); load it as {args.name!r}")
    entry = known_models(model_dir).get(args.name, {})
    if "rig" in entry:
        source = entry["rig"].get("source", "")
        print(f"camera rig it learnt on: {_rig_line(entry)} (from {source})")
    else:
        print(
            f"no camera rig recorded: {entry.get('rig_unknown', 'unknown')}; the model will not "
            "warn when it is given another camera's frames"
        )
    return 0
