"""The mapping planner's knobs (:class:`PlannerConfig`) and its settings for depth that is not
exact (:data:`NOT_EXACT`) or a network's (:func:`network_settings`); :mod:`agents.planner` is
the planner."""

from __future__ import annotations

import math
from dataclasses import dataclass

NOT_EXACT = {"depth_filter": 5, "depth_error": 0.1}
"""The planner's settings for depth that is not exact (predicted, stereo, or none): a 5-pixel
median filter and a 10 % relative error allowance (docs/agents.md)."""

NETWORK = {**NOT_EXACT, "edge_filter": 0.12, "edge_rows": True}
"""The planner's settings for a depth network's output: :data:`NOT_EXACT` and the readings
behind depth edges dropped, where the network blurs silhouettes (docs/agents.md; measured on
the shipped models in experiments/results/planner_filters.json)."""

NETWORK_STREET = {**NETWORK, "bottom_rows": 4}
""":data:`NETWORK` and the image's bottom 4 rows left off the map: the street model reads the
floor there too near (experiments/results/planner_filters.json; indoors those rows are where
the robot sees near obstacles, and leaving them off costs it)."""


def network_settings(env_id: str) -> dict:
    """The planner's measured settings for a depth network's output in ``env_id``'s world:
    :data:`NETWORK_STREET` on the street, :data:`NETWORK` elsewhere."""
    return NETWORK_STREET if "Street" in env_id else NETWORK


