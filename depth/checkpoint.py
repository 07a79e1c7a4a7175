"""Checkpoints: one file, one dict, in the layout of the released BDEdepth files.

File layout (``torch.save`` of a plain dict; loaded with ``weights_only=True``)::

    encoder       state dict of the DepthNet encoder   (released names, see below)
    depth         state dict of the DepthNet decoder   (released names)
    pose_encoder  state dict of the PoseNet encoder    (optional; absent for stereo-only runs)
    pose          state dict of the PoseNet decoder    (optional)
    height, width int: the training (and inference) input size
    use_stereo    bool: trained with stereo pairs, so depth has a metric scale
    meta          our metadata (absent from the released files):
                  version, backbone, decoder, full_scale, scales, columns, min_depth,
                  max_depth, scale ("metric" | "relative"), depth_scale, pose_predictions,
                  config (the training config, plain data)
    quantized     optional, for files stored with ``storage="int8"``: per state dict, the
                  per-output-channel scales of the tensors stored as int8 (``weight = q *
                  scale``, broadcast over the channel axis 0); read back as float32
    ...           anything else (optimizer state, epoch, ...) is kept as ``extra``

A training run writes two kinds of file with ``save_checkpoint``: ``last.pth`` adds what an
exact ``--resume`` needs (``optimizer``, ``step``, ``epoch``, ``best_abs_rel``, ``val``), and
``best.pth``, like any file meant for inference, adds only ``step`` and ``val``: the AdamW
moments are twice the size of the networks and are of no use without the run. Both load alike
here; only ``--resume`` tells them apart (it refuses a file without ``optimizer``).

Released names: the encoder trunk under ``encoder.``; the full-scale branch ``conv1`` /
``bn1`` (ResNet) or ``context_conv`` / ``context_bn`` (HRNet); the grid decoder's modules
``decoder.{idx}`` numbered as ``GridDecoder.released_prefixes`` explains; the PoseNet as
Monodepth2's (``encoder.``, ``net.{0..3}``). Our modules have readable names; each one lists
its prefix map (``released_prefixes``) and the conversion below goes both ways.
"""

from __future__ import annotations

import logging
import os
import tempfile
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, is_dataclass
from pathlib import Path
from typing import Any

import torch
from torch import nn

from depth.networks.depth_net import DepthNet, DepthNetConfig, depth_net_from_config
from depth.networks.pose_net import PoseNet
from depth.networks.weights import CheckpointError, check_state, read_weights_file, rename_keys

log = logging.getLogger(__name__)

CHECKPOINT_VERSION = 1
# Released stereo-trained (MS) models assume a stereo baseline of 0.1 units; KITTI's is 0.54 m,
# so their depth in metres is 5.4 times the network's (Monodepth2, BDEdepth's evaluation).
KITTI_STEREO_SCALE = 5.4
_STATE_KEYS = ("encoder", "depth", "pose_encoder", "pose")
_RESERVED = (*_STATE_KEYS, "height", "width", "use_stereo", "meta", "quantized")
#: How ``save_checkpoint`` stores floating-point weights.
STORAGES = ("float32", "float16", "int8")
# Tensors at least this large, with two or more dimensions (convolution and linear weights),
# are the ones int8 storage quantizes; biases, batch-norm statistics and the like stay float16.
_QUANTIZE_MIN_NUMEL = 1024

__all__ = [
    "CHECKPOINT_VERSION",
    "STORAGES",
    "Checkpoint",
    "CheckpointError",
    "CheckpointMeta",
    "from_released",
    "load_checkpoint",
    "load_depth_net",
    "load_released",
    "save_checkpoint",
    "to_released",
]


# --------------------------------------------------------------------------------------------
# Name conversion


def to_released(module: nn.Module, state: Mapping[str, torch.Tensor] | None = None) -> dict:
    """State dict of ``module`` (or ``state``, in our names) renamed to the released layout.
    ``module`` is an encoder, a decoder, a ``PoseDecoder`` or a ``ResNetEncoder``."""
    state = module.state_dict() if state is None else state
    return rename_keys(state, module.released_prefixes())


