"""What a PointNav environment is (:class:`PointNavConfig`): its scene, camera, actions,
rewards and episodes, checked once, taken whole by :class:`envs.pointnav.PointNavEnv`
(``PointNavEnv(config=PointNavConfig(...))``, or the same fields as keywords)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

from envs.depth_encoding import NAV_MAX_DEPTH, DepthEncoding

OBS_KEYS: tuple[str, ...] = ("rgb", "depth", "pointgoal", "stereo_rgb")
"""Every observation key the environment offers."""
DEFAULT_KEYS: tuple[str, ...] = ("rgb", "depth", "pointgoal")
RENDER_MODES: tuple[str, ...] = ("rgb_array",)
WORLD_FIELDS: tuple[str, ...] = (
    "texture_size", "grid_resolution", "collision_resolution", "street_length",
    "street_obstacles", "textured_props", "rooms",
)  # fmt: skip
"""The fields that are ``envs.nav_world.NavWorld`` arguments (besides the scene kind)."""


@dataclass(frozen=True, kw_only=True)
class PointNavConfig:
    """The arguments of :class:`envs.pointnav.PointNavEnv`, refused on construction with a
    message naming the problem (``ValueError``). ``obs_keys`` is kept without repeats and
    ``scene_seeds`` as a tuple of ints, so that equal arguments make equal configs. A None
    default is the scene's own value (:meth:`depth_cap`, :meth:`goal_distances`,
    :meth:`blocks_straight_line`)."""

    # The camera and what it observes.
    scene: Literal["indoor", "street"] = "indoor"
    """``"indoor"`` (rooms, doorways, furniture) or ``"street"`` (a road segment with props)"""
    height: int = 96
    """camera image height, pixels"""
    width: int = 320
    """camera image width, pixels (320 by 96: the datasets' 10:3 aspect)"""
    obs_keys: Sequence[str] = DEFAULT_KEYS
    """observation keys: any of ``rgb``, ``depth``, ``pointgoal``, ``stereo_rgb``"""
    depth_encoding: DepthEncoding = "uint8"
    """``"uint8"`` or ``"float"`` (metres)"""
    max_depth: float | None = None
    """depth of uint8 level 255, m; None: 10 indoor, 20 street (``NAV_MAX_DEPTH``)"""
    # Actions.
    discrete_actions: bool = False
    """Habitat's four actions instead of ``Box(2)``"""
    max_forward: float = 1.0
    """forward speed of a full continuous action, m/s (at most the robot's top speed)"""
    max_turn: float = math.pi / 2
    """turn rate of a full continuous action, rad/s"""
    control_dt: float = 0.25
    """seconds per continuous action"""
    # Rewards and success.
    success_distance: float = 0.3
    """shortest-path distance to the goal that counts as reaching it, m"""
    progress_weight: float = 1.0
    """reward per metre of shortest-path progress toward the goal"""
    time_penalty: float = 0.01
    """reward subtracted every step"""
    collision_penalty: float = 0.1
    """reward subtracted on a step that hits an obstacle"""
    success_bonus: float = 2.5
    """reward added on the step that succeeds"""
    # Episodes.
    min_goal_distance: float = 1.5
    """shortest start-goal path of a drawn episode, at least, m"""
    max_goal_distance: float | None = None
    """shortest start-goal path of a drawn episode, at most, m; None: 10 indoor, 20 street"""
    scene_seeds: Sequence[int] = tuple(range(8))
    """scene seeds to draw from"""
    episodes_per_scene: int = 4
    """resets between scene changes (building one takes ~0.2 s)"""
    start_clearance: float = 0.0
    """drawn starts at least this far from any obstacle, m (the camera cannot see a low obstacle close to it: docs/environment.md)"""
    blocked_straight_line: bool | None = None
    """draw only episodes whose straight start-goal segment meets an obstacle (a given start and goal are kept); None: street on, indoor off"""
    terminate_on_collision: bool = False
    """a collision ends the episode, unsuccessful (Habitat's evaluations)"""
    # The scene's world.
    rooms: tuple[int, int] | None = None
    """indoor room grid ``(nx, ny)``; None: drawn per scene"""
    street_length: float = 30.0
    """length of the street segment, m"""
    street_obstacles: int = 8
    """props in the street's lanes"""
    textured_props: bool = False
    """the street's props (cones, barrels, crates, barriers) painted with textures instead of flat colours: flat colour gives stereo and the photometric loss nothing to match inside them"""
    grid_resolution: float = 0.1
    """occupancy-grid cell (starts, goals, shortest paths), m"""
    collision_resolution: float = 0.02
    """cell of the clearance field collisions are tested on: the robot's disc against the scene's geometry, to a few centimetres; 0: on the occupancy grid's free space, up to 0.15 m more room than the geometry (the behaviour before 2026-12-17)"""
    texture_size: int = 128
    """scene texture side, pixels"""
    # Extras.
    info_depth_true: bool = False
    """add the exact depth to ``info`` (``depth_true``)"""
    render_mode: str | None = None
    """``"rgb_array"``: a top-down map with the robot, its path, the shortest path and the goal"""

    def __post_init__(self) -> None:
        self._check()
        # Kept in one form, so that a list and a tuple of the same keys make equal configs.
        object.__setattr__(self, "obs_keys", tuple(dict.fromkeys(self.obs_keys)))
        object.__setattr__(self, "scene_seeds", tuple(int(s) for s in self.scene_seeds))
        low, high = self.goal_distances()
        if not 0 <= low < high:
            raise ValueError("need 0 <= min_goal_distance < max_goal_distance")

    def _check(self) -> None:
        if self.scene not in ("indoor", "street"):
            raise ValueError(f"unknown scene {self.scene!r}; choose 'indoor' or 'street'")
        unknown = [k for k in self.obs_keys if k not in OBS_KEYS]
        if unknown or not self.obs_keys:
            raise ValueError(
                f"unknown observation keys {unknown}; choose from {', '.join(OBS_KEYS)}"
                if unknown
                else "obs_keys is empty"
            )
        if self.depth_encoding not in ("uint8", "float"):
            raise ValueError(
                f"unknown depth encoding {self.depth_encoding!r}; choose 'uint8' or 'float'"
            )
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(
                f"render_mode {self.render_mode!r} not supported; use 'rgb_array' or None"
            )
        if not self.scene_seeds:
            raise ValueError("scene_seeds is empty")
        if self.episodes_per_scene < 1:
            raise ValueError(f"episodes_per_scene must be >= 1, got {self.episodes_per_scene}")
        if self.height < 8 or self.width < 8:
            raise ValueError(f"camera size must be at least 8x8, got {self.height}x{self.width}")
        if self.max_forward <= 0 or self.max_turn <= 0 or self.control_dt <= 0:
            raise ValueError("max_forward, max_turn and control_dt must be positive")
        if self.start_clearance < 0:
            raise ValueError(f"start_clearance must be >= 0, got {self.start_clearance}")

    def depth_cap(self) -> float:
        """``max_depth``, or the scene's (``NAV_MAX_DEPTH``), m."""
        return float(NAV_MAX_DEPTH[self.scene] if self.max_depth is None else self.max_depth)

    def goal_distances(self) -> tuple[float, float]:
        """``(min_goal_distance, max_goal_distance)``, the latter 10 m indoors and 20 m on the
        street where None."""
        default_max = 10.0 if self.scene == "indoor" else 20.0
        high = default_max if self.max_goal_distance is None else self.max_goal_distance
        return float(self.min_goal_distance), float(high)

    def blocks_straight_line(self) -> bool:
        """``blocked_straight_line``, or the scene's (on for the street)."""
        if self.blocked_straight_line is None:
            return self.scene == "street"
        return bool(self.blocked_straight_line)

    def world_kwargs(self) -> dict[str, Any]:
        """The ``envs.nav_world.NavWorld`` arguments besides the scene kind and seed."""
        return {name: getattr(self, name) for name in WORLD_FIELDS}
