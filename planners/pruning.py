"""Waypoint pruning (the report's section 3.1): the fewest line-of-sight waypoints.

The report keeps, from each waypoint, as much of the dense path as line of sight allows. Done
greedily (jump to the farthest visible point) that is not always the fewest waypoints, because
visibility along a path is not monotone; here the pruned path is the subsequence of the dense
path with the *fewest* waypoints whose every segment is collision-free under the exact segment
test (closed obstacles inflated by the margin, slab test, no sampling), and among those the
shortest. It is found by dynamic programming over the dense path's points in a compiled kernel.
The first and last points are always kept; every segment joins two points of the dense path and
replaces the stretch between them, so the pruned path is never longer than the dense one.
"""

from __future__ import annotations

import logging

import numba
import numpy as np

from quadopt.errors import PlanningError
from quadopt.occupancy import OccupancyGrid, segment_hits_boxes

__all__ = ["prune"]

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


def prune(path: np.ndarray, grid: OccupancyGrid) -> np.ndarray:
    """The fewest (then shortest) line-of-sight waypoints of ``path``, m.

    Args:
        path: dense collision-free path, m, shape (n, 3), n >= 1, inside the grid's free bounds.
        grid: the occupancy grid whose inflated obstacles are tested.
    Returns:
        waypoints, a subsequence of ``path`` with its first and last points, m, shape (m, 3).
    Raises:
        PlanningError: ``path`` is not an (n, 3) array of finite numbers.
    """
    p = np.ascontiguousarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0 or not np.all(np.isfinite(p)):
        raise PlanningError(f"pruning: path must be a non-empty (n, 3) array of finite numbers, "
                            f"got shape {np.shape(path)}")
    n = p.shape[0]
    if n == 1:
        return p.copy()
    pred = np.zeros(n, dtype=np.int64)
    bad = _fewest_visible(p, np.ascontiguousarray(grid.inflated_lower), np.ascontiguousarray(grid.inflated_upper),
                          pred)
    if bad:
        logger.warning("pruning: %d segment(s) of the dense path are in collision; kept as they are", bad)
    chain = [n - 1]
    while chain[-1] != 0:
        chain.append(int(pred[chain[-1]]))
    return p[chain[::-1]].copy()