def from_released(module: nn.Module, state: Mapping[str, torch.Tensor]) -> dict:
    """A released-layout state dict renamed to ``module``'s names (the inverse of
    ``to_released``)."""
    inverse = {v: k for k, v in module.released_prefixes().items()}
    return rename_keys(state, inverse)


def load_released(module: nn.Module, state: Mapping[str, torch.Tensor], what: str) -> list[str]:
    """Strictly load a released-layout state dict into ``module``.

    Every parameter and buffer must be present with its shape; keys the released files carry
    that no network uses (torchvision's classifier ``encoder.fc``) are ignored and returned.
    Errors name the offending keys in the file's (released) names."""
    expected = to_released(module)
    ignored = check_state(expected, state, what, module.released_ignored_prefixes)
    kept = {k: v for k, v in state.items() if k not in ignored}
    ours = from_released(module, kept)
    module.load_state_dict({k: ours.get(k, v) for k, v in module.state_dict().items()}, strict=True)
    return ignored


# --------------------------------------------------------------------------------------------
# Metadata


@dataclass(frozen=True)
class CheckpointMeta:
    """What a checkpoint says about its networks and how to read their output."""

    net: DepthNetConfig
    """Architecture of the DepthNet."""
    height: int
    """Input height the network was trained at."""
    width: int
    """Input width the network was trained at."""
    use_stereo: bool
    """Trained with stereo pairs (known baseline): depth is metric."""
    min_depth: float = 0.1
    """Depth of disparity 1 (``disp_to_depth``), in network units."""
    max_depth: float = 100.0
    """Depth of disparity 0, in network units."""
    depth_scale: float = 1.0
    """Metres per network depth unit (5.4 for released KITTI stereo models)."""
    pose_predictions: int = 1
    """6-vectors per PoseNet output (2 in the released files; the first is used)."""
    config: dict = field(default_factory=dict)
    """The training config, as plain data."""
    version: int = CHECKPOINT_VERSION
    """Checkpoint format version."""
    released: bool = False
    """True for a BDEdepth file without our metadata (architecture inferred from its keys)."""

    @property
    def scale(self) -> str:
        """``"metric"`` (stereo-trained) or ``"relative"`` (monocular: known up to scale;
        evaluation uses median scaling)."""
        return "metric" if self.use_stereo else "relative"

    def to_file_dict(self) -> dict:
        return {
            "version": self.version,
            **self.net.to_dict(),
            "min_depth": self.min_depth,
            "max_depth": self.max_depth,
            "scale": self.scale,
            "depth_scale": self.depth_scale,
            "pose_predictions": self.pose_predictions,
            "config": self.config,
        }


def _meta_from_file(raw: Mapping[str, Any], path: Path) -> CheckpointMeta:
    size = _size_fields(raw, path)
    meta = raw.get("meta")
    if meta is None:
        return _infer_released_meta(raw, size, path)
    if not isinstance(meta, Mapping):
        raise CheckpointError(f"{path}: 'meta' is not a dict")
    version = meta.get("version")
    if not isinstance(version, int) or version > CHECKPOINT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {version!r}; "
            f"this code reads versions up to {CHECKPOINT_VERSION}"
        )
    try:
        net = DepthNetConfig(
            backbone=meta["backbone"],
            decoder=meta["decoder"],
            full_scale=bool(meta["full_scale"]),
            scales=tuple(meta["scales"]),
            columns=int(meta.get("columns", 3)),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"{path}: bad network description in 'meta': {err}") from None
    return CheckpointMeta(
        net=net,
        **size,
        min_depth=float(meta.get("min_depth", 0.1)),
        max_depth=float(meta.get("max_depth", 100.0)),
        depth_scale=float(meta.get("depth_scale", 1.0)),
        pose_predictions=int(meta.get("pose_predictions", 1)),
        config=dict(meta.get("config", {})),
        version=version,
    )


