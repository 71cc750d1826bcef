"""The 26-connected voxel graph searched by both grid A* implementations.

One definition, two searches (:mod:`quadopt.planners.grid_astar` compiled, :mod:`quadopt.planners.python_astar`
plain Python), so their costs are comparable exactly.

Graph:
    * Nodes are the free voxels of an :class:`~quadopt.occupancy.OccupancyGrid`, addressed by
      flat C-order indices into the grid padded by one occupied voxel on every side (so a
      neighbour lookup never leaves the array).
    * Voxel ``v`` connects to ``v + d`` for the 26 directions ``d`` in ``{-1, 0, 1}^3 \\ {0}``
      when every voxel of the move's bounding box (``v + e`` with ``e_a`` in ``{0, d_a}``) is
      free: no corner cutting. Step cost: ``|d * resolution|``, m.
    * The start point connects to the free voxels within Chebyshev radius ``r`` (voxels) of
      the voxel containing it whose centre it sees along an exactly collision-free segment,
      for the smallest ``r`` in ``1 .. max_radius`` with any; cost: the segment length, m.
      The goal connects the same way. The cost of a path is then its Euclidean length.
"""

from __future__ import annotations

import dataclasses
import itertools
from dataclasses import dataclass

import numpy as np

from quadopt.errors import PlanningError
from quadopt.occupancy import OccupancyGrid
from quadopt.planning import PlanningProblem
from quadopt.resources import check_memory

__all__ = ["VoxelGraph", "build_graph", "connectors", "DIRECTIONS", "SEARCH_BYTES_PER_VOXEL"]

#: Memory of the search per padded voxel: free mask, its copy with the goal bits, g (8), parent (1),
#: heap (4), key (8), heap position (4), bytes.
SEARCH_BYTES_PER_VOXEL = 1 + 1 + 8 + 1 + 4 + 8 + 4

#: The 26 moves, shape (26, 3), in a fixed order (faces, then edges, then corners).
DIRECTIONS = np.array(sorted((d for d in itertools.product((-1, 0, 1), repeat=3) if any(d)),
                             key=lambda d: (sum(map(abs, d)), d)), dtype=np.int64)