@dataclass
class PlannerConfig:
    """Knobs of the mapping planner."""

    map_resolution: float = 0.1
    """map cell, m"""
    depth_error: float = 0.0
    """the relative depth error the floor test allows for: a point counts as floor up to
    ``min_height`` plus what an error of this fraction of its depth can lift it by (0 for
    exact depth; about the depth's AbsRel for noisy or predicted depth)"""
    depth_filter: int = 0
    """median filter of the depth image before it is mapped, pixels (odd; 0: none), over the
    readings only (:func:`masked_median`): depth noise independent from pixel to pixel lifts
    floor points into obstacles and scatters walls into gaps; a median keeps edges, but
    removes objects thinner than half of it"""
    map_margin: float = 8.0
    """the map reaches this far beyond the start-goal distance around the start, m"""
    clearance: float = 0.05
    """clearance added to the robot's radius when obstacles are grown for A*, m (more room
    than that is ``proximity_cost``'s: a margin as hard as a wall made the planner drive round
    the house rather than through a doorway that its grown map closed)"""
    min_hits: int = 1
    """evidence a cell needs to count as an obstacle: frames that voted it occupied, less
    (with ``votes``) those that voted it floor"""
    votes: bool = True
    """each frame, a cell votes occupied when at least ``vote_share`` of its depth points
    stand above the floor, floor otherwise, and its evidence is the running sum, held within
    ``[-max_evidence, max_evidence]``: a floor point that noise lifts above ``min_height`` is
    outvoted by its neighbours and by the next frames. False: every frame with one point
    above the floor adds one, and nothing takes it away (exact depth only)"""
    vote_share: float = 0.2
    """share of a cell's points in a frame that must stand above the floor for it to vote
    occupied: a thin pole in a cell of floor has few of them, a lifted floor point alone
    fewer still"""
    hysteresis: bool = True
    """an obstacle cell is cleared only when its evidence falls below ``min_hits - 1``, not
    already below ``min_hits``"""
    max_evidence: int = 3
    """bound of a cell's evidence, either way (with ``votes``)"""
    unknown_cost: float = 3.0
    """path cost of a cell never seen, against 1 for one whose floor was seen: the planner
    keeps to floor it has looked at, where low obstacles would have shown"""
    proximity_cost: float = 2.0
    """extra path cost of a cell beside an obstacle (against 1 for open floor), falling off
    linearly to 0 at ``proximity_range``: paths keep to the middle of gaps"""
    proximity_range: float = 0.8
    """distance from an obstacle at which the proximity cost ends, m"""
    path_lookahead: float = 0.6
    """distance along the path to the point steered at, m"""
    min_target: float = 0.25
    """the point steered at is at least this far away when the path is, m"""
    turn_in_place: float = 0.25
    """heading error above which the robot turns on the spot, rad"""
    replan_every: int = 8
    """steps between full replans while the path ahead stays clear (it is replanned at once
    when the map blocks it)"""
    step_margin: float = 0.05
    """the step check refuses a forward step that comes nearer than the robot's radius plus
    this to a mapped obstacle point (and nearer than the robot is), m"""
    held_steps: int = 4
    """refusals in a row after which the step check allows half of ``step_margin``"""
    scan: bool = True
    """turn a full circle on the spot before driving, mapping the surroundings (turning adds
    nothing to the path length that SPL counts)"""
    column_filter: int = 0
    """median of each obstacle pixel's reading over the obstacle pixels within this many rows
    of it in its image column (odd; 0: none), :func:`column_median`: a wall seen from afar
    smears over the floor in front of it by its readings' noise, which this divides"""
    obstacle_range: float | None = None
    """obstacle points farther from the robot than this are left off the map, m (0: no
    limit; None: ``range_error / depth_error``, no limit for exact depth)"""
    range_error: float = 0.3
    """the range error (m) up to which obstacle points are mapped when ``obstacle_range`` is
    None: at ``depth_error`` 0.1, 3 m. Farther, a wall's readings smear over the floor in
    front of it, and once the robot is near, the camera (looking ahead and down) cannot see
    that floor to clear it again"""
    floor_scale: bool = True
    """rescale each frame's depth so that the floor it sees lies at the camera's known height
    (:func:`floor_scale`, averaged over frames): a global scale error of the depth (a network's
    metric scale off by 10 %) lifts or sinks the whole floor, which the floor test would read
    as a field of obstacles or as no obstacles at all"""
    edge_filter: float = 0.0
    """readings within ``edge_reach`` columns of a jump in log depth larger than this along
    their image row are dropped before mapping (0: none), :func:`depth_edges`: a network's
    blurred silhouettes put points in the free space beside and behind objects"""
    edge_reach: int = 4
    """how many columns either side of a pixel (and rows below it) ``edge_filter`` looks for
    a jump"""
    edge_rows: bool = False
    """``edge_filter`` also looks down the columns, from pixels that are not floor (an
    object's top blurred into what stands behind it: fans of false obstacles behind it)"""
    bottom_rows: int = 0
    """the image's bottom rows left off the map (0: none): a depth network reads the rows
    beside its padding worst, and the floor there, the nearest the camera sees, is lifted
    into a ring of false obstacles around the robot as it turns"""
    below_floor: float = 0.0
    """a point lower than the floor by more than this many times its tolerance (the height
    that ``depth_error`` and the encoding's rounding can move it by) is no evidence at all,
    neither floor nor obstacle (0: it counts as floor): its ray meets the floor nearer than
    it reads, so the reading is wrong (a network reads a near surface without texture as far
    away), and taken as floor where it lands it would clear the obstacles seen there before"""
    goal_free: bool = False
    """the goal and the cells within the robot's grown radius of it are free for the plan,
    whatever the map holds there: the episode put the goal on free floor, and obstacles the
    map grows over it (a network's false ones beside a wall near the goal) would leave no
    path at all, and the robot standing at the nearest wall towards the goal"""
    floor_memory: float = 0.3
    """weight of each frame's floor scale in the running estimate after the first frame that
    shows floor (1: each frame's alone)"""

    def __post_init__(self) -> None:
        from simdepth.errors import UserError

        if self.depth_filter not in (0, 1) and (
            self.depth_filter < 3 or self.depth_filter % 2 == 0
        ):
            raise UserError(
                f"--depth-filter must be 0 (none) or an odd number of pixels >= 3, got "
                f"{self.depth_filter}"
            )
        if self.depth_error < 0:
            raise UserError(f"--depth-error must be >= 0, got {self.depth_error}")
        if self.column_filter not in (0, 1) and (
            self.column_filter < 3 or self.column_filter % 2 == 0
        ):
            raise UserError(
                f"column_filter must be 0 or an odd number >= 3, got {self.column_filter}"
            )
        if self.edge_filter < 0 or self.edge_reach < 1:
            raise UserError(
                f"--edge-filter must be >= 0 and --edge-reach >= 1, got {self.edge_filter} "
                f"and {self.edge_reach}"
            )
        if self.bottom_rows < 0:
            raise UserError(f"--bottom-rows must be >= 0, got {self.bottom_rows}")
        if self.below_floor < 0:
            raise UserError(f"--below-floor must be >= 0, got {self.below_floor}")
        if (self.obstacle_range is not None and self.obstacle_range < 0) or self.range_error <= 0:
            raise UserError("obstacle_range must be >= 0 (or None) and range_error > 0")

    @property
    def mapped_range(self) -> float:
        """How far from the robot obstacle points are mapped, m (inf: no limit)."""
        if self.obstacle_range is None:
            return self.range_error / self.depth_error if self.depth_error > 0 else math.inf
        return self.obstacle_range if self.obstacle_range > 0 else math.inf