def _size_fields(raw: Mapping[str, Any], path: Path) -> dict:
    # Monodepth2 kept these inside the encoder's state dict; BDEdepth at the top level.
    src = raw if "height" in raw else raw.get("encoder", {})
    try:
        height, width = int(src["height"]), int(src["width"])
        use_stereo = bool(src.get("use_stereo", False))
    except (KeyError, TypeError, ValueError):
        raise CheckpointError(f"{path}: no 'height' / 'width' (the training input size)") from None
    if height < 32 or width < 32:
        raise CheckpointError(f"{path}: implausible training size {height}x{width}")
    return {"height": height, "width": width, "use_stereo": use_stereo}


def _infer_released_meta(raw: Mapping[str, Any], size: dict, path: Path) -> CheckpointMeta:
    """Architecture of a released BDEdepth (or Monodepth2-layout) file, from its key names."""
    enc, dec = raw["encoder"], raw["depth"]
    if any(k.startswith("encoder.stage2.") for k in enc):
        backbone, full_scale = "hrnet18", "context_conv.weight" in enc
    elif "encoder.layer1.0.conv1.weight" in enc:
        backbone, full_scale = "resnet18", "conv1.weight" in enc
    else:
        raise CheckpointError(
            f"{path}: cannot tell the encoder (neither ResNet18 nor HRNet18 keys)"
        )
    if "decoder.0.0.weight" in dec:
        net = DepthNetConfig(backbone, "grid", full_scale)  # type: ignore[arg-type]
    elif "decoder.0.conv.conv.weight" in dec:
        heads = sum(
            1 for k in dec if k.endswith(".conv.weight") and not k.endswith("conv.conv.weight")
        )
        net = DepthNetConfig(backbone, "unet", full_scale, tuple(range(max(heads, 1))))  # type: ignore[arg-type]
    else:
        raise CheckpointError(f"{path}: cannot tell the decoder (neither grid nor U-Net keys)")
    pose = raw.get("pose") or {}
    out_w = pose.get("net.3.weight")
    predictions = int(out_w.shape[0]) // 6 if isinstance(out_w, torch.Tensor) else 1
    return CheckpointMeta(
        net=net,
        **size,
        depth_scale=KITTI_STEREO_SCALE if size["use_stereo"] else 1.0,
        pose_predictions=max(predictions, 1),
        released=True,
    )


# --------------------------------------------------------------------------------------------
# Reading


@dataclass
class Checkpoint:
    """A checkpoint read from disk: metadata, released-layout state dicts, and the rest."""

    path: Path
    meta: CheckpointMeta
    states: dict[str, dict[str, torch.Tensor]]
    """``encoder``, ``depth`` and, when present, ``pose_encoder`` and ``pose``."""
    extra: dict[str, Any]
    """Top-level entries the networks do not use (optimizer state, epoch, ...)."""
    ignored: dict[str, list[str]] = field(default_factory=dict)
    """Per state dict, the keys no network uses (filled when networks are built)."""

    def build_depth_net(self, backbone: str | None = None) -> DepthNet:
        """The DepthNet with its weights, in eval mode. ``backbone``, when given, must match."""
        if backbone is not None and backbone != self.meta.net.backbone:
            raise CheckpointError(
                f"{self.path} holds a {self.meta.net.backbone} DepthNet, not {backbone}"
            )
        net = depth_net_from_config(self.meta.net)
        self.ignored["encoder"] = load_released(net.encoder, self.states["encoder"], "encoder")
        self.ignored["depth"] = load_released(net.decoder, self.states["depth"], "depth decoder")
        return net.eval()

    def build_pose_net(self) -> PoseNet | None:
        """The PoseNet with its weights (eval mode), or None if the file has none."""
        if "pose_encoder" not in self.states or "pose" not in self.states:
            return None
        net = PoseNet(predictions=self.meta.pose_predictions)
        self.ignored["pose_encoder"] = load_released(
            net.encoder, self.states["pose_encoder"], "pose encoder"
        )
        self.ignored["pose"] = load_released(net.decoder, self.states["pose"], "pose decoder")
        return net.eval()


