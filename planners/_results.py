"""Assembling :class:`~quadopt.planning.PlanResult` the same way for every built-in planner."""

from __future__ import annotations

import time

import numpy as np

from quadopt.planning import PlanningProblem, PlanResult, PlanStatus, path_length

from quadopt.planners.pruning import prune

__all__ = ["solved_result", "no_path_result", "coincident_result"]


def coincident_result(problem: PlanningProblem, planner: str, grid_search: bool) -> PlanResult | None:
    """The zero-length solved result when start and goal coincide, else None (then plan as usual)."""
    if not np.array_equal(problem.start, problem.goal):
        return None
    path = np.vstack([problem.start, problem.goal])
    return solved_result(problem, planner, path, 0.0, f"{planner}: start and goal coincide",
                         expansions=0 if grid_search else None)


def solved_result(problem: PlanningProblem, planner: str, path: np.ndarray, planning_time_s: float,
                  message: str, expansions: int | None = None,
                  graph_vertices: int | None = None) -> PlanResult:
    """Prune the dense ``path`` (n, 3), m, and return a solved result."""
    t0 = time.perf_counter()
    waypoints = prune(path, problem.grid)
    pruning_time_s = time.perf_counter() - t0
    return PlanResult(status=PlanStatus.SOLVED, message=message, planner=planner, path=path,
                      waypoints=waypoints, path_length_m=path_length(path),
                      pruned_length_m=path_length(waypoints), planning_time_s=planning_time_s,
                      pruning_time_s=pruning_time_s, expansions=expansions,
                      graph_vertices=graph_vertices)


def no_path_result(planner: str, planning_time_s: float, message: str, expansions: int | None = None,
                   graph_vertices: int | None = None) -> PlanResult:
    """An unsolved result with empty paths."""
    empty = np.zeros((0, 3))
    return PlanResult(status=PlanStatus.NO_PATH, message=message, planner=planner, path=empty,
                      waypoints=empty, path_length_m=float("nan"), pruned_length_m=float("nan"),
                      planning_time_s=planning_time_s, expansions=expansions,
                      graph_vertices=graph_vertices)
