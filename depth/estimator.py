"""Depth from RGB images with a trained DepthNet: the inference API.

>>> est = DepthEstimator.from_checkpoint("kitti_resnet18_640x192.pth")   # doctest: +SKIP
>>> depth = est.predict(rgb_uint8)          # (N, H, W) float32, metres; est.scale says
...                                         # "metric" (stereo-trained) or "relative"

Images of any size are resized to the network's training size, or to ``input_size`` when one
is given (resolution adaptation), bilinear and antialiased; the disparity is resized back
(bilinear, as BDEdepth's evaluation does) and turned into depth with ``disp_to_depth`` and the
checkpoint's ``depth_scale``.
"""

from __future__ import annotations

import copy
import os
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from depth.checkpoint import CheckpointMeta, load_checkpoint
from depth.engine import EngineError, OpenVINODisparity, resolve_engine
from depth.geometry import disp_to_depth
from depth.networks.depth_net import MIN_INPUT_SIZE, DepthNet
from depth.rig import Rig, checkpoint_rig
from simdepth.errors import SimdepthError


class ImageInputError(SimdepthError, ValueError):
    """Images given to ``DepthEstimator.predict`` are not RGB images it can use."""


@dataclass(frozen=True)
class FastPath:
    """Opt-in speed-ups of inference. Each is measured against plain float32 eager execution
    in ``benchmarks/bench_depth_infer.py`` (figures in ``docs/benchmarks.md``) and bounded in
    ``tests/depth/test_estimator.py``."""

    channels_last: bool = False
    """NHWC memory layout (oneDNN's preferred layout on CPU). Same result to float tolerance;
    alone it gains 0-20 %, with bf16 it adds to bf16's gain."""
    bf16: bool = False
    """bfloat16 autocast (AMX on recent Xeons): 1.3-2.3x. bf16 keeps 8 mantissa bits, and how
    far that moves the depth depends on the weights: on the benchmark's random networks the
    mean relative difference is 1 % (ResNet18) to 4 % (HRNet18 at 640x192), the 99th
    percentile 6 % to 17 %. Check trained weights with ``bench_depth_infer.py --checkpoint``."""
    compile: bool = False
    """``torch.compile`` with inductor freezing: 1.2-1.5x in float32 (same result to 1e-4),
    2.4-4.5x with channels-last and bf16; the first call at each input shape compiles, which
    took 10 s to 3 min here."""

    @classmethod
    def recommended(cls, device: str | torch.device = "cpu") -> FastPath:
        """What ``fast=True`` means: channels-last, with bf16 autocast where ``device`` has
        native bf16 (``depth.hardware.native_bf16``; emulated bf16 is slower than float32): the
        fastest option set without a compile step (2.2-2.5x at 640x192 on an AMX CPU, see
        docs/benchmarks.md). For long runs at one input size, add ``compile=True``."""
        from depth.hardware import native_bf16

        return cls(channels_last=True, bf16=native_bf16(device), compile=False)


def _fast_path(fast: FastPath | bool | None, device: torch.device) -> FastPath:
    if isinstance(fast, FastPath):
        return fast
    return FastPath.recommended(device) if fast else FastPath()


def as_image_batch(images: Any) -> tuple[torch.Tensor, bool]:
    """Validate images and return them as a ``(N, H, W, 3)`` tensor plus whether the input was
    NumPy. Accepts ``(H, W, 3)`` or ``(N, H, W, 3)``, uint8 in 0..255 or floating in [0, 1]."""
    is_numpy = isinstance(images, np.ndarray)
    if not is_numpy and not isinstance(images, torch.Tensor):
        raise ImageInputError(
            f"images must be a NumPy array or a torch tensor, got {type(images).__name__}"
        )
    shape = tuple(images.shape)
    if len(shape) == 2 or (len(shape) in (3, 4) and shape[-1] == 1):
        raise ImageInputError(
            f"got a grayscale image {shape}; expected RGB (H, W, 3) or (N, H, W, 3)"
        )
    if len(shape) not in (3, 4) or shape[-1] != 3:
        hint = (
            " (channels first? expected channels last)"
            if len(shape) in (3, 4) and shape[-3] == 3
            else ""
        )
        hint = " (RGBA? drop the alpha channel)" if shape and shape[-1] == 4 else hint
        raise ImageInputError(
            f"expected RGB images (H, W, 3) or (N, H, W, 3), got shape {shape}{hint}"
        )
    if 0 in shape:
        raise ImageInputError(f"empty image batch, shape {shape}")
    t = torch.from_numpy(np.ascontiguousarray(images)) if is_numpy else images
    if t.is_floating_point():
        if not bool(torch.isfinite(t).all()):
            raise ImageInputError("images contain NaN or infinite values")
        lo, hi = float(t.min()), float(t.max())
        if lo < 0.0 or hi > 1.0:
            raise ImageInputError(
                f"floating-point images must lie in [0, 1], got values in [{lo:.3g}, {hi:.3g}]; "
                "pass uint8 for 0..255"
            )
    elif t.dtype != torch.uint8:
        raise ImageInputError(
            f"images must be uint8 (0..255) or floating point in [0, 1], got {t.dtype}"
        )
    return (t.unsqueeze(0) if t.dim() == 3 else t), is_numpy


