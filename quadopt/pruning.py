"""Waypoint pruning (the report's section 3.1), a stage of the pipeline between planner and generator.

Planners return a dense path; the pipeline (and ``quadopt plan``) prunes it with one of the
:class:`PruningMethod` methods, so every planner's waypoints mean the same thing:

- ``fewest`` (default): the subsequence of the dense path with the *fewest* waypoints whose every
  segment is collision-free under the exact segment test (closed obstacles inflated by the
  margin, slab test, no sampling), and among those the shortest; dynamic programming over the
  dense path's points in a compiled kernel.
- ``greedy``: the report's procedure: from each kept waypoint, walk along the dense path while
  line of sight holds and keep the last visible point. Visibility along a path is not
  monotone, so this is not always the fewest.
- ``none``: the dense path itself.

The first and last points are always kept; every segment joins two points of the dense path and
replaces the stretch between them, so the pruned path is never longer than the dense one.
"""

from __future__ import annotations

import enum
import logging
from typing import Any

import numba
import numpy as np

from quadopt.errors import PlanningError, QuadoptError
from quadopt.occupancy import OccupancyGrid, segment_hits_boxes

__all__ = ["PruningMethod", "prune", "pruning_method"]


class PruningMethod(enum.StrEnum):
    """How a dense path becomes waypoints."""

    FEWEST = "fewest"
    """The fewest line-of-sight waypoints (then the shortest), exact dynamic programming."""
    GREEDY = "greedy"
    """The report's greedy pass: keep the farthest visible point of the path, then repeat."""
    NONE = "none"
    """No pruning: every point of the dense path is a waypoint."""

logger = logging.getLogger(__name__)


@numba.njit(cache=True, nogil=True)
def _fewest_visible(p, lo, hi, pred):  # pragma: no cover - compiled
    """Fill ``pred`` with the predecessor of each point on the fewest-hop, then shortest, visible chain.

    Consecutive dense points are always linked (the dense path is the fallback). Returns the
    number of consecutive dense segments that the exact test finds in collision.
    """
    n = p.shape[0]
    hops = np.full(n, n + 1, dtype=np.int64)
    length = np.full(n, np.inf)
    hops[0] = 0
    length[0] = 0.0
    bad = 0
    for j in range(1, n):
        for i in range(j):
            h = hops[i] + 1
            if h > hops[j]:
                continue
            d = np.sqrt((p[j, 0] - p[i, 0]) ** 2 + (p[j, 1] - p[i, 1]) ** 2 + (p[j, 2] - p[i, 2]) ** 2)
            if h == hops[j] and length[i] + d >= length[j]:
                continue
            hit = segment_hits_boxes(p[i, 0], p[i, 1], p[i, 2], p[j, 0], p[j, 1], p[j, 2], lo, hi)
            if hit and i == j - 1:
                bad += 1
                hit = False
            if not hit:
                hops[j] = h
                length[j] = length[i] + d
                pred[j] = i
    return bad


@numba.njit(cache=True, nogil=True)
def _greedy_visible(p, lo, hi, keep):  # pragma: no cover - compiled
    """The report's pass: from each kept point, the farthest point reached while every point
    before it stays visible; fills ``keep`` (indices) and returns how many."""
    n = p.shape[0]
    m = 0
    keep[m] = 0
    m += 1
    i = 0
    while i < n - 1:
        j = i + 1
        while j + 1 < n and not segment_hits_boxes(p[i, 0], p[i, 1], p[i, 2], p[j + 1, 0], p[j + 1, 1],
                                                   p[j + 1, 2], lo, hi):
            j += 1
        keep[m] = j
        m += 1
        i = j
    return m


def pruning_method(value: Any, name: str, error: type[QuadoptError] = PlanningError) -> PruningMethod:
    """``value`` (a :class:`PruningMethod` or its name) as a PruningMethod, or ``error`` naming
    ``name`` and the choices."""
    try:
        return PruningMethod(value)
    except ValueError:
        raise error(f"{name} must be one of {[m.value for m in PruningMethod]}, got {value!r}") from None


def prune(path: np.ndarray, grid: OccupancyGrid, method: PruningMethod = PruningMethod.FEWEST) -> np.ndarray:
    """Waypoints of the dense ``path``, m, by ``method`` (default: the fewest line-of-sight waypoints).

    Args:
        path: dense collision-free path, m, shape (n, 3), n >= 1, inside the grid's free bounds.
        grid: the occupancy grid whose inflated obstacles are tested.
        method: a :class:`PruningMethod` (or its value).
    Returns:
        waypoints, a subsequence of ``path`` with its first and last points, m, shape (m, 3).
    Raises:
        PlanningError: ``path`` is not an (n, 3) array of finite numbers, or an unknown method.
    """
    p = np.ascontiguousarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0 or not np.all(np.isfinite(p)):
        raise PlanningError(f"pruning: path must be a non-empty (n, 3) array of finite numbers, "
                            f"got shape {np.shape(path)}")
    method = pruning_method(method, "pruning: method")
    n = p.shape[0]
    if n == 1 or method is PruningMethod.NONE:
        return p.copy()
    lo = np.ascontiguousarray(grid.inflated_lower)
    hi = np.ascontiguousarray(grid.inflated_upper)
    if method is PruningMethod.GREEDY:
        keep = np.empty(n, dtype=np.int64)
        return p[keep[:_greedy_visible(p, lo, hi, keep)]].copy()
    pred = np.zeros(n, dtype=np.int64)
    bad = _fewest_visible(p, lo, hi, pred)
    if bad:
        logger.warning("pruning: %d segment(s) of the dense path are in collision; kept as they are", bad)
    chain = [n - 1]
    while chain[-1] != 0:
        chain.append(int(pred[chain[-1]]))
    return p[chain[::-1]].copy()
