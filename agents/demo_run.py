"""What the stages of ``simdepth demo`` share: its config, the budgets of its two flavours
(full and ``--quick``), the camera and network size, and :class:`DemoRun`, the report's
lines with the timings and results each stage adds."""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from depth.engine import ENGINE_CHOICES


@dataclass
class DemoConfig:
    """What ``simdepth demo`` runs."""

    out: str = "demo_out"
    """report folder"""
    quick: bool = False
    """a ~2-minute version: tiny dataset, seconds of depth training, few and short episodes"""
    workers: int = 2
    """generator worker processes"""
    seed: int = 0
    """run seed"""
    depth_minutes: float = 5.0
    """depth-training budget of the full run, minutes (quick: 0.3)"""
    ppo: bool = True
    """include the short PPO stage"""
    engine: str = field(default="auto", metadata={"choices": ENGINE_CHOICES})
    """depth inference engine: auto (OpenVINO where the fast extra is installed), torch or openvino"""


@dataclass(frozen=True)
class Budget:
    """The sizes of one demo flavour."""

    sequences: int
    frames: int
    depth_minutes: float
    episodes: int
    max_episode_steps: int
    ppo_steps: int
    ppo_episodes: int


FULL = Budget(8, 40, 5.0, 10, 200, 1024, 3)
QUICK = Budget(3, 10, 0.3, 2, 40, 128, 1)
SIZE = (64, 192)  # camera and network alike; small, so that minutes of CPU training do something
SHIPPED = "indoor"  # the shipped model the demo navigates on beside its own


def stage(name: str) -> float:
    """Announce stage ``name`` on stderr; returns its start time (``time.perf_counter``)."""
    print(f"\n== {name}", file=sys.stderr, flush=True)
    return time.perf_counter()


def _rel(path: Path, root: Path) -> str:
    return str(path.relative_to(root))


@dataclass
class DemoRun:
    """What the demo's stages share: its config and budget, the report's lines, and the
    timings and results the stages add."""

    cfg: DemoConfig
    budget: Budget
    out: Path
    lines: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    results: dict[str, dict] = field(default_factory=dict)
    depth_results: dict[str, dict] = field(default_factory=dict)

    @property
    def flavour(self) -> str:
        return "quick" if self.cfg.quick else "full"

    @property
    def minutes(self) -> float:
        return self.budget.depth_minutes if self.cfg.quick else self.cfg.depth_minutes

    def rel(self, path: Path) -> str:
        return _rel(path, self.out)
