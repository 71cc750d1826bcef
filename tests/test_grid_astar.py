"""Grid A*: optimal against an independent Dijkstra, no corner cutting, errors, statuses."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from _planning_worlds import random_problem
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from quadopt.errors import PlanningError
from quadopt.planners._voxel_graph import build_graph
from quadopt.planners.grid_astar import GridAStar, search
from quadopt.planners.python_astar import PythonAStar
from quadopt.planning import PlanningProblem, PlanStatus
from quadopt.world import World, load_world

N_RANDOM = 30


# ---------------------------------------------------------------------- independent reference
def _reference_connections(prob: PlanningProblem, point: np.ndarray, max_radius: int = 3):
    """The documented start/goal rule, by brute force: free voxels in the smallest Chebyshev
    cube (radius 1..3 around the point's voxel) whose centre the point sees exactly."""
    grid = prob.grid
    shape = np.array(grid.shape)
    base = np.clip(np.floor((point - grid.origin) / grid.resolution).astype(int), 0, shape - 1)
    for r in range(1, max_radius + 1):
        found = []
        for d in itertools.product(range(-r, r + 1), repeat=3):
            v = base + np.array(d)
            if np.any(v < 0) or np.any(v >= shape) or grid.occupied[tuple(v)]:
                continue
            c = grid.origin + (v + 0.5) * grid.resolution
            if not grid.segments_in_collision(point, c):
                found.append((tuple(v), float(np.linalg.norm(c - point))))
        if found:
            return found
    return []


def dijkstra_cost(prob: PlanningProblem) -> float:
    """Shortest start-goal cost on the voxel graph, built here from its definition alone:
    nodes = free voxels + start + goal; v -> v+d (26 moves) when all voxels v + e,
    e_a in {0, d_a}, are free, cost |d * resolution|; start/goal joined by visible segments."""
    grid = prob.grid
    free = ~grid.occupied
    shape = free.shape
    ids = np.full(shape, -1)
    ids[free] = np.arange(free.sum())
    n = int(free.sum())
    S, G = n, n + 1
    rows, cols, w = [], [], []
    for d in itertools.product((-1, 0, 1), repeat=3):
        if not any(d):
            continue
        d = np.array(d)
        ok = free.copy()
        # every corner e of the bounding box of the move must be free (shifted masks)
        for e in itertools.product(*[(0, int(x)) if x else (0,) for x in d]):
            shifted = np.zeros(shape, dtype=bool)
            src = tuple(slice(max(0, -a), shape[i] - max(0, a)) for i, a in enumerate(e))
            dst = tuple(slice(max(0, a), shape[i] - max(0, -a)) for i, a in enumerate(e))
            shifted[src] = free[dst]  # shifted[v] = free[v + e]
            ok &= shifted
        vs = np.argwhere(ok)
        rows.append(ids[tuple(vs.T)])
        cols.append(ids[tuple((vs + d).T)])
        w.append(np.full(len(vs), float(np.linalg.norm(d * grid.resolution))))
    for v, c in _reference_connections(prob, prob.start):
        rows.append([S]), cols.append([ids[v]]), w.append([c])
    for v, c in _reference_connections(prob, prob.goal):
        rows.append([ids[v]]), cols.append([G]), w.append([c])
    m = coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n + 2, n + 2))
    return float(dijkstra(m.tocsr(), directed=True, indices=S)[G])


def _moves_are_edges(prob: PlanningProblem, path: np.ndarray) -> bool:
    """Every voxel-to-voxel step of the dense path is a 26-move with its bounding box free."""
    grid = prob.grid
    idx = np.rint((path[1:-1] - grid.origin) / grid.resolution - 0.5).astype(int)
    for a, b in zip(idx[:-1], idx[1:]):
        d = b - a
        if np.abs(d).max() != 1:
            return False
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        if grid.occupied[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1].any():
            return False
    return True


# ---------------------------------------------------------------------- tests
@pytest.fixture(scope="module")
def random_problems() -> list[PlanningProblem]:
    rng = np.random.default_rng(20240611)
    return [random_problem(rng) for _ in range(N_RANDOM)]