class DepthEstimator:
    """Metric or relative depth from RGB images with a DepthNet.

    Args:
        net: the DepthNet (its weights are used as they are; it is put in eval mode).
        meta: the checkpoint metadata (training size, depth range, scale).
        device: where the network runs.
        fast: ``True`` for ``FastPath.recommended(device)``, or a ``FastPath``; default plain float32.
        batch_size: images per forward pass (bounds memory for long batches).
        input_size: ``(height, width)`` to run the network at instead of the checkpoint's
            training size (resolution adaptation, paper Table VI); each side >= 32.
        rig: the camera rig the network learnt on (:class:`depth.rig.Rig`), or None when
            unknown; ``from_checkpoint`` reads it from the file or the shipped models'
            manifest.
        engine: ``"torch"`` (default), ``"openvino"`` (the ``fast`` extra, CPU only) or
            ``"auto"`` (OpenVINO where it is installed); see :mod:`depth.engine`. On OpenVINO
            the fast path's bf16 sets its precision and channels-last and compile do not apply.
    """

    def __init__(
        self,
        net: DepthNet,
        meta: CheckpointMeta,
        device: str | torch.device = "cpu",
        fast: FastPath | bool | None = None,
        batch_size: int = 8,
        input_size: tuple[int, int] | None = None,
        rig: Rig | None = None,
        engine: str = "torch",
    ) -> None:
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        size = (meta.height, meta.width) if input_size is None else tuple(input_size)
        if len(size) != 2 or min(size) < MIN_INPUT_SIZE:
            raise ValueError(
                f"input_size must be (height, width), each >= {MIN_INPUT_SIZE}, got {input_size}"
            )
        self._input_size = (int(size[0]), int(size[1]))
        self.device = torch.device(device)
        self.meta = meta
        self._rig = rig
        self.fast = _fast_path(fast, self.device)
        self.batch_size = batch_size
        self.net = net.to(self.device).eval()
        if self.fast.channels_last:
            self.net = self.net.to(memory_format=torch.channels_last)
        self._forward = self.net
        self.engine = resolve_engine(engine, self.device)
        self._engine: OpenVINODisparity | None = None
        if self.engine == "openvino":
            if self.device.type != "cpu":
                raise EngineError(f"engine 'openvino' runs on the CPU, not on {self.device}")
            precision = "bf16" if self.fast.bf16 else "f32"
            self._engine = OpenVINODisparity(self.net, self._input_size, precision)
        elif self.fast.compile:
            # Freezing folds the (fixed) weights into the graph and pre-packs them for oneDNN;
            # without it the compiled CPU graph was slower than eager in our measurements.
            self._forward = torch.compile(self.net, dynamic=False, options={"freezing": True})

    @classmethod
    def from_checkpoint(
        cls,
        path: str | os.PathLike[str],
        device: str | torch.device = "cpu",
        *,
        backbone: str | None = None,
        fast: FastPath | bool | None = None,
        batch_size: int = 8,
        input_size: tuple[int, int] | None = None,
        engine: str = "torch",
    ) -> DepthEstimator:
        """Load a checkpoint (ours, a released BDEdepth file, or a shipped model by name).
        ``backbone``, when given (``"resnet18"`` / ``"hrnet18"``), must be the checkpoint's;
        ``input_size`` overrides the training size the network runs at. The camera rig it
        learnt on (:attr:`rig`) is the file's ``rig`` entry, else its manifest entry's."""
        engine = resolve_engine(engine, device)  # a bad name is refused before the file is read
        ckpt = load_checkpoint(path, map_location="cpu")
        net = ckpt.build_depth_net(backbone)
        rig = checkpoint_rig(ckpt.path, ckpt.extra)
        return cls(net, ckpt.meta, device, fast, batch_size, input_size, rig=rig, engine=engine)

    def rescaled(self, meta: CheckpointMeta) -> DepthEstimator:
        """The same network and engine (nothing converted or checked again) with other
        metadata, e.g. a calibrated ``depth_scale``."""
        new = copy.copy(self)
        new.meta = meta
        return new

    @classmethod
    def from_pretrained(
        cls, name: str, device: str | torch.device = "cpu", **kwargs
    ) -> DepthEstimator:
        """A depth model shipped with simdepth, by name (``depth.registry.known_models()``
        lists them); the keyword arguments are ``from_checkpoint``'s."""
        from depth.registry import model_path

        return cls.from_checkpoint(model_path(name), device, **kwargs)

    @property
    def scale(self) -> str:
        """``"metric"`` (stereo-trained: metres) or ``"relative"`` (monocular: correct up to
        one unknown factor per scene; compare after median scaling)."""
        return self.meta.scale

    @property
    def rig(self) -> Rig | None:
        """The camera rig the network learnt on (intrinsics at its training size, camera
        height in metres, pitch and field of view in degrees, baseline in metres), or None when
        the checkpoint does not record it. Its depth is right only for cameras like it:
        ``depth.rig.check_rig(est.rig, camera_rig)`` lists the differences."""
        return self._rig

    @property
    def input_size(self) -> tuple[int, int]:
        """``(height, width)`` the network runs at: the training size unless overridden."""
        return self._input_size

    @torch.inference_mode()
    def predict(self, images: np.ndarray | torch.Tensor) -> np.ndarray | torch.Tensor:
        """Depth of ``images`` (uint8 RGB ``(H, W, 3)`` or ``(N, H, W, 3)``, or floating in
        [0, 1]) as float32 ``(N, H, W)`` at the input size: metres when ``scale == "metric"``.
        Returns NumPy for NumPy input, a CPU tensor for tensor input."""
        batch, is_numpy = as_image_batch(images)
        n, h, w, _ = batch.shape
        out = torch.empty((n, h, w), dtype=torch.float32)
        for start in range(0, n, self.batch_size):
            chunk = batch[start : start + self.batch_size].to(self.device)
            out[start : start + len(chunk)] = self._depth(chunk).cpu()
        return out.numpy() if is_numpy else out

    def _depth(self, chunk: torch.Tensor) -> torch.Tensor:
        """``(n, H, W, 3)`` images -> ``(n, H, W)`` float32 depth."""
        h, w = chunk.shape[1:3]
        x = chunk.permute(0, 3, 1, 2).float()
        if chunk.dtype == torch.uint8:
            x = x / 255.0
        if (h, w) != self.input_size:
            x = F.interpolate(
                x, size=self.input_size, mode="bilinear", align_corners=False, antialias=True
            )
            x = x.clamp_(0.0, 1.0)  # antialiasing kernels overshoot slightly
        disp = self._disparity(x)
        if (h, w) != self.input_size:
            disp = F.interpolate(disp, size=(h, w), mode="bilinear", align_corners=False)
        _, depth = disp_to_depth(disp, self.meta.min_depth, self.meta.max_depth)
        return depth[:, 0] * self.meta.depth_scale

    def _disparity(self, x: torch.Tensor) -> torch.Tensor:
        """``(n, 3, h, w)`` at network size -> float32 disparity ``(n, 1, h, w)`` in (0, 1)."""
        if self._engine is not None:
            return torch.from_numpy(self._engine(x.numpy()))
        if self.fast.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.autocast(self.device.type, dtype=torch.bfloat16, enabled=self.fast.bf16):
            disp = self._forward(x)[0]
        return disp.float().contiguous()
