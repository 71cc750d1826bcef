"""Collision checks of trajectories against an occupancy grid's inflated obstacles.

The verification is geometric (it does not depend on the timing, so a trajectory checked
here stays collision-free under any time scaling): every piece is sampled uniformly in time,
densely enough that its fastest stretch has samples about ``step`` metres of arc length apart
or closer (default a quarter of the finest grid resolution, at least 8 samples a piece), and
consecutive samples are joined by straight chords, each tested with the grid's exact slab
test :meth:`~quadopt.occupancy.OccupancyGrid.segments_in_collision` (chords inside free
voxels are cleared first by the voxel occupancy, which is conservative). Between two samples
``dt`` apart in time the curve strays from its chord by at most ``dt^2 max|p''| / 8`` (the
linear-interpolation error bound, invariant under time scaling): under half a millimetre on
the shipped mazes at the default step, so the guarantee holds up to that, far below any margin.
"""

from __future__ import annotations

import dataclasses
import weakref

import numpy as np

from quadopt.occupancy import OccupancyGrid
from quadopt.resources import check_memory
from quadopt.trajectory import Trajectory

__all__ = ["warm_up", "default_step", "sample_path", "chords_in_collision", "colliding_pieces", "polyline_collisions",
           "polyline_collision_message"]

_COARSE = 16
_MIN_SAMPLES = 8
_CHUNK = 64


_warm = False


def warm_up(grid: OccupancyGrid) -> None:
    """Load the compiled kernels of ``grid`` once per process (generators call it before their
    clock starts, so ``generation_time_s`` excludes one-time compilation)."""
    global _warm
    if not _warm:
        p = np.asarray(grid.free_lower, dtype=float)[None]
        grid.segments_in_collision(p, p)
        _warm = True


def default_step(grid: OccupancyGrid) -> float:
    """Arc-length sample spacing of the verification on ``grid``, m: a quarter of its finest resolution."""
    return 0.25 * float(np.min(grid.resolution))


