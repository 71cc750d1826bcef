"""The planning problem and the planner contract shared by every planner plugin.

A :class:`PlanningProblem` (world, occupancy, start, goal) is separate from the planner
that solves it, as in OMPL. A planner is any class registered under the entry-point group
``quadopt.planners`` that follows :class:`Planner`; it returns a :class:`PlanResult`.
"""

from __future__ import annotations

import enum
import logging
from dataclasses import dataclass
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from quadopt.errors import PlanningError
from quadopt.occupancy import OccupancyGrid, as_resolution
from quadopt.plugin import PluginSpec
from quadopt.world import World

__all__ = ["REPORT_RESOLUTION_M", "REPORT_MARGIN_M", "PlanningProblem", "PlanStatus", "PlanResult",
           "Planner", "path_length"]

logger = logging.getLogger(__name__)

#: The report's grid resolution (section 3), m.
REPORT_RESOLUTION_M = 0.125
#: The report's safety margin (section 3), m.
REPORT_MARGIN_M = 0.3

_FACES = ("xmin", "xmax", "ymin", "ymax", "zmin", "zmax")


def path_length(points: np.ndarray) -> float:
    """Length of the polyline ``points`` (n, 3), m; NaN for an empty path."""
    p = np.asarray(points, dtype=float)
    if p.shape[0] == 0:
        return float("nan")
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def _query_point(name: str, value: np.ndarray | None, world: World) -> np.ndarray:
    if value is None:
        raise PlanningError(f"no {name} given and world {world.name!r} defines none")
    p = np.asarray(value, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise PlanningError(f"{name} must be three finite numbers (x, y, z in m), got {value!r}")
    for a in range(3):
        if p[a] < world.bounds_lower[a] or p[a] > world.bounds_upper[a]:
            face, bound = (_FACES[2 * a], world.bounds_lower[a]) if p[a] < world.bounds_lower[a] \
                else (_FACES[2 * a + 1], world.bounds_upper[a])
            raise PlanningError(f"{name} {p.tolist()} lies outside the bounds of world {world.name!r}: "
                                f"{'xyz'[a]} = {p[a]:g} beyond {face} = {bound:g}")
    return p


@dataclass(frozen=True, eq=False)
class PlanningProblem:
    """A start-goal query on the occupancy of a world.

    Attributes:
        grid: occupancy grid (resolution, margin, inflated obstacles).
        start: start position, m, shape (3,).
        goal: goal position, m, shape (3,).
    """

    grid: OccupancyGrid
    start: np.ndarray
    goal: np.ndarray

    @property
    def world(self) -> World:
        """The world the grid was built from."""
        return self.grid.world

    @classmethod
    def from_world(cls, world: World, start: np.ndarray | None = None, goal: np.ndarray | None = None,
                   resolution: float | np.ndarray | None = None, margin: float | None = None,
                   bounds_margin: float | None = None) -> PlanningProblem:
        """Pose a query on ``world``; defaults come from the world file, then from the report.

        Args:
            world: the map.
            start: start, m (default: the world's).
            goal: goal, m (default: the world's).
            resolution: grid resolution, m, one value or three (default: world's, else 0.125).
            margin: obstacle inflation, m (default: world's, else 0.3).
            bounds_margin: clearance kept from the bounds, m (default: the margin). Where the
                start or goal sits closer to a bound face than this, that face's margin shrinks
                to the point's distance (logged), as in the course's worlds whose start sits
                on the boundary.
        Raises:
            PlanningError: start or goal missing, outside the bounds, or inside an inflated obstacle.
        """
        res = as_resolution(resolution if resolution is not None else
                            (world.resolution if world.resolution is not None else REPORT_RESOLUTION_M))
        margin = float(margin if margin is not None else (world.margin if world.margin is not None
                                                           else REPORT_MARGIN_M))
        s = _query_point("start", start if start is not None else world.start, world)
        g = _query_point("goal", goal if goal is not None else world.goal, world)
        if not (np.isfinite(margin) and margin >= 0):
            raise PlanningError(f"margin must be a finite number >= 0 (m), got {margin!r}")
        for name, p in (("start", s), ("goal", g)):
            inside = np.all((p >= world.blocks_lower - margin) & (p <= world.blocks_upper + margin), axis=1)
            if inside.any():
                k = int(np.argmax(inside))
                lo, hi = world.blocks_lower[k], world.blocks_upper[k]
                ext = [float(v) for pair in zip(lo, hi) for v in pair]
                raise PlanningError(f"{name} {p.tolist()} lies inside obstacle blocks[{k}] (extents {ext}) "
                                    f"of world {world.name!r} inflated by the {margin:g} m margin")
        requested = np.full(6, margin if bounds_margin is None else float(bounds_margin))
        dist = np.empty((2, 6))
        for i, p in enumerate((s, g)):
            dist[i, 0::2] = p - world.bounds_lower
            dist[i, 1::2] = world.bounds_upper - p
        bm = np.minimum(requested, dist.min(axis=0))
        reduced = np.flatnonzero(bm < requested)
        if reduced.size:
            logger.warning("planning: start or goal lies within the %g m bounds margin of world %r; margin reduced "
                           "on %s", requested[0], world.name,
                           ", ".join(f"{_FACES[f]} to {bm[f]:.3f} m" for f in reduced))
        grid = OccupancyGrid.build(world, res, margin, bounds_margin=bm)
        return cls(grid=grid, start=s, goal=g)


class PlanStatus(enum.Enum):
    """Outcome of a planning query."""

    SOLVED = "solved"
    """A collision-free path from start to goal was found."""
    NO_PATH = "no_path"
    """No path exists (grid search exhausted) or none was found within the time limit."""


@dataclass(frozen=True, eq=False)
class PlanResult:
    """What a planner returns.

    Attributes:
        status: solved or no_path.
        message: a sentence on the outcome.
        planner: registered planner name.
        path: dense path from start to goal, m, shape (n, 3); (0, 3) when unsolved.
        waypoints: pruned waypoints (first = start, last = goal), m, shape (m, 3).
        path_length_m: length of ``path``, m (NaN when unsolved).
        pruned_length_m: length of ``waypoints``, m (NaN when unsolved).
        planning_time_s: search time, s, excluding one-time compilation.
        pruning_time_s: time spent pruning, s.
        expansions: nodes expanded (grid search) or None.
        graph_vertices: vertices in the planner's graph (sampling planners) or None.
    """

    status: PlanStatus
    message: str
    planner: str
    path: np.ndarray
    waypoints: np.ndarray
    path_length_m: float
    pruned_length_m: float
    planning_time_s: float
    pruning_time_s: float = 0.0
    expansions: int | None = None
    graph_vertices: int | None = None

    @property
    def success(self) -> bool:
        """True when solved."""
        return self.status is PlanStatus.SOLVED


@runtime_checkable
class Planner(Protocol):
    """The planner contract.

    A planner class is registered in the entry-point group ``quadopt.planners``, takes its
    tunable parameters (declared in ``spec.params``) as keyword arguments, and answers
    :meth:`solve` for any :class:`PlanningProblem`. It must return ``no_path`` rather than
    raise when no path is found, and prune its dense path with
    :func:`quadopt.planners.pruning.prune` so every planner's waypoints mean the same thing.
    """

    spec: ClassVar[PluginSpec]

    def solve(self, problem: PlanningProblem, time_limit: float | None = None) -> PlanResult:
        """Plan from ``problem.start`` to ``problem.goal`` within ``time_limit`` seconds."""
        ...
