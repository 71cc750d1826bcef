"""Random small worlds and queries for the planning tests (fixed seeds), and the report's mazes planned."""

from __future__ import annotations

import numpy as np

from quadopt import plugin
from quadopt.errors import PlanningError
from quadopt.planners._voxel_graph import connectors
from quadopt.planning import PlanningProblem
from quadopt.world import World, load_world

MAZES = ("maze1", "maze2", "maze3")


def planned_mazes() -> dict[str, tuple[PlanningProblem, np.ndarray]]:
    """Each of the report's mazes: its problem (the world file's grid and margin) and the A*
    waypoints (fewest pruning). Raises AssertionError if one is not solved."""
    out = {}
    for name in MAZES:
        prob = PlanningProblem.from_world(load_world(name))
        res = plugin.create(plugin.PLANNERS, "astar").solve(prob).pruned(prob.grid)
        assert res.success and res.waypoints is not None, f"{name}: {res.message}"
        out[name] = (prob, res.waypoints)
    return out


def random_world(rng: np.random.Generator, name: str = "random") -> World:
    """A room of 2-3.5 x 2-3.5 x 0.8-1.5 m with 3-7 obstacles: thin walls with a gap at one end
    (full height or not) and boxes."""
    size = np.array([rng.uniform(2.0, 3.5), rng.uniform(2.0, 3.5), rng.uniform(0.8, 1.5)])
    blocks = []
    for _ in range(rng.integers(3, 8)):
        if rng.random() < 0.4:  # a wall across one horizontal axis, leaving a gap at one end
            a = int(rng.integers(2))
            lo, hi = np.zeros(3), size.copy()
            lo[a] = rng.uniform(0.2, 0.8) * size[a]
            hi[a] = lo[a] + rng.uniform(0.05, 0.25)
            b = 1 - a
            cut = rng.uniform(0.4, 0.7) * size[b]
            if rng.random() < 0.5:
                hi[b] = cut
            else:
                lo[b] = size[b] - cut
            if rng.random() < 0.3:
                hi[2] = rng.uniform(0.4, 0.8) * size[2]  # a low wall, to fly over
        else:
            lo = rng.uniform(0, 1, 3) * size
            lo[2] = 0.0 if rng.random() < 0.6 else lo[2]
            hi = np.minimum(lo + rng.uniform([0.1, 0.1, 0.2], [0.8, 0.8, 1.5]), size)
        blocks.append({"extents": [lo[0], hi[0], lo[1], hi[1], lo[2], hi[2]],
                       "color": rng.uniform(0, 1, 3).round(2).tolist()})
    return World.from_dict({"bounds": {"extents": [0, size[0], 0, size[1], 0, size[2]]}, "blocks": blocks},
                           name=name)


def random_problem(rng: np.random.Generator, world: World | None = None, tries: int = 200) -> PlanningProblem:
    """A query on a random world: resolution 0.1-0.2 m (sometimes per axis), margin 0-0.2 m,
    start and goal drawn uniformly inside the shrunk bounds, at least half the room's diagonal
    apart, until both are free under the exact test and see a free voxel centre."""
    while True:
        w = world if world is not None else random_world(rng)
        if rng.random() < 0.3:
            res = rng.choice([0.1, 0.125, 0.15, 0.2], size=3)
        else:
            res = float(rng.choice([0.1, 0.125, 0.15, 0.2]))
        margin = float(rng.uniform(0.0, 0.2))
        lo, hi = w.bounds_lower + margin, w.bounds_upper - margin
        for _ in range(tries):
            s = rng.uniform(lo, hi)
            g = rng.uniform(lo, hi)
            try:
                prob = PlanningProblem.from_world(w, start=s, goal=g, resolution=res, margin=margin,
                                                  bounds_margin=margin)
            except PlanningError:
                continue
            if np.linalg.norm((g - s)[:2]) < 0.5 * np.linalg.norm((hi - lo)[:2]):
                continue
            try:  # both must see a free voxel centre (else astar raises PlanningError, tested apart)
                connectors(prob.grid, prob.start, "start")
                connectors(prob.grid, prob.goal, "goal")
            except PlanningError:
                continue
            return prob