def load_checkpoint(
    path: str | os.PathLike[str], map_location: str | torch.device = "cpu"
) -> Checkpoint:
    """Read a checkpoint (ours or a released BDEdepth file) without building networks.

    Never runs code from the file (``weights_only=True``); ``map_location`` is always passed,
    so CUDA-saved files load on a CPU-only machine. ``path`` may also be the name of a
    shipped model (``depth.pretrained``), whose file is checked first."""
    from depth.registry import resolve

    p = resolve(path)
    raw = read_weights_file(p, map_location)
    if not isinstance(raw, Mapping):
        raise CheckpointError(f"{p}: a checkpoint is a dict, found {type(raw).__name__}")
    for key in ("encoder", "depth"):
        if not isinstance(raw.get(key), Mapping):
            raise CheckpointError(f"{p}: no '{key}' state dict; is this a DepthNet checkpoint?")
    meta = _meta_from_file(raw, p)
    states: dict[str, dict[str, torch.Tensor]] = {}
    for key in _STATE_KEYS:
        if isinstance(raw.get(key), Mapping):
            # Monodepth2-style files keep height/width/use_stereo among the encoder's tensors.
            states[key] = {k: v for k, v in raw[key].items() if isinstance(v, torch.Tensor)}
    if isinstance(raw.get("quantized"), Mapping):
        states = _dequantized(states, raw["quantized"], p)
    extra = {k: v for k, v in raw.items() if k not in _RESERVED}
    if extra:
        log.info("%s: entries not used for inference: %s", p, ", ".join(sorted(extra)))
    return Checkpoint(p, meta, states, extra)


def load_depth_net(
    path: str | os.PathLike[str],
    map_location: str | torch.device = "cpu",
    backbone: str | None = None,
) -> tuple[DepthNet, CheckpointMeta]:
    """The DepthNet of a checkpoint (eval mode, on ``map_location``) and its metadata."""
    ckpt = load_checkpoint(path, map_location)
    return ckpt.build_depth_net(backbone).to(map_location), ckpt.meta


# --------------------------------------------------------------------------------------------
# Writing


def _plain(value: Any, where: str) -> Any:
    """``value`` as plain data (what ``weights_only`` loading accepts); dataclasses become
    dicts, paths strings; anything else non-plain is an error naming where it sits."""
    if is_dataclass(value) and not isinstance(value, type):
        return _plain(asdict(value), where)
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if value is None or isinstance(value, bool | int | float | str | torch.Tensor):
        return value
    if isinstance(value, Mapping):
        out = {}
        for k, v in value.items():
            if not isinstance(k, str | int):
                raise TypeError(f"checkpoint entry {where} has a non-str/int key {k!r}")
            out[k] = _plain(v, f"{where}.{k}")
        return out
    if isinstance(value, list | tuple):
        return type(value)(_plain(v, f"{where}[{i}]") for i, v in enumerate(value))
    raise TypeError(
        f"checkpoint entry {where} is a {type(value).__name__}; checkpoints hold only tensors, "
        "numbers, strings and plain containers"
    )


