"""Inference engines for a DepthNet: torch itself, or OpenVINO's CPU runtime (the ``fast`` extra).

>>> est = DepthEstimator.from_pretrained("street", engine="auto")   # doctest: +SKIP
>>> est.engine                                 # "openvino" where it is installed, else "torch"

The OpenVINO path converts the network (images in [0, 1] -> full-resolution disparity, any
batch size) once per weights, input size and OpenVINO version, keeps the converted graph in
:func:`cache_dir`, and compiles it for the CPU in float32, or in bfloat16 where the estimator's
fast path asks for bf16 and the CPU has it natively. Every engine is checked against torch's
float32 disparity on :func:`check_images` when it is built (each process's first use): a median
relative difference above :data:`TOLERANCES` refuses it with the figures
(:class:`EngineMismatchError`). Measured speeds are in docs/benchmarks.md
(``benchmarks/bench_engines.py``).
"""

from __future__ import annotations

import contextlib
import ctypes
import hashlib
import importlib.util
import os
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from simdepth.errors import SimdepthError
from simdepth.io import atomic_write_json

ENGINES = ("torch", "openvino")
"""Engines a :class:`~depth.estimator.DepthEstimator` runs on."""
ENGINE_CHOICES = ("auto", *ENGINES)
"""What ``engine=`` and the ``--depth-engine`` / ``--engine`` options take; ``auto`` is
``openvino`` where it is installed, else ``torch``."""
EXTRA = "fast"
"""The optional dependency group that installs OpenVINO: ``pip install -e ".[fast]"``."""

TOLERANCES = {"f32": 1e-4, "bf16": 2e-2}
"""Largest median relative difference of an engine's disparity from torch's float32 disparity
on :func:`check_images`, by precision. Measured with the shipped models: OpenVINO float32
4e-7, bfloat16 4e-3 (docs/benchmarks.md)."""


class EngineError(SimdepthError, ValueError):
    """An engine name that is unknown, or an engine that is not installed here."""


class EngineMismatchError(SimdepthError, RuntimeError):
    """An engine whose disparity disagrees with torch's beyond its tolerance."""


def openvino_available() -> bool:
    """Whether OpenVINO can be imported here."""
    return importlib.util.find_spec("openvino") is not None


def resolve_engine(name: str, device: str | torch.device = "cpu") -> str:
    """``name`` checked and ``auto`` resolved for ``device``: ``"torch"`` or ``"openvino"``
    (``auto`` is torch on a GPU: OpenVINO runs on the CPU)."""
    if name not in ENGINE_CHOICES:
        raise EngineError(f"unknown engine {name!r}; known engines: {', '.join(ENGINE_CHOICES)}")
    if name == "auto":
        on_cpu = torch.device(device).type == "cpu"
        return "openvino" if on_cpu and openvino_available() else "torch"
    if name == "openvino" and not openvino_available():
        raise EngineError(
            f"engine 'openvino' needs OpenVINO, which is not installed: "
            f'pip install -e ".[{EXTRA}]" (or pip install openvino), or use engine "torch"'
        )
    return name


def cache_dir() -> Path:
    """Where converted graphs are kept: ``$SIMDEPTH_CACHE/engines``, else
    ``~/.cache/simdepth/engines``. Only files simdepth wrote there are read back."""
    root = os.environ.get("SIMDEPTH_CACHE") or Path.home() / ".cache" / "simdepth"
    return Path(root) / "engines"


def check_images(input_size: tuple[int, int], n: int = 2, seed: int = 0) -> np.ndarray:
    """``(n, 3, H, W)`` float32 images in [0, 1] that an engine is checked on: smooth colour
    blobs (random 8x8 colours, bicubically enlarged) with fine noise, so that the network's
    disparity varies across the image as on real frames."""
    g = torch.Generator().manual_seed(seed)
    coarse = torch.rand((n, 3, 8, 8), generator=g)
    x = F.interpolate(coarse, size=input_size, mode="bicubic", align_corners=False)
    x = x + 0.05 * torch.randn(x.shape, generator=g)
    return x.clamp(0.0, 1.0).numpy()


