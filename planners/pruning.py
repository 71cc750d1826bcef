"""Waypoint pruning (the report's section 3.1): the fewest line-of-sight waypoints.

From each kept waypoint, jump to the farthest point of the dense path that it sees along
a straight segment that the exact segment test
(:meth:`~quadopt.occupancy.OccupancyGrid.segments_in_collision`, closed obstacles inflated
by the margin, no sampling) finds collision-free; keep that point and repeat. The first and
the last points are always kept. Each jump replaces a stretch of the dense path by a straight
segment between two of its points, so the pruned path is never longer than the dense one.
"""

from __future__ import annotations

import logging

import numpy as np

from quadopt.errors import PlanningError
from quadopt.occupancy import OccupancyGrid

__all__ = ["prune"]

logger = logging.getLogger(__name__)


def prune(path: np.ndarray, grid: OccupancyGrid) -> np.ndarray:
    """Waypoints of ``path`` that keep line of sight, m.

    Args:
        path: dense collision-free path, m, shape (n, 3), n >= 1.
        grid: the occupancy grid whose inflated obstacles and free bounds are tested.
    Returns:
        waypoints, a subsequence of ``path`` with its first and last points, m, shape (m, 3).
    Raises:
        PlanningError: ``path`` is not an (n, 3) array of finite numbers.
    """
    p = np.asarray(path, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0 or not np.all(np.isfinite(p)):
        raise PlanningError(f"pruning: path must be a non-empty (n, 3) array of finite numbers, "
                            f"got shape {np.shape(path)}")
    n = p.shape[0]
    keep = [0]
    i = 0
    while i < n - 1:
        ahead = p[i + 1:]
        visible = ~grid.segments_in_collision(np.broadcast_to(p[i], ahead.shape), ahead)
        if not visible[0]:
            logger.warning("pruning: dense segment %d -> %d (%s -> %s) is in collision",
                           i, i + 1, p[i].tolist(), p[i + 1].tolist())
        # farthest visible point; the next one when none is (keep the dense segment, not invent one)
        j = i + 1 + int(np.flatnonzero(visible)[-1]) if visible.any() else i + 1
        keep.append(j)
        i = j
    return p[keep].copy()