def sample_path(traj: Trajectory, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Positions of ``traj`` about ``step`` (m) of arc length apart or closer on every piece (uniform in
    time, sized by the piece's longest coarse chord, i.e. its peak speed).

    Returns:
        points, m, shape (M, 3), in order (each piece's ends included), and the piece of
        each chord ``points[k] -> points[k+1]``, shape (M - 1,).
    """
    dur = traj.durations
    t0 = traj.breaks[:-1]
    n = dur.size
    s = np.linspace(0.0, 1.0, _COARSE + 1)
    coarse = traj.ppoly((t0[:, None] + s[None, :] * dur[:, None]).ravel())[:, :3].reshape(n, s.size, 3)
    # Samples are uniform in time, so their spacing follows the speed: size each piece by its
    # longest coarse chord (about its peak speed), not its mean, or the fastest stretch of a
    # rest-to-rest piece is sampled about twice as coarsely as ``step``.
    longest = np.linalg.norm(np.diff(coarse, axis=1), axis=2).max(axis=1) * _COARSE
    with np.errstate(over="ignore", invalid="ignore"):
        n_samples = np.ceil(1.1 * longest / step)
    check_memory(f"the collision check of {float(n_samples.sum()):.3g} samples", float(n_samples.sum()) * 200.0,
                 "use fewer or shorter segments, or a coarser grid (the check samples a quarter of its resolution)")
    counts = np.maximum(n_samples.astype(np.int64), _MIN_SAMPLES)
    total = int(counts.sum())
    piece = np.repeat(np.arange(n), counts)
    first = np.repeat(np.cumsum(counts) - counts, counts)
    frac = (np.arange(total) - first) / np.repeat(counts, counts)
    t = np.append(t0[piece] + frac * dur[piece], traj.t_end)
    return traj.ppoly(t)[:, :3], piece


_NEAR_CACHE: weakref.WeakKeyDictionary[OccupancyGrid, OccupancyGrid] = weakref.WeakKeyDictionary()


def _near_occupied(grid: OccupancyGrid) -> OccupancyGrid:
    """A view of ``grid`` whose voxel ``i`` is occupied when any of ``i + {0, 1}^3`` is
    (outside the grid counts as occupied). Cached per grid."""
    near = _NEAR_CACHE.get(grid)
    if near is None:
        occ = np.pad(grid.occupied, ((0, 1), (0, 1), (0, 1)), constant_values=True)
        dil = occ[:-1, :-1, :-1].copy()
        for dx in (0, 1):
            for dy in (0, 1):
                for dz in (0, 1):
                    dil |= occ[dx:dx + grid.shape[0], dy:dy + grid.shape[1], dz:dz + grid.shape[2]]
        near = dataclasses.replace(grid, occupied=dil)
        _NEAR_CACHE[grid] = near
    return near


def chords_in_collision(grid: OccupancyGrid, points: np.ndarray) -> np.ndarray:
    """Exact: True where the chord ``points[k] -> points[k+1]`` is in collision, shape (M - 1,).

    A chord whose two voxels span an index box of free voxels is free (free voxels touch no
    inflated obstacle and lie inside the bounds, and the box of voxels is convex); only the
    other chords go to the exact slab test of the grid, which decides.
    """
    pts = np.asarray(points, dtype=float)
    idx = grid.metric_to_index(pts)
    lo = np.minimum(idx[:-1], idx[1:])
    hi = np.maximum(idx[:-1], idx[1:])
    # the chord's voxels lie in lo + {0, 1}^3 (when no axis spans more than one voxel)
    suspect = _near_occupied(grid).is_occupied_index(lo)
    suspect |= np.any(hi - lo > 1, axis=1)  # longer than a voxel: let the exact test decide
    out = np.zeros(lo.shape[0], dtype=bool)
    k = np.flatnonzero(suspect)
    if k.size == 0:
        return out
    # Chunks of consecutive suspects are spatially compact: test each against the inflated
    # boxes that reach into its bounding box only (the others cannot touch its chords).
    a, b = pts[k], pts[k + 1]
    n_chunks = -(-k.size // _CHUNK)
    pad = n_chunks * _CHUNK - k.size
    ends_lo = np.minimum(a, b)
    ends_hi = np.maximum(a, b)
    c_lo = np.concatenate([ends_lo, np.repeat(ends_lo[-1:], pad, 0)]).reshape(n_chunks, _CHUNK, 3).min(axis=1)
    c_hi = np.concatenate([ends_hi, np.repeat(ends_hi[-1:], pad, 0)]).reshape(n_chunks, _CHUNK, 3).max(axis=1)
    near = np.all((grid.inflated_lower[None] <= c_hi[:, None]) & (grid.inflated_upper[None] >= c_lo[:, None]),
                  axis=2)  # (chunks, boxes)
    for c in range(n_chunks):
        sl = slice(c * _CHUNK, min((c + 1) * _CHUNK, k.size))
        boxes = np.flatnonzero(near[c])
        view = dataclasses.replace(grid, inflated_lower=grid.inflated_lower[boxes],
                                   inflated_upper=grid.inflated_upper[boxes])
        out[k[sl]] = view.segments_in_collision(a[sl], b[sl])
    return out


def colliding_pieces(traj: Trajectory, grid: OccupancyGrid, step: float | None = None) -> np.ndarray:
    """Indices of the pieces of ``traj`` that touch an inflated obstacle of ``grid`` or leave its bounds,
    verified with chords about ``step`` m long (default :func:`default_step`)."""
    pts, piece = sample_path(traj, default_step(grid) if step is None else step)
    hit = chords_in_collision(grid, pts)
    return np.unique(piece[hit])


def polyline_collisions(grid: OccupancyGrid, waypoints: np.ndarray) -> np.ndarray:
    """Indices of the straight segments ``waypoints[i] -> waypoints[i+1]`` in collision on ``grid`` (exact)."""
    w = np.asarray(waypoints, dtype=float)
    return np.flatnonzero(grid.segments_in_collision(w[:-1], w[1:]))


def polyline_collision_message(grid: OccupancyGrid, waypoints: np.ndarray) -> str | None:
    """Why the straight segments through ``waypoints`` (n, 3), m, are not collision-free on ``grid``:
    the first that touches an inflated obstacle or leaves the bounds, and how many do (None: none)."""
    w = np.asarray(waypoints, dtype=float)
    bad = polyline_collisions(grid, w)
    if not bad.size:
        return None
    i = int(bad[0])
    return (f"straight segment {i} ({w[i].tolist()} -> {w[i + 1].tolist()}) touches an inflated obstacle or leaves "
            f"the bounds ({bad.size} of {w.shape[0] - 1} segments do)")
