"""OMPL planner plugins: exact checks, solved shipped worlds, seeds, time limits, quiet console."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from _planning_worlds import random_problem

from quadopt import plugin
from quadopt.errors import ParameterError, PlanningError
from quadopt.planners import ompl_planners as O
from quadopt.planners._exact_kernel import point_free, segment_free
from quadopt.planning import PlanningProblem, PlanStatus
from quadopt.world import World, load_world, shipped_worlds

PLANNERS = [O.RRTConnect, O.RRTstar, O.InformedRRTstar, O.BITstar, O.PRMstar, O.FMTstar]


@pytest.fixture(scope="module")
def problems() -> dict[str, PlanningProblem]:
    return {name: PlanningProblem.from_world(load_world(name)) for name in shipped_worlds()}


def test_exact_kernels_agree_with_the_grid_tests():
    rng = np.random.default_rng(3)
    n_hit = n_free = 0
    for _ in range(20):
        grid = random_problem(rng).grid
        lo, hi = np.array(grid.inflated_lower), np.array(grid.inflated_upper)
        flo, fhi = np.array(grid.free_lower), np.array(grid.free_upper)
        span = grid.world.bounds_upper - grid.world.bounds_lower
        a = grid.world.bounds_lower + rng.uniform(-0.05, 1.05, (300, 3)) * span
        b = a + rng.normal(0, 0.5, (300, 3))
        # snap some coordinates onto box faces and bounds: the touching and parallel cases
        faces = np.concatenate([lo, hi, flo[None], fhi[None]])
        for pts in (a, b):
            m = rng.random(pts.shape) < 0.15
            pts[m] = faces[rng.integers(len(faces), size=pts.shape)[m], np.nonzero(m)[1]]
        b[::7, 2] = a[::7, 2]  # horizontal segments
        seg = grid.segments_in_collision(a, b)
        pt = grid.points_in_collision(a)
        for i in range(a.shape[0]):
            assert point_free(*a[i], lo, hi, flo, fhi) == (not pt[i])
            assert segment_free(*a[i], *b[i], lo, hi, flo, fhi) == (not seg[i])
        n_hit += int(seg.sum())
        n_free += int((~seg).sum())
    assert n_hit > 500 and n_free > 500


@pytest.mark.parametrize("cls", PLANNERS, ids=lambda c: c.spec.name)
def test_solves_every_shipped_world_with_collision_free_pruned_paths(cls, problems):
    for name, prob in problems.items():
        t = 1.0 if name == "office" else 0.3
        r = cls(seed=0).solve(prob, t).pruned(prob.grid)
        assert r.status is PlanStatus.SOLVED, f"{name}: {r.message}"
        assert r.planner == cls.spec.name
        assert np.array_equal(r.path[0], prob.start) and np.array_equal(r.path[-1], prob.goal)
        assert not prob.grid.segments_in_collision(r.path[:-1], r.path[1:]).any(), name
        assert not prob.grid.segments_in_collision(r.waypoints[:-1], r.waypoints[1:]).any(), name
        assert np.linalg.norm(prob.goal - prob.start) <= r.pruned_length_m <= r.path_length_m + 1e-12
        assert r.planning_time_s <= t + 0.5


@pytest.mark.parametrize("cls", [O.RRTConnect, O.FMTstar], ids=lambda c: c.spec.name)
def test_same_seed_same_path(cls, problems):
    prob = problems["maze1"]
    for simplify in (False, True):
        a = cls(seed=5, simplify=simplify).solve(prob, 1.0)
        b = cls(seed=5, simplify=simplify).solve(prob, 1.0)
        c = cls(seed=6, simplify=simplify).solve(prob, 1.0)
        assert a.success and b.success and c.success
        assert np.array_equal(a.path, b.path)
        assert not (a.path.shape == c.path.shape and np.array_equal(a.path, c.path))


def test_simplification_only_shortens(problems):
    prob = problems["maze3"]
    raw = O.RRTConnect(seed=2, simplify=False).solve(prob, 1.0)
    simple = O.RRTConnect(seed=2, simplify=True).solve(prob, 1.0)
    assert simple.path_length_m < raw.path_length_m


def test_anytime_planner_uses_its_time_and_first_solution_planner_does_not(problems):
    prob = problems["window"]
    r = O.RRTstar(seed=0).solve(prob, 0.3)
    assert r.success and 0.27 <= r.planning_time_s <= 0.8
    r = O.RRTConnect(seed=0).solve(prob, 5.0)
    assert r.success and r.planning_time_s < 1.0


def test_unbounded_time_limit_still_plans(problems):
    # OMPL's own timer overflows on inf (it would time out at once); the plugin caps the limit
    r = O.RRTConnect(seed=0).solve(problems["maze1"], float("inf"))
    assert r.success and r.planning_time_s < 1.0


@pytest.mark.parametrize("cls", PLANNERS, ids=lambda c: c.spec.name)
def test_start_equal_to_goal_is_a_zero_length_path(cls):
    # Informed RRT* used to throw from OMPL (a zero-size informed ellipsoid); FMT* gave one point
    prob = PlanningProblem.from_world(load_world("maze1"), start=[0.6, 0.6, 1.0], goal=[0.6, 0.6, 1.0])
    r = cls(seed=0).solve(prob, 0.2)
    assert r.success and r.path_length_m == 0.0 and r.path.shape == (2, 3)


def test_no_path_is_a_status():
    w = World.from_dict({"bounds": {"extents": [0, 4, 0, 2, 0, 2]},
                         "blocks": [{"extents": [1.9, 2.1, 0, 2, 0, 2]}]})
    prob = PlanningProblem.from_world(w, start=[1, 1, 1], goal=[3, 1, 1])
    for cls in (O.RRTConnect, O.RRTstar):
        r = cls().solve(prob, 0.2)
        assert r.status is PlanStatus.NO_PATH and r.path.shape == (0, 3)
        assert "no exact solution within 0.2 s" in r.message


def test_console_is_quiet_unless_debug(capfd, problems):
    prob = problems["maze1"]
    O.RRTstar(seed=1).solve(prob, 0.1)
    O.BITstar(seed=1).solve(prob, 0.1)
    out, err = capfd.readouterr()
    assert out == "" and err == ""
    log = logging.getLogger("quadopt.planners.ompl_planners")
    old = log.level
    log.setLevel(logging.DEBUG)
    try:
        O.RRTstar(seed=1).solve(prob, 0.1)
    finally:
        log.setLevel(old)
    out, err = capfd.readouterr()
    assert "RRTstar" in out + err  # OMPL's own messages, now switched on


def test_parameters_are_declared_and_checked(problems):
    names = plugin.names(plugin.PLANNERS)
    for cls in PLANNERS:
        assert cls.spec.name in names
        assert {"seed", "simplify", "simplify_time"} <= {p.name for p in cls.spec.params}
    with pytest.raises(ParameterError, match="unknown parameter"):
        plugin.create(plugin.PLANNERS, "ompl-rrtconnect", goal_bias=0.1)
    with pytest.raises(ParameterError, match="range must lie in"):
        plugin.create(plugin.PLANNERS, "ompl-rrtstar", range=-1.0)
    short = plugin.create(plugin.PLANNERS, "ompl-rrtconnect", range=0.05, simplify=False)
    r = short.solve(problems["window"], 2.0)
    steps = np.linalg.norm(np.diff(r.path, axis=0), axis=1)
    assert r.success and steps.max() <= 0.05 + 1e-9  # the range reached OMPL
    with pytest.raises(PlanningError, match="time_limit must be > 0"):
        short.solve(problems["window"], 0.0)
