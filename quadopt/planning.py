"""The planning problem, the planner contract shared by every planner plugin, and its result.

A :class:`PlanningProblem` (world, occupancy, start, goal) is separate from the planner
that solves it, as in OMPL, and the stopping rule (a time limit) is an argument of ``solve``.
A planner is any class registered under the entry-point group ``quadopt.planners`` that
follows :class:`Planner`; it returns a :class:`PlanResult` with the dense path, built with
:func:`solved`, :func:`no_path` or :func:`coincident`. Pruning the path to waypoints is the
next stage of the pipeline (:meth:`PlanResult.pruned`, :mod:`quadopt.pruning`), not the planner's.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from quadopt.errors import ParameterError, PlanningError, as_floats
from quadopt.occupancy import OccupancyGrid, as_resolution
from quadopt.plugin import Params, PluginSpec
from quadopt.pruning import PruningMethod, prune, pruning_method
from quadopt.world import World, load_world

__all__ = ["REPORT_RESOLUTION_M", "REPORT_MARGIN_M", "PlanningProblem", "PlanStatus", "PlanResult",
           "Planner", "path_length", "grid_options", "seeded", "solved", "no_path", "coincident"]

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


def grid_options(world: World, resolution: float | Sequence[float] | np.ndarray | None = None,
                 margin: float | None = None) -> tuple[np.ndarray, float]:
    """The grid resolution (m, shape (3,)) and safety margin (m) of a query: the given values, else
    the world file's, else the report's 0.125 m and 0.3 m. The one home of these defaults.

    Raises:
        ParameterError: a bad resolution, or a margin that is negative, not finite or not one number.
    """
    res = as_resolution(resolution if resolution is not None else
                        (world.resolution if world.resolution is not None else REPORT_RESOLUTION_M))
    m = as_floats(margin if margin is not None else (world.margin if world.margin is not None else REPORT_MARGIN_M),
                  "margin", ParameterError)
    if m.shape != () or isinstance(margin, bool):
        raise ParameterError(f"margin must be one number (m), got {margin!r}")
    m = float(m)
    if not (np.isfinite(m) and m >= 0):
        raise ParameterError(f"margin must be a finite number >= 0 (m), got {m!r}")
    return res, m


def seeded(spec: PluginSpec, params: Mapping[str, Any], seed: int | None) -> dict[str, Any]:
    """``params`` with ``seed`` added when the planner (its ``spec``) declares a ``seed`` parameter and
    none is given (the one seed rule of ``quadopt fly``, ``quadopt plan`` and the studies)."""
    out = dict(params)
    if seed is not None and spec.has_param("seed") and "seed" not in out:
        out["seed"] = seed
    return out


def _query_point(name: str, value: Sequence[float] | np.ndarray | None, world: World) -> np.ndarray:
    if value is None:
        raise PlanningError(f"no {name} given and world {world.name!r} defines none")
    p = as_floats(value, name, PlanningError)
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

    def require_motion(self) -> None:
        """Refuse a query with nothing to fly: start and goal coincide (a planner answers it with
        a path of no length, which no trajectory can follow).

        Raises:
            PlanningError: start and goal coincide.
        """
        if np.array_equal(self.start, self.goal):
            raise PlanningError(f"start and goal coincide at {self.start.tolist()}: there is nothing to fly; give "
                                "another --start or --goal")

    @classmethod
    def from_world(cls, world: World | str | Path, start: Sequence[float] | np.ndarray | None = None,
                   goal: Sequence[float] | np.ndarray | None = None,
                   resolution: float | Sequence[float] | np.ndarray | None = None, margin: float | None = None,
                   bounds_margin: float | None = None) -> PlanningProblem:
        """Pose a query on ``world``; defaults come from the world file, then from the report.

        Args:
            world: the map (or a shipped name or world file, :func:`~quadopt.world.load_world`).
            start: start, m (default: the world's).
            goal: goal, m (default: the world's).
            resolution: grid resolution, m, one value or three (default: :func:`grid_options`).
            margin: obstacle inflation, m (default: :func:`grid_options`).
            bounds_margin: clearance kept from the bounds, m (default: the margin). Where the
                start or goal sits closer to a bound face than this, that face's margin shrinks
                to the point's distance (logged), as in the course's worlds whose start sits
                on the boundary.
        Raises:
            PlanningError: start or goal missing, outside the bounds, or inside an inflated obstacle.
        """
        world = load_world(world)
        res, margin = grid_options(world, resolution, margin)
        s = _query_point("start", start if start is not None else world.start, world)
        g = _query_point("goal", goal if goal is not None else world.goal, world)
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
    """What a planner returns (build it with :func:`solved`, :func:`no_path` or :func:`coincident`),
    and, after the pruning stage (:meth:`pruned`), its waypoints.

    Attributes:
        status: solved or no_path.
        message: a sentence on the outcome.
        planner: registered planner name.
        path: dense path from start to goal, m, shape (n, 3); (0, 3) when unsolved.
        path_length_m: length of ``path``, m (NaN when unsolved).
        planning_time_s: search time, s, excluding one-time compilation.
        expansions: nodes expanded (grid search) or None.
        graph_vertices: vertices in the planner's graph (sampling planners) or None.
        waypoints: pruned waypoints (first = start, last = goal), m, shape (m, 3); None until
            the pruning stage ran, (0, 3) when unsolved.
        pruned_length_m: length of ``waypoints``, m (NaN until pruned or when unsolved).
        pruning_time_s: time spent pruning, s.
        pruning: the pruning method applied (None until pruned).
    """

    status: PlanStatus
    message: str
    planner: str
    path: np.ndarray
    path_length_m: float
    planning_time_s: float
    expansions: int | None = None
    graph_vertices: int | None = None
    waypoints: np.ndarray | None = None
    pruned_length_m: float = float("nan")
    pruning_time_s: float = 0.0
    pruning: PruningMethod | None = None

    @property
    def success(self) -> bool:
        """True when solved."""
        return self.status is PlanStatus.SOLVED

    def pruned(self, grid: OccupancyGrid, method: PruningMethod = PruningMethod.FEWEST) -> PlanResult:
        """This result with its dense path pruned to waypoints on ``grid`` by ``method``.

        A solved path that touches an inflated obstacle of ``grid`` or leaves its bounds is no
        solution (a planner that broke its contract): the result is NO_PATH, its message says
        where, and a warning is logged.
        """
        method = pruning_method(method, "pruning: method")
        if self.success:
            p = self.path
            hit = np.flatnonzero(grid.segments_in_collision(p[:-1], p[1:]) if p.shape[0] > 1
                                 else grid.points_in_collision(p))
            if hit.size:
                i = int(hit[0])
                where = (f"its point {p[0].tolist()} is inside an obstacle inflated by the margin or outside the "
                         "bounds" if p.shape[0] == 1 else
                         f"its segment {i} ({p[i].tolist()} -> {p[i + 1].tolist()}) touches an obstacle inflated by "
                         f"the margin or leaves the bounds ({hit.size} of {p.shape[0] - 1} segments do)")
                why = f"{self.planner} returned a path that is not a solution: {where}"
                logger.warning("planning: %s", why)
                bad = no_path(self.planner, self.planning_time_s, why, self.expansions, self.graph_vertices)
                return dataclasses.replace(bad, waypoints=np.zeros((0, 3)), pruning=method)
        if not self.success:
            return dataclasses.replace(self, waypoints=np.zeros((0, 3)), pruning=method)
        t0 = time.perf_counter()
        w = prune(self.path, grid, method)
        return dataclasses.replace(self, waypoints=w, pruned_length_m=path_length(w),
                                   pruning_time_s=time.perf_counter() - t0, pruning=method)


def solved(planner: str, path: np.ndarray, planning_time_s: float, message: str, expansions: int | None = None,
           graph_vertices: int | None = None) -> PlanResult:
    """A solved result of ``planner`` with the dense ``path`` (n, 3), m, found in ``planning_time_s`` (s),
    a ``message``, and the counters the planner has: ``expansions`` (graph search) and
    ``graph_vertices`` (sampling planners).

    Raises:
        PlanningError: ``path`` is not an (n, 3) array of finite numbers with n >= 1.
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0 or not np.all(np.isfinite(p)):
        raise PlanningError(f"{planner}: a solved path must be a non-empty (n, 3) array of finite numbers, "
                            f"got shape {np.shape(path)}")
    return PlanResult(status=PlanStatus.SOLVED, message=message, planner=planner, path=p,
                      path_length_m=path_length(p), planning_time_s=float(planning_time_s), expansions=expansions,
                      graph_vertices=graph_vertices)


def no_path(planner: str, planning_time_s: float, message: str, expansions: int | None = None,
            graph_vertices: int | None = None) -> PlanResult:
    """An unsolved result of ``planner`` (empty path) after ``planning_time_s`` (s), with a ``message``
    saying why and the counters ``expansions`` and ``graph_vertices`` when known."""
    return PlanResult(status=PlanStatus.NO_PATH, message=message, planner=planner, path=np.zeros((0, 3)),
                      path_length_m=float("nan"), planning_time_s=float(planning_time_s), expansions=expansions,
                      graph_vertices=graph_vertices)


def coincident(problem: PlanningProblem, planner: str, grid_search: bool) -> PlanResult | None:
    """The zero-length solved result when the start equals the goal, else None (then plan as usual).

    Args:
        problem: the query.
        planner: registered planner name.
        grid_search: report 0 expansions (a graph search) rather than None.
    """
    if not np.array_equal(problem.start, problem.goal):
        return None
    return solved(planner, np.vstack([problem.start, problem.goal]), 0.0, f"{planner}: start and goal coincide",
                  expansions=0 if grid_search else None)


@runtime_checkable
class Planner(Protocol):
    """The planner contract.

    A planner class is registered in the entry-point group ``quadopt.planners``, takes its
    tunable parameters (declared in ``spec.params``) as keyword arguments, validated by
    ``spec.bind``, and answers :meth:`solve` for any :class:`PlanningProblem` with the dense
    path. It must return ``no_path`` rather than raise when no path is found. The pipeline
    prunes the path (:meth:`PlanResult.pruned`), so every planner's waypoints mean the same thing.
    """

    spec: ClassVar[PluginSpec]
    #: Its validated parameters, ``self.spec.bind(params)`` of the constructor's keyword arguments.
    params: Params

    def solve(self, problem: PlanningProblem, time_limit: float | None = None) -> PlanResult:
        """Plan from ``problem.start`` to ``problem.goal`` within ``time_limit`` seconds (None: the
        planner's own default, documented in its class)."""
        ...
