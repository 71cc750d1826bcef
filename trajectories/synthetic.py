"""Synthetic waypoint paths and worlds for benchmarks, tests and studies (seeded, reproducible).

- :func:`random_walk`: Gaussian-step waypoints in empty space.
- :func:`shrunk_walk`: a random walk with three segments shrunk to a given length (issue 8's
  ill-conditioned QP cases: duration ratios near 20 at 1 cm, 60 at 1 mm).
- :func:`corner_world`: an axis-aligned random walk that turns at every waypoint, with a box
  just inside every corner, where a smooth trajectory cuts the corner. The straight
  segments are collision-free by construction (boxes that would touch any segment are
  dropped), so it is a hard case for collision repair and corridor constraints.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from quadopt.occupancy import OccupancyGrid
from quadopt.world import World

__all__ = ["random_walk", "shrunk_walk", "corner_world"]


def random_walk(n_segments: int, step_m: float = 1.0, seed: int = 0) -> np.ndarray:
    """Waypoints (n_segments + 1, 3), m: cumulative Gaussian steps of standard deviation ``step_m``
    (random generator seeded with ``seed``)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0.0, step_m, size=(n_segments, 3))
    return np.vstack([np.zeros(3), np.cumsum(steps, axis=0)]) + np.array([0.0, 0.0, 1.0])


def shrunk_walk(seed: int, short_m: float) -> np.ndarray:
    """Waypoints, m: a :func:`random_walk` of 10-50 segments of 1 m steps (the count drawn from
    ``seed``) whose three segments drawn from ``seed`` are shrunk to ``short_m`` m."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(10, 51))
    w = random_walk(n, 1.0, seed=seed)
    for i in rng.choice(n, 3, replace=False):
        d = w[i + 1] - w[i]
        w[i + 1:] += w[i] + short_m * d / np.linalg.norm(d) - w[i + 1]
    return w


def corner_world(n_segments: int, seed: int = 0, margin: float = 0.1, clearance: float = 0.05,
                 box_half: float = 0.15, resolution: float = 0.1,
                 length_range: tuple[float, float] = (1.0, 2.0)) -> tuple[np.ndarray, OccupancyGrid]:
    """Waypoints and an occupancy grid with a box inside each corner.

    Args:
        n_segments: number of straight segments.
        seed: random seed.
        margin: obstacle inflation of the grid, m.
        clearance: gap between each segment and the nearest inflated box, m.
        box_half: half the side of each (un-inflated) cube, m.
        resolution: grid resolution, m.
        length_range: segment lengths are uniform in this range, m.
    Returns:
        waypoints (n_segments + 1, 3), m, and the grid.
    """
    rng = np.random.default_rng(seed)
    dirs = np.vstack([np.eye(3), -np.eye(3)])
    w = [np.zeros(3)]
    prev = None
    for _ in range(n_segments):
        choices = [d for d in range(6) if prev is None or (d % 3) != (prev % 3)]  # turn every time
        d = int(rng.choice(choices))
        w.append(w[-1] + dirs[d] * rng.uniform(*length_range))
        prev = d
    wp = np.array(w)
    boxes = []
    for i in range(1, n_segments):
        d1 = wp[i] - wp[i - 1]
        d1 /= np.linalg.norm(d1)
        d2 = wp[i + 1] - wp[i]
        d2 /= np.linalg.norm(d2)
        a0 = margin + clearance  # un-inflated box starts this far from both segments
        lo_hi = []
        for ax in range(3):
            if abs(d1[ax]) > 0.5:  # along -d1
                s = -np.sign(d1[ax])
                lo_hi.append(sorted([wp[i, ax] + s * a0, wp[i, ax] + s * (a0 + 2 * box_half)]))
            elif abs(d2[ax]) > 0.5:  # along +d2
                s = np.sign(d2[ax])
                lo_hi.append(sorted([wp[i, ax] + s * a0, wp[i, ax] + s * (a0 + 2 * box_half)]))
            else:
                lo_hi.append([wp[i, ax] - box_half, wp[i, ax] + box_half])
        boxes.append([v for pair in lo_hi for v in pair])
    lo = wp.min(axis=0) - 1.0
    hi = wp.max(axis=0) + 1.0
    extents = [v for pair in zip(lo, hi) for v in pair]
    blocks = [{"extents": b} for b in boxes]
    world = World.from_dict({"bounds": {"extents": extents}, "blocks": blocks}, source="<corner_world>",
                            name=f"corner{n_segments}")
    grid = OccupancyGrid.build(world, resolution, margin)
    keep = []
    for k in range(world.n_blocks):
        only_k = dataclasses.replace(grid, inflated_lower=grid.inflated_lower[k:k + 1],
                                     inflated_upper=grid.inflated_upper[k:k + 1])
        if not only_k.segments_in_collision(wp[:-1], wp[1:]).any():
            keep.append(blocks[k])
    world = World.from_dict({"bounds": {"extents": extents}, "blocks": keep}, source="<corner_world>",
                            name=f"corner{n_segments}")
    return wp, OccupancyGrid.build(world, resolution, margin)
