"""Waypoint pruning: exact line of sight, never longer, endpoints kept, fewest jumps."""

from __future__ import annotations

import numpy as np
import pytest
from _planning_worlds import random_problem

from quadopt.errors import PlanningError
from quadopt.planners.grid_astar import GridAStar
from quadopt.planning import PlanningProblem, path_length
from quadopt.pruning import PruningMethod, prune
from quadopt.world import World, load_world, shipped_worlds

N_RANDOM = 110


def _check_pruned(dense: np.ndarray, wp: np.ndarray, grid) -> None:
    assert np.array_equal(wp[0], dense[0]) and np.array_equal(wp[-1], dense[-1])
    # a subsequence of the dense path, in order
    idx = [int(np.flatnonzero(np.all(dense == w, axis=1))[0]) for w in wp]
    assert idx == sorted(idx) and len(set(idx)) == len(idx)
    assert not grid.segments_in_collision(wp[:-1], wp[1:]).any()
    assert path_length(wp) <= path_length(dense) + 1e-12


@pytest.mark.parametrize("name", shipped_worlds())
def test_pruned_astar_path_on_shipped_worlds(name):
    prob = PlanningProblem.from_world(load_world(name))
    r = GridAStar().solve(prob).pruned(prob.grid)
    assert r.success, r.message
    _check_pruned(r.path, r.waypoints, prob.grid)
    assert 2 <= r.waypoints.shape[0] < r.path.shape[0]
    if name.startswith("maze"):
        assert r.waypoints.shape[0] >= 5  # the mazes need several turns


def test_pruned_paths_on_random_worlds():
    rng = np.random.default_rng(7)
    n_solved = n_turns = 0
    for _ in range(N_RANDOM):
        prob = random_problem(rng)
        r = GridAStar().solve(prob).pruned(prob.grid)
        if not r.success:
            continue
        n_solved += 1
        n_turns += r.waypoints.shape[0] >= 3
        _check_pruned(r.path, r.waypoints, prob.grid)
    assert n_solved >= 70 and n_turns >= 35


def test_random_free_polylines_are_pruned_safely():
    # dense paths that are not grid paths: random walks whose every segment is free
    rng = np.random.default_rng(11)
    done = 0
    while done < 100:
        prob = random_problem(rng)
        grid = prob.grid
        pts = [prob.start]
        for _ in range(400):
            if len(pts) == 25:
                break
            q = pts[-1] + rng.normal(0, 0.3, 3)
            if not grid.segments_in_collision(pts[-1], q):
                pts.append(q)
        if len(pts) < 5:
            continue
        dense = np.array(pts)
        _check_pruned(dense, prune(dense, grid), grid)
        done += 1


def test_straight_dense_path_collapses_to_its_ends():
    w = World.empty([0, 4, 0, 4, 0, 2])
    prob = PlanningProblem.from_world(w, start=[0.5, 0.5, 1.0], goal=[3.5, 3.0, 1.5])
    dense = np.linspace(prob.start, prob.goal, 40)
    wp = prune(dense, prob.grid)
    assert wp.shape == (2, 3)
    assert np.array_equal(wp, dense[[0, -1]])


def test_one_corner_keeps_exactly_the_corner():
    # an L hugging a block 0.1 m away: from the start, only the corner is in sight further on
    w = World.from_dict({"bounds": {"extents": [0, 4, 0, 4, 0, 2]},
                         "blocks": [{"extents": [0.6, 3, 1, 3.4, 0, 2]}]})
    prob = PlanningProblem.from_world(w, start=[0.5, 2.0, 1.0], goal=[2.0, 3.5, 1.0], margin=0.0,
                                      bounds_margin=0.1)
    corner = np.array([0.5, 3.5, 1.0])
    dense = np.vstack([np.linspace(prob.start, corner, 10), np.linspace(corner, prob.goal, 10)[1:]])
    wp = prune(dense, prob.grid)
    assert np.array_equal(wp, np.array([prob.start, corner, prob.goal]))


def test_the_segment_test_is_exact_not_sampled():
    # the shortcut x + y = 2 + 1e-6 clips the box's corner (1, 1) by a 1e-6 m triangle, which a
    # sampled check misses; both legs of the dense path are free
    d = 1e-6
    w = World.from_dict({"bounds": {"extents": [0, 3, 0, 3, 0, 1]}, "blocks": [{"extents": [1, 2, 1, 2, 0, 1]}]})
    prob = PlanningProblem.from_world(w, start=[0.3, 1.7 + d, 0.5], goal=[1.5 + d, 0.5, 0.5], margin=0.0,
                                      bounds_margin=0.0)
    mid = np.array([0.3, 0.5, 0.5])
    assert prob.grid.segments_in_collision(prob.start, prob.goal)
    s = np.linspace(0, 1, 100_001)[:, None]
    assert not prob.grid.points_in_collision(prob.start + s * (prob.goal - prob.start)).any()
    wp = prune(np.array([prob.start, mid, prob.goal]), prob.grid)
    assert np.array_equal(wp[1], mid)
    # and 1e-6 m on the other side of the corner, the shortcut is taken
    prob2 = PlanningProblem.from_world(w, start=[0.3, 1.7 - d, 0.5], goal=[1.5 - d, 0.5, 0.5], margin=0.0,
                                       bounds_margin=0.0)
    assert prune(np.array([prob2.start, mid, prob2.goal]), prob2.grid).shape == (2, 3)