def weights_digest(net: nn.Module) -> str:
    """SHA-256 of a network's class and state dict (names, dtypes, shapes and values)."""
    h = hashlib.sha256(type(net).__qualname__.encode())
    for name, t in sorted(net.state_dict().items()):
        t = t.detach().cpu().contiguous()
        h.update(f"{name}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


class _SignalStack(ctypes.Structure):
    _fields_ = [
        ("ss_sp", ctypes.c_void_p),
        ("ss_flags", ctypes.c_int),
        ("ss_size", ctypes.c_size_t),
    ]


@contextlib.contextmanager
def kept_signal_stack():
    """Restore the calling thread's alternate signal stack (``sigaltstack``) after the block.

    Compiling a model on OpenVINO's CPU plugin registers an alternate signal stack of its own
    on the calling thread, and a buffer freed later while still registered makes the next
    signal handled on that stack (Python's handlers ask for it) crash the process: measured
    as a segmentation fault in ``kill()`` when a SIGTERM reached a process that had compiled
    and released engines. Where ``sigaltstack`` is not available this does nothing."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        old = _SignalStack()
        ok = libc.sigaltstack(None, ctypes.byref(old)) == 0
    except (OSError, AttributeError):
        ok = False
    try:
        yield
    finally:
        if ok:
            now = _SignalStack()
            libc.sigaltstack(None, ctypes.byref(now))
            if (now.ss_sp, now.ss_size) != (old.ss_sp, old.ss_size):
                restore = _SignalStack(old.ss_sp, old.ss_flags & 2, old.ss_size)  # SS_DISABLE
                libc.sigaltstack(ctypes.byref(restore), None)


class _Disparity(nn.Module):
    """The full-resolution disparity of a DepthNet, alone (what an engine computes)."""

    def __init__(self, net: nn.Module) -> None:
        super().__init__()
        self.net = net

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)[0]


@dataclass(frozen=True)
class EngineCheck:
    """How an engine's disparity compares with torch float32's on :func:`check_images`."""

    median_rel: float
    p99_rel: float
    max_rel: float
    tolerance: float


def compare_disparity(ours: np.ndarray, reference: np.ndarray, tolerance: float) -> EngineCheck:
    """Relative differences ``|ours - reference| / reference`` summarised."""
    rel = np.abs(ours.astype(np.float64) - reference) / np.maximum(reference, 1e-12)
    return EngineCheck(
        float(np.median(rel)), float(np.percentile(rel, 99)), float(rel.max()), tolerance
    )


class OpenVINODisparity:
    """A DepthNet's disparity on OpenVINO's CPU runtime.

    Args:
        net: the DepthNet (eval mode); its weights are read once, to convert and to check.
        input_size: ``(height, width)`` the network runs at.
        precision: ``"f32"`` or ``"bf16"`` (OpenVINO's inference precision hint; on a CPU
            without native bf16 it runs float32).
        check: compare with torch on :func:`check_images` and refuse beyond the tolerance.

    Calling it with ``(n, 3, H, W)`` float32 images in [0, 1] returns ``(n, 1, H, W)`` float32
    disparity. The compiled model uses as many threads as torch does at the call
    (``torch.get_num_threads()``), compiled once per thread count.
    """

    def __init__(
        self,
        net: nn.Module,
        input_size: tuple[int, int],
        precision: str = "f32",
        check: bool = True,
    ) -> None:
        if precision not in TOLERANCES:
            raise EngineError(
                f"precision must be one of {', '.join(TOLERANCES)}, got {precision!r}"
            )
        import openvino as ov

        self._ov = ov
        self.precision = precision
        self.input_size = (int(input_size[0]), int(input_size[1]))
        self.path = self._converted(net)
        self._model = ov.Core().read_model(str(self.path))
        self._compiled: dict[int, object] = {}
        self.check: EngineCheck | None = None
        if check:
            self.check = self._check(net)

    def __deepcopy__(self, memo: dict) -> OpenVINODisparity:
        # Stateless between calls and not copyable (compiled models): copies share it, as
        # Gymnasium's RecordConstructorArgs makes of a wrapper's estimator.
        return self

    def __getstate__(self) -> dict:
        # Pickled (to a subprocess) without the runtime objects; read from the cache again.
        state = dict(self.__dict__)
        del state["_ov"], state["_model"]
        state["_compiled"] = {}
        return state

    def __setstate__(self, state: dict) -> None:
        import openvino as ov

        self.__dict__.update(state)
        self._ov = ov
        self._model = ov.Core().read_model(str(self.path))

    def _converted(self, net: nn.Module) -> Path:
        """The converted graph's ``.xml`` in the cache, converting it when it is not there."""
        ov = self._ov
        h, w = self.input_size
        key = hashlib.sha256(
            f"{weights_digest(net)}:{h}x{w}:{ov.__version__}".encode()
        ).hexdigest()[:24]
        folder = cache_dir()
        xml = folder / f"depthnet-{key}.xml"
        if xml.is_file() and xml.with_suffix(".bin").is_file():
            return xml
        folder.mkdir(parents=True, exist_ok=True)
        was_training = net.training
        net.eval()
        try:
            # Tracing fixes the input size (the graph is made per size): its warnings about
            # shapes turned into constants are expected.
            with torch.no_grad(), warnings.catch_warnings():
                warnings.simplefilter("ignore", torch.jit.TracerWarning)
                model = ov.convert_model(
                    _Disparity(net),
                    example_input=torch.from_numpy(check_images(self.input_size, 1)),
                    input=[(-1, 3, h, w)],
                )
        finally:
            net.train(was_training)
        # Written under a temporary name in the same folder, then renamed: a reader never sees
        # half a file, and two processes converting at once both end with a whole graph.
        with tempfile.TemporaryDirectory(dir=folder, prefix=".convert-") as tmp:
            part = Path(tmp) / xml.name
            ov.save_model(model, str(part), compress_to_fp16=False)
            os.replace(part.with_suffix(".bin"), xml.with_suffix(".bin"))
            os.replace(part, xml)
        meta = {"input_size": [h, w], "openvino": ov.__version__, "net": type(net).__name__}
        atomic_write_json(xml.with_suffix(".json"), meta)
        return xml

    def _compiled_for(self, threads: int):
        if threads not in self._compiled:
            config = {
                "INFERENCE_NUM_THREADS": threads,
                "INFERENCE_PRECISION_HINT": self.precision,
                "PERFORMANCE_HINT": "LATENCY",
            }
            with kept_signal_stack():
                compiled = self._ov.Core().compile_model(self._model, "CPU", config)
                self._compiled[threads] = compiled.create_infer_request()
        return self._compiled[threads]

    def __call__(self, images: np.ndarray) -> np.ndarray:
        request = self._compiled_for(torch.get_num_threads())
        request.infer({0: np.ascontiguousarray(images, dtype=np.float32)}, share_inputs=True)
        return np.array(request.get_output_tensor(0).data, dtype=np.float32, copy=True)

    def _check(self, net: nn.Module) -> EngineCheck:
        x = check_images(self.input_size)
        was_training = net.training
        with torch.no_grad():
            reference = _Disparity(net.eval())(torch.from_numpy(x).float()).float().numpy()
        net.train(was_training)
        result = compare_disparity(self(x), reference, TOLERANCES[self.precision])
        if not result.median_rel <= result.tolerance:
            raise EngineMismatchError(
                f"OpenVINO ({self.precision}) disparity differs from torch float32's by a median "
                f"{result.median_rel:.2e} relative (99th percentile {result.p99_rel:.2e}) on the "
                f"check images, over the tolerance {result.tolerance:.0e}: this engine is refused. "
                f"Use engine 'torch'; the converted graph is {self.path}"
            )
        return result