def test_cost_equals_dijkstra_on_random_worlds(random_problems):
    solved = turns = cut_matters = 0
    for prob in random_problems:
        ref = dijkstra_cost(prob)
        r = GridAStar().solve(prob).pruned(prob.grid)
        if np.isfinite(ref):
            solved += 1
            assert r.status is PlanStatus.SOLVED, r.message
            assert r.path_length_m == pytest.approx(ref, rel=1e-12, abs=1e-12)
            assert r.pruned_length_m <= r.path_length_m + 1e-12
            turns += r.waypoints.shape[0] >= 3
            # the same search allowed to cut corners: cheaper wherever the rule binds
            g = build_graph(prob)
            cut = search(g.with_corner_cutting(), prob.goal).cost_m
            assert cut <= ref + 1e-12
            cut_matters += cut < ref - 1e-9
        else:
            assert r.status is PlanStatus.NO_PATH, r.message
    # the worlds exercise the search (not only its failure), turns, and the corner rule
    assert solved >= 18 and turns >= 10 and cut_matters >= 8


def test_dense_path_respects_the_corner_rule_and_the_exact_test(random_problems):
    for prob in random_problems:
        r = GridAStar().solve(prob)
        if not r.success:
            continue
        assert np.array_equal(r.path[0], prob.start) and np.array_equal(r.path[-1], prob.goal)
        assert _moves_are_edges(prob, r.path)
        assert not prob.grid.segments_in_collision(r.path[:-1], r.path[1:]).any()


def test_python_baseline_has_the_same_cost(random_problems):
    for prob in random_problems[:12]:
        a, b = GridAStar().solve(prob), PythonAStar().solve(prob)
        assert a.status is b.status
        if a.success:
            assert b.path_length_m == pytest.approx(a.path_length_m, rel=1e-12)
    prob = PlanningProblem.from_world(load_world("maze2"))
    a, b = GridAStar().solve(prob), PythonAStar().solve(prob)
    assert b.path_length_m == pytest.approx(a.path_length_m, rel=1e-12)
    assert a.expansions == pytest.approx(b.expansions, rel=0.01)


def test_anisotropic_resolution_costs_scale_per_axis():
    # empty room; start and goal at voxel centres (3, 2, 1) voxels apart: the cheapest move
    # sequence is (1,1,1) + (1,1,0) + (1,0,0), priced with the per-axis resolution
    w = World.empty([0, 2, 0, 2, 0, 2])
    res = np.array([0.1, 0.2, 0.25])
    start = (np.array([5, 3, 2]) + 0.5) * res
    goal = start + np.array([3, 2, 1]) * res
    prob = PlanningProblem.from_world(w, start=start, goal=goal, resolution=res, margin=0.0)
    r = GridAStar().solve(prob).pruned(prob.grid)
    expected = np.sqrt(0.1**2 + 0.2**2 + 0.25**2) + np.sqrt(0.1**2 + 0.2**2) + 0.1
    assert r.path_length_m == pytest.approx(expected, rel=1e-12)
    assert r.path_length_m == pytest.approx(dijkstra_cost(prob), rel=1e-12)
    assert r.waypoints.shape == (2, 3)
    assert r.pruned_length_m == pytest.approx(np.linalg.norm(goal - start), rel=1e-12)


@pytest.mark.parametrize("name, start, goal", [
    ("double_pillar", [-1.1, -3.0, 1.0], [-1.1, 3.0, 1.0]),
    ("custom_pillars", [0.0, -4.0, 1.0], [0.0, 4.0, 2.0]),
    ("2d_vortex_shedding", [21.0, 12.0, 1.0], [23.0, 28.0, 1.0]),
])
def test_rotorpy_worlds_with_negative_or_offset_bounds(peer_worlds, name, start, goal):
    """RotorPy's own worlds (lower bounds below zero or far from it): optimal and collision-free."""
    w = World.from_file(peer_worlds / "rotorpy" / f"{name}.json")
    prob = PlanningProblem.from_world(w, start=start, goal=goal, resolution=0.25, margin=0.25)
    r = GridAStar().solve(prob).pruned(prob.grid)
    assert r.success, r.message
    assert r.path_length_m == pytest.approx(dijkstra_cost(prob), rel=1e-12)
    assert not prob.grid.polyline_in_collision(r.path) and not prob.grid.polyline_in_collision(r.waypoints)
    assert prob.grid.segments_in_collision(prob.start, prob.goal)  # it had to go round an obstacle
    assert r.waypoints.shape[0] >= 3


