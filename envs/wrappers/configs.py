"""What the depth-observation wrappers do, as frozen dataclasses checked on construction:
:class:`DepthNoiseConfig` (:class:`~envs.wrappers.DepthNoise`, :func:`~envs.wrappers.depth_noise`),
:class:`PredictedDepthConfig` (the predicted-depth wrappers, ``agents.vec_depth``) and
:class:`StereoDepthConfig` (:class:`~envs.wrappers.StereoDepth`). Each wrapper takes its config
whole (``config=...``) or its fields as keywords. No torch here: an agent's configuration can
build these without loading the network."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from depth.stereo import StereoConfig
from envs.depth_encoding import DepthEncoding

DepthScale = Literal["metric", "median-true", "none"]
SCALES: tuple[str, ...] = ("metric", "median-true", "none")
StereoFill = Literal["none", "incoming"]
FILLS: tuple[str, ...] = ("none", "incoming")


@dataclass(frozen=True)
class DepthNoiseConfig:
    """The depth-sensor noise models, applied in the order of the fields (see
    :func:`envs.wrappers.noise.depth_noise`); the defaults add no noise."""

    std: float = 0.0
    """constant part of the Gaussian noise's standard deviation, m"""
    std_per_m: float = 0.0
    """distance-proportional part of the standard deviation, m per m (time-of-flight sensors)"""
    missing: float = 0.0
    """probability of a dropped pixel, anywhere"""
    edge_dropout: float = 0.0
    """probability of a dropped pixel on a depth edge (stereo and structured-light sensors)"""
    edge_threshold: float = 0.1
    """relative depth difference to a neighbour that makes a pixel a depth edge"""
    quantization: float = 0.0
    """readings rounded to multiples of this, m (0: not rounded)"""
    scale: float = 1.0
    """global scale error, the readings times this (1: none)"""
    blur: float = 0.0
    """Gaussian blur of the readings, pixels standard deviation (as predicted depth smears edges; 0: none)"""

    def __post_init__(self) -> None:
        for name in ("std", "std_per_m", "quantization", "blur"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if not self.scale > 0:
            raise ValueError(f"scale must be > 0, got {self.scale}")
        for name in ("missing", "edge_dropout"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(
                    f"{name} must be a probability in [0, 1], got {getattr(self, name)}"
                )


@dataclass(frozen=True)
class DepthOutputConfig:
    """Where and how a wrapper delivers the depth it makes (shared by the predicted and the
    stereo depth)."""

    mode: Literal["replace", "add"] = "replace"
    """``"replace"``: under ``depth``; ``"add"``: beside it (``depth_pred``, ``depth_stereo``), keeping ``depth`` as it is"""
    encoding: DepthEncoding | None = None
    """``"uint8"`` or ``"float"``; None follows the environment's ``depth`` space (uint8 when it has none)"""
    max_depth: float | None = None
    """depth of uint8 level 255 (and cap of the errors and median scaling), m; None: the environment's ``max_depth``"""

    def __post_init__(self) -> None:
        if self.mode not in ("replace", "add"):
            raise ValueError(f"unknown mode {self.mode!r}; choose 'replace' or 'add'")
        if self.encoding not in (None, "uint8", "float"):
            raise ValueError(f"unknown depth encoding {self.encoding!r}; choose 'uint8' or 'float'")


@dataclass(frozen=True)
class PredictedDepthConfig(DepthOutputConfig):
    """How the predicted-depth wrappers run the network and deliver its depth
    (:class:`envs.wrappers.prediction.DepthPrediction`; its scales: the module's doc)."""

    scale: DepthScale = "metric"
    """``"metric"``, ``"median-true"`` (privileged: rescaled by the exact depth) or ``"none"``"""
    depth_error: bool = False
    """report ``abs_rel`` and ``rmse`` against the exact depth in ``info["depth_error"]``"""
    check_aspect: bool = True
    """refuse a camera whose aspect ratio is more than ``ASPECT_TOLERANCE`` off the network's"""
    threads: int | None = None
    """torch CPU threads of the forward pass (None: the process's setting)"""
    rescale_focal: bool = False
    """where the camera's rig differs from the model's in the focal length alone, multiply the depth by ``f_camera / f_model``"""
    device: str = "cpu"
    """where a checkpoint given by path runs"""
    fast: bool | None = None
    """a checkpoint given by path: ``DepthEstimator.from_checkpoint``'s fast path (None: its default)"""
    engine: str = "auto"
    """a checkpoint given by path: its inference engine (auto: OpenVINO on the CPU where the fast extra is installed)"""

    def __post_init__(self) -> None:
        if self.scale not in SCALES:
            raise ValueError(f"unknown scale {self.scale!r}; choose one of {', '.join(SCALES)}")
        super().__post_init__()
        if self.threads is not None and self.threads < 1:
            raise ValueError(f"threads must be >= 1 (or None), got {self.threads}")

    @property
    def key(self) -> str:
        """The observation key of the delivered depth."""
        return "depth" if self.mode == "replace" else "depth_pred"


@dataclass(frozen=True)
class StereoDepthConfig(DepthOutputConfig):
    """How :class:`envs.wrappers.StereoDepth` matches the stereo pair and delivers its depth."""

    sgbm: StereoConfig = field(default_factory=StereoConfig)
    """the matcher's settings"""
    fill: StereoFill = "none"
    """an unmatched pixel: ``"none"``, no reading (uint8 level 0, float 0); ``"incoming"``, the ``depth`` the wrapped environment delivers there"""
    fx: float | None = None
    """the left camera's focal length, pixels; None: the current scene's"""
    baseline: float | None = None
    """the stereo baseline, m; None: the current scene's"""

    def __post_init__(self) -> None:
        if self.fill not in FILLS:
            raise ValueError(f"unknown fill {self.fill!r}; choose one of {', '.join(FILLS)}")
        super().__post_init__()
        for name in ("fx", "baseline", "max_depth"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"{name} must be positive, got {value}")

    @property
    def key(self) -> str:
        """The observation key of the delivered depth."""
        return "depth" if self.mode == "replace" else "depth_stereo"
