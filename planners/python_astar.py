"""Plain-Python grid A* (heapq) on exactly the graph of :mod:`quadopt.planners.grid_astar`.

Same nodes, moves, corner rule, step costs, start/goal connections and heuristic
(:mod:`quadopt.planners._voxel_graph`), no compiled code: the benchmark's baseline for the compiled
kernel's speed and an independent check of its cost. Not registered as a plugin.
"""

from __future__ import annotations

import heapq
import logging
import math
import time
from typing import Any, ClassVar

import numpy as np

from quadopt.planners._voxel_graph import DIRECTIONS, VoxelGraph, build_graph
from quadopt.planners.grid_astar import GridAStar
from quadopt.planning import PlanningProblem, PlanResult, coincident, no_path, solved
from quadopt.plugin import PluginSpec

__all__ = ["PythonAStar", "python_search"]

logger = logging.getLogger(__name__)


def python_search(graph: VoxelGraph, goal: np.ndarray) -> tuple[list[int], float, int]:
    """A* with a heapq open list (lazy deletion) on ``graph`` towards ``goal`` (3,), m.

    Returns:
        flat nodes from the start connection to the goal connection (empty if none), their
        start-to-goal cost in m (inf if none), and the number of expansions.
    """
    free = graph.free.tobytes()
    sx, sy, _ = (int(s) for s in graph.strides)
    ox, oy, oz = (float(v) for v in graph.padded_origin)
    rx, ry, rz = (float(v) for v in graph.grid.resolution)
    gx, gy, gz = (float(v) for v in goal)
    moves = [(int(off), float(c), [int(x) for x in chk[:n]], int(d[0]), int(d[1]), int(d[2]))
             for off, c, chk, n, d in zip(graph.offsets, graph.step_cost_m, graph.checks,
                                          graph.n_checks, DIRECTIONS)]
    to_goal = {int(v): float(c) for v, c in zip(graph.goal_nodes, graph.goal_cost_m)}

    def h(v: int) -> float:
        i, rem = divmod(v, sx)
        j, k = divmod(rem, sy)
        return math.sqrt((ox + (i + 0.5) * rx - gx) ** 2 + (oy + (j + 0.5) * ry - gy) ** 2
                         + (oz + (k + 0.5) * rz - gz) ** 2)

    g: dict[int, float] = {}
    parent: dict[int, int] = {}
    closed = bytearray(len(free))
    heap: list[tuple[float, int]] = []
    for v, c in zip(graph.start_nodes, graph.start_cost_m):
        v, c = int(v), float(c)
        g[v] = c
        parent[v] = -1
        heapq.heappush(heap, (c + h(v), v))
    best, best_node, expansions = math.inf, -1, 0
    while heap:
        f, u = heap[0]
        if f >= best:
            break
        heapq.heappop(heap)
        if closed[u]:
            continue
        closed[u] = 1
        expansions += 1
        gu = g[u]
        if u in to_goal and gu + to_goal[u] < best:
            best, best_node = gu + to_goal[u], u
        for off, c, chk, _dx, _dy, _dz in moves:
            v = u + off
            if not free[v] or closed[v]:
                continue
            if any(not free[u + o] for o in chk):
                continue
            ng = gu + c
            if ng < g.get(v, math.inf):
                g[v] = ng
                parent[v] = u
                heapq.heappush(heap, (ng + h(v), v))
    if best_node < 0:
        return [], math.inf, expansions
    nodes = [best_node]
    while parent[nodes[-1]] >= 0:
        nodes.append(parent[nodes[-1]])
    return nodes[::-1], best, expansions


class PythonAStar:
    """The plain-Python twin of :class:`quadopt.planners.grid_astar.GridAStar` (benchmark baseline).

    Args:
        **params: those of ``astar`` (``connect_radius``, voxels).
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="astar-python",
        description="grid A* in plain Python (heapq) on the same graph as astar; baseline",
        params=GridAStar.spec.params,
        capabilities=GridAStar.spec.capabilities,
    )

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)

    def solve(self, problem: PlanningProblem, time_limit: float | None = None) -> PlanResult:
        """Plan from ``problem.start`` to ``problem.goal``; ``time_limit`` (s) is ignored (the
        search runs to the end)."""
        t0 = time.perf_counter()
        same = coincident(problem, self.spec.name, grid_search=True)
        if same is not None:
            return same
        graph = build_graph(problem, self.params.connect_radius)
        nodes, cost, expansions = python_search(graph, problem.goal)
        elapsed = time.perf_counter() - t0
        if not nodes:
            msg = f"astar-python: no path ({expansions} voxels reachable)"
            return no_path(self.spec.name, elapsed, msg, expansions=expansions)
        path = graph.dense_path(np.asarray(nodes, dtype=np.int64), problem.start, problem.goal)
        msg = f"astar-python: path of {cost:.3f} m, {expansions} expansions"
        return solved(self.spec.name, path, elapsed, msg, expansions=expansions)
