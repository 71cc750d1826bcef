"""Grid A*, the reference planner (the report's section 3): optimal on the 26-connected voxel graph.

The graph is the one of :mod:`quadopt.planners._voxel_graph`: free voxels of the occupancy grid,
26 moves with Euclidean step costs scaled by the per-axis resolution, no corner cutting
(a move needs every voxel of its bounding box free), and the start and goal points joined
to the nearest visible free voxel centres. The heuristic, the Euclidean distance to the goal
point in metres, is consistent, so the first time the best goal connection leaves the open
list its cost is optimal. The search runs in the compiled kernel of
:mod:`quadopt.planners._astar_kernel`; compilation is cached on disk and done before the clock starts.
With a time limit the kernel runs in slices of expansions and the clock is read between them;
a search cut short is ``no_path`` ("time limit reached"). A start equal to the goal is a
zero-length path.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from quadopt.errors import PlanningError
from quadopt.planners import _astar_kernel as K
from quadopt.planners._voxel_graph import DIRECTIONS, SEARCH_BYTES_PER_VOXEL, VoxelGraph, build_graph
from quadopt.planning import PlanningProblem, PlanResult, coincident, no_path, solved
from quadopt.plugin import ParamSpec, PluginSpec
from quadopt.world import World

__all__ = ["GridAStar", "SearchOutcome", "search"]

logger = logging.getLogger(__name__)

# Expansions per kernel call between clock checks when a time limit is set.
_SLICE = 250_000


_compiled = False


def warm_up() -> None:
    """Compile (or load from the on-disk cache) the kernel by searching a 3x3x3 grid."""
    global _compiled
    if _compiled:
        return
    w = World.empty([0, 0.3, 0, 0.3, 0, 0.3], name="warm-up")
    prob = PlanningProblem.from_world(w, start=[0.05, 0.05, 0.05], goal=[0.25, 0.25, 0.25], resolution=0.1, margin=0.0)
    search(build_graph(prob), prob.goal)
    _compiled = True


@dataclass(frozen=True, slots=True)
class SearchOutcome:
    """Raw outcome of :func:`search`.

    Attributes:
        code: kernel return code (FOUND, EXHAUSTED or BUDGET).
        nodes: flat voxel nodes from the start connection to the goal connection, shape (k,).
        cost_m: start-to-goal cost, m (inf unless found).
        expansions: nodes expanded.
    """

    code: int
    nodes: np.ndarray
    cost_m: float
    expansions: int


def search(graph: VoxelGraph, goal: np.ndarray, deadline: float | None = None) -> SearchOutcome:
    """A* on ``graph`` towards ``goal`` (3,), m; stops at ``deadline`` (perf_counter s) if given."""
    n = graph.free.shape[0]
    try:
        mask = graph.free.copy()
        g = np.empty(n, dtype=np.float64)
        parent = np.empty(n, dtype=np.uint8)
        heap = np.empty(n, dtype=np.int32)
        key = np.empty(n, dtype=np.float64)
        pos = np.empty(n, dtype=np.int32)
    except MemoryError:  # under the limit, but the machine has less free
        raise PlanningError(f"astar: not enough memory to search {n} voxels ({n * SEARCH_BYTES_PER_VOXEL / 1e9:.1f} "
                            "GB); choose a coarser resolution") from None
    mask[graph.goal_nodes] |= K.GOAL
    state = np.array([0, -1, 0, 0], dtype=np.int64)
    best = np.array([np.inf])
    small = [np.array(a, dtype=dt) for a, dt in (   # fresh writable copies: one compiled signature
        (graph.strides, np.int64), (graph.offsets, np.int64), (DIRECTIONS, np.int64),
        (graph.step_cost_m, np.float64), (graph.need_bits, np.int64),
        (graph.padded_origin, np.float64), (graph.grid.resolution, np.float64), (goal, np.float64),
        (graph.start_nodes, np.int64), (graph.start_cost_m, np.float64),
        (graph.goal_nodes, np.int64), (graph.goal_cost_m, np.float64))]
    args = (mask, *small, g, parent, heap, key, pos, state, best)
    budget = n + 1 if deadline is None else _SLICE
    while True:
        code = K.astar_search(*args, budget)
        if code != K.BUDGET or time.perf_counter() >= deadline:  # type: ignore[operator]
            break
    nodes = np.zeros(0, dtype=np.int64)
    if code == K.FOUND:
        buf = np.empty(int(state[K.I_EXPANSIONS]) + 1, dtype=np.int64)
        nodes = buf[:K.trace_back(parent, graph.offsets, int(state[K.I_BEST_NODE]), buf)].copy()
    return SearchOutcome(code, nodes, float(best[0]), int(state[K.I_EXPANSIONS]))


class GridAStar:
    """Optimal 26-connected grid A* with no corner cutting (compiled).

    Args:
        **params: the parameters of ``spec``: ``connect_radius``, the largest Chebyshev radius
            (voxels) around the voxel containing the start (goal) searched for free voxel
            centres it sees; the smallest radius with any is used.
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="astar",
        description="grid A*, 26-connected, no corner cutting, optimal on the voxel graph (compiled)",
        params=(ParamSpec("connect_radius", 3, low=1, high=10,
                          description="search radius for the start/goal connection, voxels"),),
        capabilities=frozenset({"optimal", "complete", "deterministic", "grid"}),
    )

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)

    def solve(self, problem: PlanningProblem, time_limit: float | None = None) -> PlanResult:
        """Plan from ``problem.start`` to ``problem.goal``; ``time_limit`` in s (None: none).

        Raises:
            PlanningError: the start or goal sees no free voxel within ``connect_radius``, or
                the time limit is not positive.
        """
        if time_limit is not None and not time_limit > 0:
            raise PlanningError(f"astar: time_limit must be > 0 s or None, got {time_limit!r}")
        warm_up()
        t0 = time.perf_counter()
        same = coincident(problem, self.spec.name, grid_search=True)
        if same is not None:
            return same
        graph = build_graph(problem, self.params.connect_radius)
        deadline = None if time_limit is None else t0 + float(time_limit)
        out = search(graph, problem.goal, deadline)
        elapsed = time.perf_counter() - t0
        name = self.spec.name
        if out.code == K.FOUND:
            path = graph.dense_path(out.nodes, problem.start, problem.goal)
            msg = f"astar: path of {out.cost_m:.3f} m through {out.nodes.size} voxels, {out.expansions} expansions"
            logger.info(msg)
            return solved(name, path, elapsed, msg, expansions=out.expansions)
        if out.code == K.EXHAUSTED:
            msg = (f"astar: no path from start {problem.start.tolist()} to goal {problem.goal.tolist()} "
                   f"at {graph.grid.resolution.tolist()} m resolution and {graph.grid.margin:g} m margin "
                   f"({out.expansions} voxels reachable)")
        else:
            msg = f"astar: time limit {time_limit:g} s reached after {out.expansions} expansions"
        logger.info(msg)
        return no_path(name, elapsed, msg, expansions=out.expansions)
