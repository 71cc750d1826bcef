"""Compiled single-point and single-segment exact collision tests (private).

The same tests as :meth:`~quadopt.occupancy.OccupancyGrid.points_in_collision` and
:meth:`~quadopt.occupancy.OccupancyGrid.segments_in_collision` (closed inflated boxes, the
free bounds; slab test, no sampling), written for one query of scalars so that OMPL's
per-state and per-motion callbacks cost a fraction of a microsecond beyond the call itself.
``tests/test_ompl_planners.py`` checks that they agree with the grid's vectorised tests.
"""

from __future__ import annotations

import numba

from quadopt.occupancy import segment_hits_boxes

__all__ = ["point_free", "segment_free"]


@numba.njit(cache=True, nogil=True)
def point_free(x, y, z, lo, hi, free_lo, free_hi):  # pragma: no cover - compiled
    """True if (x, y, z), m, is inside the closed free bounds and outside every closed box."""
    if x < free_lo[0] or y < free_lo[1] or z < free_lo[2]:
        return False
    if x > free_hi[0] or y > free_hi[1] or z > free_hi[2]:
        return False
    for k in range(lo.shape[0]):
        if lo[k, 0] <= x <= hi[k, 0] and lo[k, 1] <= y <= hi[k, 1] and lo[k, 2] <= z <= hi[k, 2]:
            return False
    return True


@numba.njit(cache=True, nogil=True)
def segment_free(ax, ay, az, bx, by, bz, lo, hi, free_lo, free_hi):  # pragma: no cover - compiled
    """True if the segment a -> b, m, stays in the free bounds and touches no closed box."""
    if not point_free(ax, ay, az, lo, hi, free_lo, free_hi):
        return False
    if not point_free(bx, by, bz, lo, hi, free_lo, free_hi):
        return False
    return not segment_hits_boxes(ax, ay, az, bx, by, bz, lo, hi)