def test_bad_path_is_an_error():
    grid = PlanningProblem.from_world(load_world("maze1")).grid
    with pytest.raises(PlanningError, match="pruning: path must be"):
        prune(np.zeros((0, 3)), grid)
    with pytest.raises(PlanningError, match="pruning: path must be"):
        prune(np.zeros((4, 2)), grid)
    single = np.array([[0.6, 0.6, 1.0]])
    assert np.array_equal(prune(single, grid), single)


def _greedy_reference(dense: np.ndarray, grid) -> np.ndarray:
    """The report's pass written plainly: from each kept point walk along the path while the
    straight segment from it stays free; keep the last free point; repeat."""
    keep, i = [0], 0
    while i < len(dense) - 1:
        j = i + 1
        while j + 1 < len(dense) and not grid.segments_in_collision(dense[i], dense[j + 1]):
            j += 1
        keep.append(j)
        i = j
    return dense[keep]


def test_greedy_is_the_reports_pass_and_never_beats_fewest():
    rng = np.random.default_rng(5)
    n = greedy_longer = 0
    while n < 60:
        prob = random_problem(rng)
        r = GridAStar().solve(prob)
        if not r.success or r.path.shape[0] < 4:
            continue
        n += 1
        greedy = prune(r.path, prob.grid, PruningMethod.GREEDY)
        np.testing.assert_array_equal(greedy, _greedy_reference(r.path, prob.grid))
        _check_pruned(r.path, greedy, prob.grid)
        fewest = prune(r.path, prob.grid, PruningMethod.FEWEST)
        assert fewest.shape[0] <= greedy.shape[0]
        greedy_longer += fewest.shape[0] < greedy.shape[0]
    assert np.array_equal(prune(r.path, prob.grid, "none"), r.path)
    with pytest.raises(PlanningError, match="method must be one of"):
        prune(r.path, prob.grid, "shortest")


def test_greedy_keeps_more_waypoints_where_visibility_is_not_monotone():
    # from p0 the path's p1 is visible, p2 is hidden by a small block, and the goal is visible
    # again: the report's greedy pass stops at p1 (then p2), the fewest-waypoint pruning jumps
    w = World.from_dict({"bounds": {"extents": [0, 4, 0, 4, 0, 2]},
                         "blocks": [{"extents": [1.1, 1.4, 1.1, 1.4, 0, 2]}, {"extents": [2.4, 2.6, 1.0, 1.5, 0, 2]}]})
    prob = PlanningProblem.from_world(w, start=[0.5, 0.5, 1.0], goal=[3.5, 0.8, 1.0], margin=0.0,
                                      bounds_margin=0.0)
    dense = np.array([[0.5, 0.5, 1.0], [0.5, 2.0, 1.0], [2.0, 2.0, 1.0], [2.0, 0.8, 1.0], [3.5, 0.8, 1.0]])
    assert not prob.grid.segments_in_collision(dense[:-1], dense[1:]).any()
    greedy = prune(dense, prob.grid, PruningMethod.GREEDY)
    fewest = prune(dense, prob.grid, PruningMethod.FEWEST)
    np.testing.assert_array_equal(greedy, dense[[0, 1, 2, 4]])
    np.testing.assert_array_equal(fewest, dense[[0, 4]])


@pytest.mark.parametrize("method", list(PruningMethod))
def test_a_solved_path_through_a_wall_is_no_solution(method):
    """A planner (a third party's, say) that returns the straight line through maze1's walls: the
    pruning stage turns it into NO_PATH naming the first colliding segment, which the exact segment
    test confirms; a free path of the same planner stays solved."""
    from quadopt.planning import PlanStatus, solved

    problem = PlanningProblem.from_world(load_world("maze1"))
    line = np.array([problem.start, problem.goal])
    grid = problem.grid
    assert grid.segments_in_collision(line[:1], line[1:]).all()  # independent: the line meets a wall
    r = solved("straight", line, 0.01, "a straight line").pruned(grid, method)
    assert r.status is PlanStatus.NO_PATH and not r.success and r.waypoints.shape == (0, 3)
    assert "straight returned a path that is not a solution: its segment 0" in r.message
    inside = np.array([[1.3, 1.0, 1.0]])  # one point, in maze1's wall x = 1.2..1.4
    assert grid.points_in_collision(inside).all()
    one = solved("evil", inside, 0.01, "a point").pruned(grid, method)
    assert one.status is PlanStatus.NO_PATH and "its point [1.3, 1.0, 1.0] is inside" in one.message
    good = GridAStar().solve(problem)
    assert good.pruned(grid, method).status is PlanStatus.SOLVED