def save_checkpoint(
    path: str | os.PathLike[str],
    depth_net: DepthNet,
    *,
    height: int,
    width: int,
    use_stereo: bool,
    pose_net: PoseNet | None = None,
    min_depth: float = 0.1,
    max_depth: float = 100.0,
    depth_scale: float = 1.0,
    config: Any = None,
    extra: Mapping[str, Any] | None = None,
    storage: str = "float32",
) -> Path:
    """Write a checkpoint atomically (a temporary file in the same folder, then
    ``os.replace``), state dicts in the released layout plus our ``meta``.

    ``config`` (a dataclass or dict) is stored as plain data; ``extra`` adds top-level entries
    (e.g. ``optimizer``, ``epoch``) that must not clash with the reserved ones. ``storage``
    (``STORAGES``) is how floating-point weights are written: as they are, in half precision,
    or ``int8``: convolution and linear weights quantized per output channel (symmetric, 127
    levels), everything else in half precision; loading gives float32 networks either way."""
    if storage not in STORAGES:
        raise ValueError(f"storage must be one of {STORAGES}, got {storage!r}")
    extra = dict(extra or {})
    clash = sorted(set(extra) & set(_RESERVED))
    if clash:
        raise ValueError(f"extra entries clash with reserved checkpoint keys: {clash}")
    meta = CheckpointMeta(
        net=depth_net.config,
        height=int(height),
        width=int(width),
        use_stereo=bool(use_stereo),
        min_depth=float(min_depth),
        max_depth=float(max_depth),
        depth_scale=float(depth_scale),
        pose_predictions=pose_net.decoder.predictions if pose_net is not None else 1,
        config=_plain(config, "config") if config is not None else {},
    )
    data: dict[str, Any] = {
        "encoder": _cpu(to_released(depth_net.encoder)),
        "depth": _cpu(to_released(depth_net.decoder)),
    }
    if pose_net is not None:
        data["pose_encoder"] = _cpu(to_released(pose_net.encoder))
        data["pose"] = _cpu(to_released(pose_net.decoder))
    if storage != "float32":
        scales = {}
        for key in [k for k in _STATE_KEYS if k in data]:
            data[key], scales[key] = _stored(data[key], storage)
        if storage == "int8":
            data["quantized"] = scales
    data.update(height=meta.height, width=meta.width, use_stereo=meta.use_stereo)
    data["meta"] = meta.to_file_dict()
    data.update(_plain(extra, "extra"))

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(data, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return p


def _stored(
    state: Mapping[str, torch.Tensor], storage: str
) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """``state`` in ``storage`` ("float16" or "int8"), and the int8 tensors' scales."""
    out, scales = {}, {}
    for k, v in state.items():
        if not v.is_floating_point():
            out[k] = v
        elif storage == "int8" and v.dim() >= 2 and v.numel() >= _QUANTIZE_MIN_NUMEL:
            w = v.float()
            amax = w.abs().amax(dim=tuple(range(1, w.dim())), keepdim=True)
            scale = torch.where(amax > 0, amax / 127.0, torch.ones_like(amax))
            out[k] = torch.round(w / scale).clamp_(-127, 127).to(torch.int8)
            scales[k] = scale.flatten()
        else:
            out[k] = v.half()
    return out, scales


def _dequantized(
    states: dict[str, dict[str, torch.Tensor]], quantized: Mapping[str, Any], path: Path
) -> dict[str, dict[str, torch.Tensor]]:
    """``states`` with the int8 tensors listed in ``quantized`` back in float32."""
    out = {name: dict(state) for name, state in states.items()}
    for name, scales in quantized.items():
        if not isinstance(scales, Mapping) or name not in out:
            raise CheckpointError(f"{path}: 'quantized' names a state dict {name!r} it lacks")
        for k, scale in scales.items():
            q = out[name].get(k)
            ok = isinstance(scale, torch.Tensor) and q is not None and q.dtype == torch.int8
            if not ok or scale.numel() != q.shape[0]:
                raise CheckpointError(
                    f"{path}: the int8 tensor {name}.{k} and its scales do not match "
                    "(a damaged file?)"
                )
            out[name][k] = q.float() * scale.float().view(-1, *([1] * (q.dim() - 1)))
    return out


def _cpu(state: Mapping[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    # Saved from any device, readable anywhere; detached so no autograd history is pickled.
    return {k: v.detach().cpu() for k, v in state.items()}