def test_unreachable_goal_is_no_path_quickly():
    # a full wall splits the room
    w = World.from_dict({"bounds": {"extents": [0, 6, 0, 4, 0, 2]},
                         "blocks": [{"extents": [2.9, 3.1, 0, 4, 0, 2]}]})
    prob = PlanningProblem.from_world(w, start=[1, 2, 1], goal=[5, 2, 1], resolution=0.1, margin=0.2)
    r = GridAStar().solve(prob)
    assert r.planning_time_s < 1.0  # a hang guard: the search ends when the reachable set is exhausted
    assert r.status is PlanStatus.NO_PATH and not r.success
    assert "no path" in r.message and r.expansions > 0
    assert r.path.shape == (0, 3) and np.isnan(r.path_length_m)
    # the search exhausted exactly the start side of the wall
    free_left = int((~prob.grid.occupied[:28]).sum())
    assert r.expansions == free_left


def test_start_or_goal_in_an_obstacle_or_outside_is_an_error_naming_it():
    w = load_world("maze1")
    with pytest.raises(PlanningError, match=r"start \[1\.3, 1\.0, 1\.0\].*blocks\[0\]"):
        PlanningProblem.from_world(w, start=[1.3, 1.0, 1.0])
    with pytest.raises(PlanningError, match=r"goal \[4\.4, 0\.6, 7\.0\].*zmax"):
        PlanningProblem.from_world(w, goal=[4.4, 0.6, 7.0])
    with pytest.raises(PlanningError, match=r"start .*xmin"):
        PlanningProblem.from_world(w, start=[-0.1, 1.0, 1.0])


def test_point_in_an_occupied_voxel_connects_through_a_visible_neighbour():
    # the start sits 0.05 m from the inflated wall: free exactly, but its voxel touches the wall
    w = World.from_dict({"bounds": {"extents": [0, 3, 0, 3, 0, 1]},
                         "blocks": [{"extents": [1.0, 1.2, 0, 2.0, 0, 1]}]})
    prob = PlanningProblem.from_world(w, start=[0.75, 1.0, 0.5], goal=[2.0, 1.0, 0.5], resolution=0.1,
                                      margin=0.2)
    assert prob.grid.is_occupied_index(prob.grid.metric_to_index(prob.start))
    r = GridAStar().solve(prob)
    assert r.success and r.path_length_m == pytest.approx(dijkstra_cost(prob), rel=1e-12)
    assert not prob.grid.polyline_in_collision(r.path)


def test_point_seeing_no_free_voxel_is_an_error():
    # a 0.06 m slot between two inflated boxes: the point is free, every voxel near it is not
    w = World.from_dict({"bounds": {"extents": [0, 3, 0, 3, 0, 1]},
                         "blocks": [{"extents": [0, 1.4, 0, 3, 0, 1]}, {"extents": [1.66, 3, 0, 3, 0, 1]}]})
    prob = PlanningProblem.from_world(w, start=[1.53, 1.5, 0.5], goal=[1.53, 2.5, 0.5], resolution=0.1,
                                      margin=0.1)
    with pytest.raises(PlanningError, match=r"start \[1\.53, 1\.5, 0\.5\] sees no free voxel"):
        GridAStar(connect_radius=2).solve(prob)


def test_time_limit_slices_resume_to_the_same_answer_or_stop():
    prob = PlanningProblem.from_world(load_world("office"))  # 0.1 m: > 250 000 expansions
    full = GridAStar().solve(prob)
    sliced = GridAStar().solve(prob, time_limit=600.0)
    assert full.expansions > 250_000
    assert sliced.path_length_m == full.path_length_m and sliced.expansions == full.expansions
    stopped = GridAStar().solve(prob, time_limit=1e-9)
    assert stopped.status is PlanStatus.NO_PATH and "time limit" in stopped.message


def test_start_equal_to_goal_is_a_zero_length_path():
    prob = PlanningProblem.from_world(load_world("maze1"), start=[0.6, 0.6, 1.0], goal=[0.6, 0.6, 1.0])
    for planner in (GridAStar(), PythonAStar()):
        r = planner.solve(prob)
        assert r.success and r.path_length_m == 0.0 and r.path.shape == (2, 3) and r.expansions == 0
