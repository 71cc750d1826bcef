"""Collision-free convex corridors around straight segments, as half-spaces ``n . x <= c``.

For a segment that misses every inflated obstacle (an axis-aligned box), the corridor is
the intersection of

- a leash box: the segment's bounding box grown by ``leash`` (keeps the piece near its
  segment), clipped to the grid's free bounds;
- for every inflated obstacle that meets the leash box, one separating plane: of the six
  separating-axis candidates of a segment and a box (the three box axes and the segment
  direction crossed with each), the one with the widest gap, placed on the box side and
  moved towards the segment by ``min(gap / 2, buffer)``.

Every point of the corridor is inside the leash box and on the free side of the plane of
every obstacle that reaches into the leash box, so the corridor is collision-free; the
segment lies inside it, so a piece confined to it is always possible (resting at the
waypoints). Planes only bound one side, unlike a tube around the segment, so a segment
that grazes a corner still leaves the curve room on the other side.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadopt.occupancy import OccupancyGrid

__all__ = ["Corridors", "safe_corridors"]


@dataclass(frozen=True, slots=True)
class Corridors:
    """Half-spaces ``normals[j] . x <= offsets[j]`` of the corridor of segment ``owner[j]``.

    Attributes:
        normals: unit normals, shape (R, 3).
        offsets: m, shape (R,).
        owner: index of the segment each half-space belongs to, shape (R,).
    """

    normals: np.ndarray
    offsets: np.ndarray
    owner: np.ndarray


def safe_corridors(grid: OccupancyGrid, p0: np.ndarray, p1: np.ndarray, leash: np.ndarray | float,
                   buffer: float) -> Corridors:
    """Corridors of the collision-free segments ``p0[i] -> p1[i]`` (m, shape (m, 3)).

    Args:
        grid: inflated obstacles and free bounds.
        p0, p1: segment ends, m, shape (m, 3).
        leash: growth of each segment's bounding box, m, scalar or shape (m,).
        buffer: largest inward shift of an obstacle's plane, m (at most half the gap).
    """
    a = np.atleast_2d(np.asarray(p0, dtype=float))
    b = np.atleast_2d(np.asarray(p1, dtype=float))
    m = a.shape[0]
    lea = np.broadcast_to(np.asarray(leash, dtype=float), (m,))
    lo = np.maximum(np.minimum(a, b) - lea[:, None], grid.free_lower)
    hi = np.minimum(np.maximum(a, b) + lea[:, None], grid.free_upper)
    eye = np.eye(3)
    # leash box faces: x_i <= hi_i and -x_i <= -lo_i
    normals = [np.broadcast_to(eye, (m, 3, 3)).reshape(-1, 3), np.broadcast_to(-eye, (m, 3, 3)).reshape(-1, 3)]
    offsets = [hi.ravel(), -lo.ravel()]
    owner = [np.repeat(np.arange(m), 3), np.repeat(np.arange(m), 3)]

    blo, bhi = grid.inflated_lower, grid.inflated_upper
    if blo.shape[0]:
        near = np.all((blo[None] <= hi[:, None]) & (bhi[None] >= lo[:, None]), axis=2)  # (m, nb)
        si, bi = np.nonzero(near)
        if si.size:
            d = b[si] - a[si]
            axes = np.concatenate([np.broadcast_to(eye, (si.size, 3, 3)), np.cross(d[:, None, :], eye[None])], axis=1)
            norm = np.linalg.norm(axes, axis=2)
            ok = norm > 1e-12 * np.maximum(np.linalg.norm(d, axis=1), 1e-300)[:, None]
            axes = axes / np.where(ok, norm, 1.0)[:, :, None]
            centre = 0.5 * (blo[bi] + bhi[bi])
            half = 0.5 * (bhi[bi] - blo[bi])
            pa = np.einsum("kjc,kc->kj", axes, a[si])
            pb = np.einsum("kjc,kc->kj", axes, b[si])
            pc = np.einsum("kjc,kc->kj", axes, centre)
            rad = np.einsum("kjc,kc->kj", np.abs(axes), half)
            seg_lo, seg_hi = np.minimum(pa, pb), np.maximum(pa, pb)
            gap_up = (pc - rad) - seg_hi  # box on the + side
            gap_dn = seg_lo - (pc + rad)  # box on the - side
            gap = np.where(ok, np.maximum(gap_up, gap_dn), -np.inf)
            j = np.argmax(gap, axis=1)
            k = np.arange(si.size)
            g = gap[k, j]
            valid = g > 0  # a segment touching the box has no separating plane (caller checked)
            up = gap_up[k, j] >= gap_dn[k, j]
            n = axes[k, j]
            shift = np.minimum(0.5 * g, buffer)
            c_up = pc[k, j] - rad[k, j] - shift  # n . x <= c
            c_dn = -(pc[k, j] + rad[k, j] + shift)  # -n . x <= c
            normals.append(np.where(up[:, None], n, -n)[valid])
            offsets.append(np.where(up, c_up, c_dn)[valid])
            owner.append(si[valid])
    return Corridors(normals=np.concatenate(normals), offsets=np.concatenate(offsets),
                     owner=np.concatenate(owner).astype(np.int64))