@dataclass(frozen=True, eq=False)
class VoxelGraph:
    """The voxel graph of one planning problem.

    Attributes:
        grid: the occupancy grid.
        padded_shape: grid shape plus two per axis.
        strides: flat-index stride per axis of the padded grid, shape (3,).
        free: 1 (the A* kernel's FREE bit) where a padded voxel is free, 0 elsewhere, uint8, flat, (N,).
        offsets: flat-index offset of each direction, shape (26,).
        step_cost_m: length of each move, m, shape (26,).
        checks: flat offsets (from the source voxel) of the voxels other than the target that
            a move needs free, shape (26, 6); only the first ``n_checks[d]`` are used.
        n_checks: number of such voxels per direction (0 face, 2 edge, 6 corner), shape (26,).
        need_bits: the same rule as bits over direction indices: bit ``e`` of ``need_bits[d]`` is
            set when neighbour ``DIRECTIONS[e]`` must be free for move ``d`` (the target included),
            shape (26,) int64.
        start_nodes: flat indices of the voxels the start connects to, shape (k,).
        start_cost_m: segment length from the start to each, m, shape (k,).
        goal_nodes: flat indices of the voxels that connect to the goal, shape (l,).
        goal_cost_m: segment length from each to the goal, m, shape (l,).
    """

    grid: OccupancyGrid
    padded_shape: tuple[int, int, int]
    strides: np.ndarray
    free: np.ndarray
    offsets: np.ndarray
    step_cost_m: np.ndarray
    checks: np.ndarray
    n_checks: np.ndarray
    need_bits: np.ndarray
    start_nodes: np.ndarray
    start_cost_m: np.ndarray
    goal_nodes: np.ndarray
    goal_cost_m: np.ndarray

    @property
    def padded_origin(self) -> np.ndarray:
        """Lower corner of padded voxel (0, 0, 0), m, shape (3,)."""
        return self.grid.origin - self.grid.resolution

    def node_index(self, nodes: np.ndarray) -> np.ndarray:
        """Grid (unpadded) voxel index of each of the flat ``nodes``, shape (n, 3)."""
        idx = np.stack(np.unravel_index(np.asarray(nodes, dtype=np.int64), self.padded_shape), axis=-1)
        return idx - 1

    def node_centres(self, nodes: np.ndarray) -> np.ndarray:
        """Centre of each of the flat ``nodes``, m, shape (n, 3)."""
        return self.grid.index_to_metric(self.node_index(nodes))

    def with_corner_cutting(self) -> VoxelGraph:
        """The same graph where a move needs only its target free (the course's convention)."""
        return dataclasses.replace(self, n_checks=np.zeros_like(self.n_checks),
                                   need_bits=np.left_shift(1, np.arange(26, dtype=np.int64)))

    def dense_path(self, nodes: np.ndarray, start: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """``[start, centres of nodes..., goal]`` without repeated consecutive points, m, (n, 3)."""
        pts = np.vstack([start[None, :], self.node_centres(nodes), goal[None, :]])
        keep = np.ones(pts.shape[0], dtype=bool)
        keep[1:] = np.any(pts[1:] != pts[:-1], axis=1)
        return pts[keep]


def _move_tables(strides: np.ndarray, resolution: np.ndarray) -> tuple[np.ndarray, ...]:
    offsets = DIRECTIONS @ strides
    cost = np.sqrt(((DIRECTIONS * resolution) ** 2).sum(axis=1))
    index = {tuple(d): i for i, d in enumerate(DIRECTIONS.tolist())}
    checks = np.zeros((26, 6), dtype=np.int64)
    n_checks = np.zeros(26, dtype=np.int64)
    need = np.zeros(26, dtype=np.int64)
    for i, d in enumerate(DIRECTIONS):
        axes = np.flatnonzero(d)
        n = 0
        for sub in itertools.product((0, 1), repeat=len(axes)):
            e = np.zeros(3, dtype=np.int64)
            e[axes] = np.array(sub) * d[axes]
            if not e.any():
                continue  # the source, free since it is being expanded
            need[i] |= 1 << index[tuple(e.tolist())]
            if np.array_equal(e, d):
                continue  # the target, tested first
            checks[i, n] = e @ strides
            n += 1
        n_checks[i] = n
    return offsets, cost, checks, n_checks, need


def connectors(grid: OccupancyGrid, point: np.ndarray, name: str,
               max_radius: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Free voxels that ``point`` (3,) sees along an exactly collision-free segment.

    Searches the cube of Chebyshev radius ``r`` voxels around the voxel containing the point,
    for ``r = 1 .. max_radius``, and returns every visible free voxel of the first cube with any.
    ``name`` ("start" or "goal") labels the point in the error message.

    Returns:
        grid voxel indices, shape (k, 3), and segment lengths, m, shape (k,).
    Raises:
        PlanningError: no free voxel centre is visible within ``max_radius`` voxels.
    """
    p = np.asarray(point, dtype=float)
    base = np.clip(grid.metric_to_index(p), 0, np.asarray(grid.shape) - 1)
    for r in range(1, max_radius + 1):
        span = np.arange(-r, r + 1)
        cube = base + np.stack(np.meshgrid(span, span, span, indexing="ij"), axis=-1).reshape(-1, 3)
        cube = cube[grid.contains_index(cube)]
        cube = cube[~grid.occupied[cube[:, 0], cube[:, 1], cube[:, 2]]]
        if cube.shape[0] == 0:
            continue
        centres = grid.index_to_metric(cube)
        seen = ~grid.segments_in_collision(np.broadcast_to(p, centres.shape), centres)
        if seen.any():
            return cube[seen], np.linalg.norm(centres[seen] - p, axis=1)
    raise PlanningError(
        f"{name} {p.tolist()} sees no free voxel centre within {max_radius} voxels of the "
        f"{grid.resolution.tolist()} m grid (margin {grid.margin:g} m) along a collision-free segment; "
        "move it away from the obstacles or use a finer resolution")


def build_graph(problem: PlanningProblem, max_radius: int = 3) -> VoxelGraph:
    """The voxel graph of ``problem`` with its start and goal connections (see :func:`connectors`
    for ``max_radius``, voxels).

    Raises:
        PlanningError: the start or the goal cannot be connected (see :func:`connectors`).
    """
    grid = problem.grid
    shape = np.asarray(grid.shape)
    padded = tuple(int(n) for n in shape + 2)
    if int(np.prod(padded)) >= 2**31 - 1:
        raise PlanningError(f"astar: a grid of {padded} padded voxels is too large (limit 2^31 - 1)")
    check_memory(f"the A* search of {int(np.prod(padded)):.3g} voxels", float(np.prod(padded)) * SEARCH_BYTES_PER_VOXEL,
                 "choose a coarser --resolution")
    strides = np.array([padded[1] * padded[2], padded[2], 1], dtype=np.int64)
    free = np.zeros(padded, dtype=np.uint8)
    free[1:-1, 1:-1, 1:-1] = ~grid.occupied
    offsets, cost, checks, n_checks, need = _move_tables(strides, grid.resolution)

    def flat(idx: np.ndarray) -> np.ndarray:
        return (idx + 1) @ strides

    s_idx, s_cost = connectors(grid, problem.start, "start", max_radius)
    g_idx, g_cost = connectors(grid, problem.goal, "goal", max_radius)
    return VoxelGraph(grid=grid, padded_shape=padded, strides=strides, free=free.ravel(),
                      offsets=offsets, step_cost_m=cost, checks=checks, n_checks=n_checks, need_bits=need,
                      start_nodes=flat(s_idx), start_cost_m=s_cost,
                      goal_nodes=flat(g_idx), goal_cost_m=g_cost)
