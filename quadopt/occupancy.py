"""Voxel occupancy of a world's configuration space, and exact segment tests.

Obstacles are inflated by the safety margin (each box grows by ``margin`` on every side)
and the bounds shrink by the bounds margin. A voxel is *occupied* when its closed box
touches a closed inflated obstacle or is not wholly inside the shrunk bounds, so free
voxels are free everywhere inside: a straight segment between the centres of free voxels
whose bounding box of voxels is free never touches an inflated obstacle.

Voxel ``(i, j, k)`` spans ``origin + [i, i+1] * resolution`` per axis; its centre is
``origin + (index + 0.5) * resolution``; ``origin`` is the lower bounds corner.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from quadopt.errors import ParameterError, as_floats
from quadopt.resources import check_memory
from quadopt.world import World

__all__ = ["OccupancyGrid", "as_resolution", "segment_hits_boxes", "box_index", "segment_hits_indexed",
           "box_near_indexed"]

logger = logging.getLogger(__name__)

# Relative tolerance (in voxels) on voxel-edge comparisons: only floating-point rounding.
_EPS = 1e-9
# Largest grid built (one byte per voxel here; the planners need about 30 bytes per voxel).
_MAX_VOXELS = 2e9
# Memory of a grid per voxel: the occupancy, its dilated copy for the trajectory check, the bounds masks.
_GRID_BYTES_PER_VOXEL = 3


def as_resolution(resolution: float | Sequence[float] | np.ndarray) -> np.ndarray:
    """A positive finite resolution, scalar or per axis, as an array of shape (3,), m.

    Raises:
        ParameterError: wrong length, non-positive or non-finite value.
    """
    # True is not 1 m: a yes/no given where a length belongs
    items = list(resolution) if isinstance(resolution, (list, tuple)) else [resolution]
    if any(isinstance(x, (bool, np.bool_)) or getattr(x, "dtype", None) is np.dtype(bool) for x in items):
        raise ParameterError(f"resolution must be one positive number or three (m), got {resolution!r}")
    r = as_floats(resolution, "resolution")
    if r.ndim == 0:
        r = np.repeat(r, 3)
    if r.shape != (3,) or not np.all(np.isfinite(r)) or np.any(r <= 0):
        raise ParameterError(f"resolution must be one positive number or three, got {resolution!r}")
    return r


def _as_margin(name: str, value: float) -> float:
    v = float(value)
    if not np.isfinite(v) or v < 0:
        raise ParameterError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """Occupancy of ``world`` at ``resolution`` with obstacles inflated by ``margin``.

    Build with :meth:`build`. Attributes:
        world: the source world.
        resolution: voxel size per axis, m, shape (3,).
        margin: obstacle inflation, m.
        bounds_margin_lower: how far the free space stays from each lower bound face, m, (3,).
        bounds_margin_upper: the same for the upper faces, m, (3,).
        origin: lower corner of voxel (0, 0, 0), m, (3,).
        occupied: True where a voxel is occupied, shape ``shape``, C order.
        inflated_lower: lower corners of the inflated obstacles, m, (n, 3).
        inflated_upper: upper corners of the inflated obstacles, m, (n, 3).
        free_lower: lower corner of the shrunk bounds, m, (3,).
        free_upper: upper corner of the shrunk bounds, m, (3,).
    """

    world: World
    resolution: np.ndarray
    margin: float
    bounds_margin_lower: np.ndarray
    bounds_margin_upper: np.ndarray
    origin: np.ndarray
    occupied: np.ndarray
    inflated_lower: np.ndarray
    inflated_upper: np.ndarray
    free_lower: np.ndarray
    free_upper: np.ndarray

    @classmethod
    def build(cls, world: World, resolution: float | Sequence[float] | np.ndarray, margin: float,
              bounds_margin: float | np.ndarray | None = None) -> OccupancyGrid:
        """Voxelise ``world``.

        Args:
            world: the map.
            resolution: voxel size, m; one value or one per axis.
            margin: safety margin added to every obstacle, m.
            bounds_margin: distance the free space keeps from the bounds, m: one value, or
                six in extents order ``[xmin, xmax, ymin, ymax, zmin, zmax]``; default ``margin``.
        Raises:
            ParameterError: a bad resolution or margin.
        """
        res = as_resolution(resolution)
        margin = _as_margin("margin", margin)
        if bounds_margin is None:
            bm = np.full(6, margin)
        else:
            bm = np.asarray(bounds_margin, dtype=float)
            bm = np.repeat(bm, 6) if bm.ndim == 0 else bm
            if bm.shape != (6,) or not np.all(np.isfinite(bm)) or np.any(bm < 0):
                raise ParameterError(f"bounds_margin must be one number >= 0 or six, got {bounds_margin!r}")
        bm_lo, bm_hi = bm[0::2].copy(), bm[1::2].copy()
        origin = world.bounds_lower.astype(float).copy()
        size = world.bounds_upper - world.bounds_lower
        # count in floating point first: a tiny resolution or huge bounds would overflow int64
        with np.errstate(over="ignore"):
            counts = np.maximum(np.ceil(size / res - _EPS), 1.0)
            n_cells = float(np.prod(counts))
        if not n_cells <= _MAX_VOXELS:
            raise ParameterError(f"resolution {res.tolist()} m on bounds of {size.tolist()} m gives "
                                 f"{n_cells:.3g} voxels (limit {_MAX_VOXELS:.0e}); choose a coarser one")
        check_memory(f"the occupancy grid of {n_cells:.3g} voxels ({res.tolist()} m on {size.tolist()} m)",
                     n_cells * _GRID_BYTES_PER_VOXEL, "choose a coarser --resolution")
        shape = counts.astype(np.int64)
        free_lo = world.bounds_lower + bm_lo
        free_hi = world.bounds_upper - bm_hi

        # Bounds: a voxel is free only if it lies wholly inside the shrunk bounds.
        free_axis = []
        for a in range(3):
            i = np.arange(shape[a])
            lo_edge = origin[a] + i * res[a]
            hi_edge = lo_edge + res[a]
            tol = _EPS * res[a]
            free_axis.append((lo_edge >= free_lo[a] - tol) & (hi_edge <= free_hi[a] + tol))
        occupied = ~(free_axis[0][:, None, None] & free_axis[1][None, :, None] & free_axis[2][None, None, :])

        inf_lo = world.blocks_lower - margin
        inf_hi = world.blocks_upper + margin
        if world.n_blocks:
            # Voxel i touches [a, b] iff origin + (i+1) r >= a and origin + i r <= b.
            # clipped as floats first: an index beyond int64 (a block of 1e20 m) would wrap on the cast
            i_lo = np.clip(np.ceil((inf_lo - origin) / res - 1.0 - _EPS), 0, shape).astype(np.int64)
            i_hi = np.clip(np.floor((inf_hi - origin) / res + _EPS) + 1, 0, shape).astype(np.int64)  # exclusive
            for (x0, y0, z0), (x1, y1, z1) in zip(i_lo, i_hi):
                occupied[x0:x1, y0:y1, z0:z1] = True
        for arr in (occupied, inf_lo, inf_hi, free_lo, free_hi, res, origin, bm_lo, bm_hi):
            arr.setflags(write=False)
        return cls(world=world, resolution=res, margin=margin, bounds_margin_lower=bm_lo,
                   bounds_margin_upper=bm_hi, origin=origin, occupied=occupied,
                   inflated_lower=inf_lo, inflated_upper=inf_hi, free_lower=free_lo, free_upper=free_hi)

    # ------------------------------------------------------------------ grid <-> metric
    @property
    def shape(self) -> tuple[int, int, int]:
        """Number of voxels per axis."""
        return tuple(int(n) for n in self.occupied.shape)  # type: ignore[return-value]

    def metric_to_index(self, points: np.ndarray) -> np.ndarray:
        """Index of the voxel containing each of ``points`` (..., 3), m (the upper one on a shared
        face), shape (..., 3) int."""
        p = np.asarray(points, dtype=float)
        return np.floor((p - self.origin) / self.resolution).astype(np.int64)

    def index_to_metric(self, index: np.ndarray) -> np.ndarray:
        """Centre of each voxel ``index`` (..., 3) int, m, shape (..., 3)."""
        return self.origin + (np.asarray(index, dtype=float) + 0.5) * self.resolution

    def contains_index(self, index: np.ndarray) -> np.ndarray:
        """True where an index lies inside the grid, shape (...)."""
        idx = np.asarray(index)
        return np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=-1)

    def is_occupied_index(self, index: np.ndarray) -> np.ndarray:
        """True where a voxel ``index`` (..., 3) is occupied or outside the grid, shape (...)."""
        idx = np.asarray(index, dtype=np.int64)
        inside = self.contains_index(idx)
        out = np.ones(idx.shape[:-1], dtype=bool)
        ii = idx[inside]
        out[inside] = self.occupied[ii[:, 0], ii[:, 1], ii[:, 2]]
        return out

    # ------------------------------------------------------------------ exact tests
    def points_in_collision(self, points: np.ndarray) -> np.ndarray:
        """Exact: True where a point is in a closed inflated obstacle or outside the shrunk bounds.

        ``points`` has shape (..., 3); the result has shape (...).
        """
        p = np.asarray(points, dtype=float)
        out = np.any((p < self.free_lower) | (p > self.free_upper), axis=-1)
        if self.inflated_lower.shape[0]:
            q = p[..., None, :]
            inside = np.all((q >= self.inflated_lower) & (q <= self.inflated_upper), axis=-1)
            out |= inside.any(axis=-1)
        return out

    def segments_in_collision(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Exact: True where segment ``p0[i] -> p1[i]`` touches an inflated obstacle or leaves the bounds.

        ``p0`` and ``p1`` have shape (m, 3) or (3,). Slab test against each closed inflated
        box; the free bounds are convex, so the endpoints decide the bounds test.
        """
        a = np.atleast_2d(np.asarray(p0, dtype=float))
        b = np.atleast_2d(np.asarray(p1, dtype=float))
        out = np.zeros(a.shape[0], dtype=bool)
        _segments_hit_boxes(a, b, self.inflated_lower, self.inflated_upper, out)
        out |= self.points_in_collision(a) | self.points_in_collision(b)
        return out if np.ndim(p0) > 1 else out[0]

    def polyline_in_collision(self, points: np.ndarray) -> bool:
        """Exact: True if any segment of the polyline ``points`` (n, 3) is in collision."""
        pts = np.asarray(points, dtype=float)
        if pts.shape[0] == 1:
            return bool(self.points_in_collision(pts[0]))
        return bool(self.segments_in_collision(pts[:-1], pts[1:]).any())

    def segment_voxels(self, p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
        """Exact supercover: every voxel whose closed box the segment ``p0 -> p1`` touches.

        Where the segment crosses or runs along a voxel face, edge or corner, the voxels
        sharing it are included. Returns unique indices sorted lexicographically, shape (k, 3);
        voxels outside the grid are included too (they count as occupied).
        """
        a = (np.asarray(p0, dtype=float) - self.origin) / self.resolution
        b = (np.asarray(p1, dtype=float) - self.origin) / self.resolution
        buf = np.empty((_traversal_capacity(a, b), 3), dtype=np.int64)
        n = _supercover(a, b, buf)
        return np.unique(buf[:n], axis=0)


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _segment_hits_box(ax, ay, az, bx, by, bz, lo, hi, k):  # pragma: no cover - compiled
    """Slab test: True if the segment a -> b touches the closed box ``[lo[k], hi[k]]``."""
    a = (ax, ay, az)
    d = (bx - ax, by - ay, bz - az)
    t0 = 0.0
    t1 = 1.0
    for i in range(3):
        if d[i] == 0.0:
            if a[i] < lo[k, i] or a[i] > hi[k, i]:
                return False
        else:
            ta = (lo[k, i] - a[i]) / d[i]
            tb = (hi[k, i] - a[i]) / d[i]
            if ta > tb:
                ta, tb = tb, ta
            if ta > t0:
                t0 = ta
            if tb < t1:
                t1 = tb
            if t0 > t1:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def segment_hits_boxes(ax, ay, az, bx, by, bz, lo, hi):  # pragma: no cover - compiled
    """Compiled kernel: True if the segment a -> b (m) touches any closed box ``[lo[k], hi[k]]``.

    The slab test behind :meth:`OccupancyGrid.segments_in_collision`, on scalars, for callers
    that test one segment at a time from compiled code (OMPL's motion validator).
    """
    for k in range(lo.shape[0]):
        if _segment_hits_box(ax, ay, az, bx, by, bz, lo, hi, k):
            return True
    return False


# A box spanning more cells than this is tested by every query instead of being listed per cell.
_BIG_BOX_CELLS = 64
# Most cells of a box index.
_MAX_INDEX_CELLS = 2_000_000


def box_index(lo: np.ndarray, hi: np.ndarray, bounds_lower: np.ndarray,
              bounds_upper: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A uniform-grid index of the boxes ``[lo[k], hi[k]]`` (m, (n, 3)) over the bounds
    ``bounds_lower`` .. ``bounds_upper`` (m, (3,)), for
    :func:`segment_hits_indexed`: short segments then test only the boxes of the cells they
    touch, so a world of 100,000 blocks costs a simulator step what a maze does.

    Returns:
        ``(cells, geom)``: int64 ``[nx, ny, nz, n_big, big ids..., start (nx ny nz + 1)..., box ids...]``
        and float64 ``[origin (3), cell size (3)]``, m.
    """
    lo = np.asarray(lo, dtype=float).reshape(-1, 3)
    hi = np.asarray(hi, dtype=float).reshape(-1, 3)
    origin = np.asarray(bounds_lower, dtype=float)
    ext = np.maximum(np.asarray(bounds_upper, dtype=float) - origin, 1e-9)
    n = lo.shape[0]
    h = max((float(np.prod(ext)) / max(n, 1)) ** (1.0 / 3.0) * 2.0, 1e-3)
    dims = np.clip(np.ceil(ext / h), 1, None).astype(np.int64)
    while int(np.prod(dims)) > _MAX_INDEX_CELLS:
        dims = np.maximum(dims // 2, 1)
    cell = ext / dims
    if n == 0:
        return np.concatenate([dims, [0], np.zeros(int(np.prod(dims)) + 1, dtype=np.int64)]), \
            np.concatenate([origin, cell])
    i0 = np.clip(np.floor((lo - origin) / cell), 0, dims - 1).astype(np.int64)
    i1 = np.clip(np.floor((hi - origin) / cell), 0, dims - 1).astype(np.int64)
    span = np.prod(i1 - i0 + 1, axis=1)
    big = np.flatnonzero(span > _BIG_BOX_CELLS)
    small = np.flatnonzero(span <= _BIG_BOX_CELLS)
    start, ids = _fill_index(i0[small], i1[small], small.astype(np.int64), dims)
    return np.concatenate([dims, [big.size], big, start, ids]).astype(np.int64), np.concatenate([origin, cell])


@numba.njit(cache=True, nogil=True)
def _fill_index(i0, i1, ids, dims):  # pragma: no cover - compiled
    """CSR lists of the boxes ``ids`` per cell (cells row-major over ``dims``)."""
    nc = dims[0] * dims[1] * dims[2]
    count = np.zeros(nc + 1, dtype=np.int64)
    for k in range(ids.shape[0]):
        for x in range(i0[k, 0], i1[k, 0] + 1):
            for y in range(i0[k, 1], i1[k, 1] + 1):
                for z in range(i0[k, 2], i1[k, 2] + 1):
                    count[(x * dims[1] + y) * dims[2] + z + 1] += 1
    for c in range(nc):
        count[c + 1] += count[c]
    out = np.empty(count[nc], dtype=np.int64)
    fill = count[:nc].copy()
    for k in range(ids.shape[0]):
        for x in range(i0[k, 0], i1[k, 0] + 1):
            for y in range(i0[k, 1], i1[k, 1] + 1):
                for z in range(i0[k, 2], i1[k, 2] + 1):
                    c = (x * dims[1] + y) * dims[2] + z
                    out[fill[c]] = ids[k]
                    fill[c] += 1
    return count, out


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _cell_range(u0, u1, origin, size, top):  # pragma: no cover - compiled
    """The index cells ``[c0, c1]`` (clamped to ``0 .. top``) that the interval ``[u0, u1]`` (m) touches."""
    c0 = min(max(np.int64(np.floor((u0 - origin) / size)), 0), top)
    c1 = min(max(np.int64(np.floor((u1 - origin) / size)), 0), top)
    return c0, c1


@numba.njit(cache=True, nogil=True, error_model="numpy")
def segment_hits_indexed(ax, ay, az, bx, by, bz, lo, hi, cells, geom):  # pragma: no cover - compiled
    """Compiled kernel: :func:`segment_hits_boxes` through the index of :func:`box_index`
    (``cells``, ``geom``): the same answer, testing only the boxes near the segment."""
    nx, ny, nz, nbig = cells[0], cells[1], cells[2], cells[3]
    for j in range(nbig):
        if _segment_hits_box(ax, ay, az, bx, by, bz, lo, hi, cells[4 + j]):
            return True
    base = 4 + nbig
    ids = base + nx * ny * nz + 1
    x0, x1 = _cell_range(min(ax, bx), max(ax, bx), geom[0], geom[3], nx - 1)
    y0, y1 = _cell_range(min(ay, by), max(ay, by), geom[1], geom[4], ny - 1)
    z0, z1 = _cell_range(min(az, bz), max(az, bz), geom[2], geom[5], nz - 1)
    for x in range(x0, x1 + 1):
        for y in range(y0, y1 + 1):
            for z in range(z0, z1 + 1):
                c = (x * ny + y) * nz + z
                for e in range(cells[base + c], cells[base + c + 1]):
                    if _segment_hits_box(ax, ay, az, bx, by, bz, lo, hi, cells[ids + e]):
                        return True
    return False


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _box_meets(lo, hi, k, lo3, hi3):  # pragma: no cover - compiled
    """Whether the closed box ``[lo[k], hi[k]]`` meets the closed box ``[lo3, hi3]``."""
    return (lo[k, 0] <= hi3[0] and hi[k, 0] >= lo3[0] and lo[k, 1] <= hi3[1] and hi[k, 1] >= lo3[1]
            and lo[k, 2] <= hi3[2] and hi[k, 2] >= lo3[2])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def box_near_indexed(lo3, hi3, lo, hi, cells, geom):  # pragma: no cover - compiled
    """Compiled kernel: True if any closed box ``[lo[k], hi[k]]`` of the index (:func:`box_index`)
    meets the closed axis-aligned box ``[lo3, hi3]`` (m, (3,)). Every segment inside ``[lo3, hi3]``
    that :func:`segment_hits_indexed` finds touching a box makes this True (a broad phase)."""
    nx, ny, nz, nbig = cells[0], cells[1], cells[2], cells[3]
    for j in range(nbig):
        if _box_meets(lo, hi, cells[4 + j], lo3, hi3):
            return True
    base = 4 + nbig
    ids = base + nx * ny * nz + 1
    x0, x1 = _cell_range(lo3[0], hi3[0], geom[0], geom[3], nx - 1)
    y0, y1 = _cell_range(lo3[1], hi3[1], geom[1], geom[4], ny - 1)
    z0, z1 = _cell_range(lo3[2], hi3[2], geom[2], geom[5], nz - 1)
    for x in range(x0, x1 + 1):
        for y in range(y0, y1 + 1):
            for z in range(z0, z1 + 1):
                c = (x * ny + y) * nz + z
                for e in range(cells[base + c], cells[base + c + 1]):
                    if _box_meets(lo, hi, cells[ids + e], lo3, hi3):
                        return True
    return False


@numba.njit(cache=True, nogil=True)
def _segments_hit_boxes(a, b, lo, hi, out):  # pragma: no cover - compiled
    """out[i] |= segment a[i] -> b[i] touches any closed box [lo[k], hi[k]]."""
    for i in range(a.shape[0]):
        if not out[i]:
            out[i] = segment_hits_boxes(a[i, 0], a[i, 1], a[i, 2], b[i, 0], b[i, 1], b[i, 2], lo, hi)


def _traversal_capacity(a: np.ndarray, b: np.ndarray) -> int:
    span = np.abs(np.floor(b) - np.floor(a)) + 2
    # each step may add up to 7 cells (a corner crossing), plus the end cells; a segment lying
    # in a voxel face or edge doubles them once or twice
    return int(4 * (7 * span.sum() + 16))


@numba.njit(cache=True, nogil=True)
def _supercover(a, b, out):  # pragma: no cover - compiled
    """Amanatides-Woo traversal in voxel units, with every voxel at edge/corner crossings."""
    tol = 1e-9
    n = 0
    cell = np.empty(3, dtype=np.int64)
    step = np.zeros(3, dtype=np.int64)
    tmax = np.empty(3)
    tdelta = np.empty(3)
    for ax in range(3):
        cell[ax] = np.int64(np.floor(a[ax]))
        d = b[ax] - a[ax]
        if d > 0:
            step[ax] = 1
            tmax[ax] = (cell[ax] + 1 - a[ax]) / d
            tdelta[ax] = 1.0 / d
        elif d < 0:
            step[ax] = -1
            tmax[ax] = (a[ax] - cell[ax]) / -d
            if tmax[ax] <= tol:  # starting on a face while moving down: the lower voxel is entered now
                tmax[ax] = 0.0
            tdelta[ax] = -1.0 / d
        else:
            tmax[ax] = np.inf
            tdelta[ax] = np.inf
    # the start point may sit on faces: include the voxels sharing it
    n = _add_point_cells(a, out, n)
    while True:
        t = min(tmax[0], min(tmax[1], tmax[2]))
        if t > 1.0 + tol:
            break
        crossing = np.zeros(3, dtype=np.bool_)
        for ax in range(3):
            crossing[ax] = tmax[ax] <= t + tol
        # every combination of the crossing axes is touched at the edge/corner
        for mask in range(1, 8):
            ok = True
            for ax in range(3):
                if (mask >> ax) & 1 and not crossing[ax]:
                    ok = False
            if not ok:
                continue
            for ax in range(3):
                out[n, ax] = cell[ax] + (step[ax] if (mask >> ax) & 1 else 0)
            n += 1
        for ax in range(3):
            if crossing[ax]:
                cell[ax] += step[ax]
                tmax[ax] += tdelta[ax]
    n = _add_point_cells(b, out, n)
    # a coordinate that stays on a voxel face touches the voxels on both sides of it
    for ax in range(3):
        if step[ax] == 0:
            f = a[ax] - np.floor(a[ax])
            side = -1 if f <= tol else (1 if f >= 1.0 - tol else 0)
            if side != 0:
                base = np.int64(np.floor(a[ax]))
                m = n
                for i in range(n):
                    if out[i, ax] == base:
                        for c in range(3):
                            out[m, c] = out[i, c]
                        out[m, ax] += side
                        m += 1
                n = m
    return n


@numba.njit(cache=True, nogil=True)
def _add_point_cells(p, out, n):  # pragma: no cover - compiled
    lo = np.empty(3, dtype=np.int64)
    hi = np.empty(3, dtype=np.int64)
    for ax in range(3):
        f = np.floor(p[ax])
        lo[ax] = np.int64(f)
        hi[ax] = np.int64(f)
        if p[ax] - f <= 1e-9:
            lo[ax] -= 1
        elif f + 1 - p[ax] <= 1e-9:
            hi[ax] += 1
    for i in range(lo[0], hi[0] + 1):
        for j in range(lo[1], hi[1] + 1):
            for k in range(lo[2], hi[2] + 1):
                out[n, 0] = i
                out[n, 1] = j
                out[n, 2] = k
                n += 1
    return n
