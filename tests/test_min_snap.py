"""Minimum snap and jerk: closed forms, an independent KKT solve, continuity read off the
coefficients, rest at the ends, the QP path, time allocation, collision safety, robustness."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
from _planning_worlds import planned_mazes
from _trajectory_checks import end_derivative, jumps, start_derivative
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quadopt import plugin
from quadopt.errors import ParameterError, TrajectoryError
from quadopt.generation import GenerationStatus
from quadopt.planning import PlanningProblem
from quadopt.trajectories import _corridor_qp, min_snap_qp
from quadopt.trajectories._common import with_yaw
from quadopt.trajectories._spline_kernel import build_system, coefficients, knot_values, solve_exact
from quadopt.trajectories.collision import chords_in_collision, default_step, sample_path
from quadopt.trajectories.min_snap_qp import MinimumJerk, MinimumSnap, fixed_time_coefficients
from quadopt.trajectories.synthetic import corner_world, random_walk, shrunk_walk
from quadopt.trajectories.time_allocation import heuristic_durations, optimise_durations, segment_cost, trapezoid_time
from quadopt.trajectory import Trajectory
from quadopt.world import load_world

GENERATORS = {"minsnap": (MinimumSnap, 4), "minjerk": (MinimumJerk, 3)}


def traj_of(w: np.ndarray, t: np.ndarray, order: int, method: str = "exact") -> Trajectory:
    return Trajectory.from_local_coefficients(t, with_yaw(fixed_time_coefficients(w, t, order, method), 0.0))


def waypoint_error(traj: Trajectory, w: np.ndarray) -> float:
    """Largest distance from each waypoint to the trajectory at its knot, m."""
    return float(np.abs(traj(traj.breaks)[:, :3] - w).max())


def dense_kkt(w: np.ndarray, t: np.ndarray, r: int) -> np.ndarray:
    """Independent truth: Mellinger-Kumar in coefficient space (physical time), solved by KKT.

    Variables: all local-time coefficients of one axis; constraints: waypoints at both ends
    of each piece, continuity of derivatives 1..r-1 at interior knots, rest (1..r-1) at both
    ends. Returns coefficients (n, 2r, 3)."""
    n, nc = t.size, 2 * r
    fall = lambda j, k: math.prod(range(j - k + 1, j + 1)) if j >= k else 0  # noqa: E731
    q = np.zeros((n * nc, n * nc))
    for i in range(n):
        for a in range(r, nc):
            for b in range(r, nc):
                e = a + b - 2 * r + 1
                q[i * nc + a, i * nc + b] = fall(a, r) * fall(b, r) * t[i] ** e / e
    rows, rhs = [], []

    def deriv_row(i: int, k: int, at_end: bool) -> np.ndarray:
        row = np.zeros(n * nc)
        for j in range(nc):
            row[i * nc + j] = fall(j, k) * (t[i] ** (j - k) if at_end and j >= k else (1.0 if j == k else 0.0))
        return row

    for i in range(n):
        rows += [deriv_row(i, 0, False), deriv_row(i, 0, True)]
        rhs += [w[i], w[i + 1]]
    for i in range(n - 1):
        for k in range(1, r):
            rows.append(deriv_row(i, k, True) - deriv_row(i + 1, k, False))
            rhs.append(np.zeros(3))
    for k in range(1, r):
        rows += [deriv_row(0, k, False), deriv_row(n - 1, k, True)]
        rhs += [np.zeros(3), np.zeros(3)]
    a = np.array(rows)
    kkt = np.block([[2 * q, a.T], [a, np.zeros((a.shape[0], a.shape[0]))]])
    sol = np.linalg.solve(kkt, np.vstack([np.zeros((n * nc, 3)), np.array(rhs)]))
    return sol[: n * nc].reshape(n, nc, 3)


# ---------------------------------------------------------------------------- closed forms
def test_single_segment_min_snap_closed_form():
    c = fixed_time_coefficients(np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([1.0]), order=4)
    np.testing.assert_allclose(c[0, :, 0], [0, 0, 0, 0, 35, -84, 70, -20], atol=1e-12)


def test_single_segment_min_jerk_closed_form():
    c = fixed_time_coefficients(np.array([[0.0, 0, 0], [1.0, 0, 0]]), np.array([1.0]), order=3)
    np.testing.assert_allclose(c[0, :, 0], [0, 0, 0, 10, -15, 6], atol=1e-12)


@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_single_segment_generator_has_the_closed_form_shape(name):
    cls, r = GENERATORS[name]
    w = np.array([[0.5, -1.0, 1.0], [2.5, 1.0, 2.0]])
    tr = cls().generate(w).trajectory
    big_t = tr.duration
    s = np.linspace(0, 1, 21)
    shape = ([35, -84, 70, -20], [4, 5, 6, 7]) if r == 4 else ([10, -15, 6], [3, 4, 5])
    phi = sum(a * s**p for a, p in zip(*shape))
    np.testing.assert_allclose(tr(s * big_t)[:, :3], w[0] + phi[:, None] * (w[1] - w[0]), atol=1e-12)


@pytest.mark.parametrize("r", [3, 4])
def test_banded_solve_equals_independent_kkt(r):
    rng = np.random.default_rng(r)
    w = np.cumsum(rng.normal(size=(6, 3)), axis=0)
    t = rng.uniform(0.6, 1.8, 5)
    np.testing.assert_allclose(fixed_time_coefficients(w, t, r), dense_kkt(w, t, r), rtol=1e-7, atol=1e-8)


# ---------------------------------------------------------------------------- properties
@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_passes_waypoints_rests_and_is_smooth(name):
    cls, r = GENERATORS[name]
    w = random_walk(12, seed=3)
    res = cls().generate(w, yaw=0.3)
    assert res.success, res.message
    tr = res.trajectory
    assert tr.degree == 2 * r - 1
    assert waypoint_error(tr, w) < 1e-6
    scale = np.abs(tr.local_coefficients()).max()
    for nu in range(1, r):  # rest at both ends
        assert np.abs(start_derivative(tr, nu)[:3]).max() < 1e-9 * scale
        assert np.abs(end_derivative(tr, nu)[:3]).max() < 1e-9 * scale
    for nu in range(0, 2 * r - 1):  # C^(r-1) by construction, C^(2r-2) at the optimum
        d = jumps(tr, nu)[:, :3]
        ref = max(np.abs(tr(np.linspace(0, tr.duration, 400), nu)[:, :3]).max(), 1e-12)
        assert d.max() < 1e-7 * ref, (nu, d.max(), ref)
    t = np.linspace(0, tr.duration, 100)
    np.testing.assert_allclose(tr.yaw(t), 0.3)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(2, 8), st.integers(0, 10_000), st.sampled_from(["minsnap", "minjerk"]))
def test_property_random_waypoints(n, seed, name):
    rng = np.random.default_rng(seed)
    w = rng.uniform(-5, 5, size=(n, 3))
    step = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if step.min() < 1e-3:
        return
    cls, r = GENERATORS[name]
    tr = cls().generate(w).trajectory
    assert waypoint_error(tr, w) < 1e-6
    for nu in range(1, r):
        assert np.abs(end_derivative(tr, nu)[:3]).max() < 1e-8 * max(1.0, np.abs(tr.local_coefficients()).max())
        assert jumps(tr, nu)[:, :3].max(initial=0) < 1e-7 * max(1.0, np.abs(tr.local_coefficients()).max())


@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_accel_is_the_peak_acceleration(name):
    cls, _ = GENERATORS[name]
    w = random_walk(8, seed=5)
    for a in (0.8, 1.5, 4.0):
        tr = cls(accel=a).generate(w).trajectory
        t = np.linspace(0, tr.duration, 200_001)
        peak = np.linalg.norm(tr(t, 2)[:, :3], axis=1).max()
        assert a * (1 - 1e-4) <= peak <= a * (1 + 1e-6)


def test_max_speed_binds():
    w = np.array([[0.0, 0, 1], [20.0, 0, 1]])
    tr = MinimumSnap(accel=5.0, max_speed=1.0).generate(w).trajectory
    t = np.linspace(0, tr.duration, 20001)
    assert np.linalg.norm(tr(t, 1)[:, :3], axis=1).max() == pytest.approx(1.0, rel=1e-4)


@pytest.mark.parametrize("r", [3, 4])
def test_qp_path_equals_exact_path(r):
    w = random_walk(30, seed=7)
    t = heuristic_durations(w, 1.5, 10.0)
    exact, qp = traj_of(w, t, r, "exact"), traj_of(w, t, r, "qp")
    ts = np.linspace(0, exact.duration, 5000)
    assert np.abs(exact(ts) - qp(ts)).max() < 1e-6
    cls = GENERATORS["minsnap" if r == 4 else "minjerk"][0]
    a = cls(fast_path=True).generate(w).trajectory
    b = cls(fast_path=False).generate(w).trajectory
    assert abs(a.duration - b.duration) < 1e-6 * a.duration
    assert waypoint_error(b, w) < 1e-6


# ---------------------------------------------------------------------------- time allocation
def test_heuristic_is_the_trapezoid_time():
    np.testing.assert_allclose(trapezoid_time(np.array([1.0]), 1.0, 10.0), [2.0])
    np.testing.assert_allclose(trapezoid_time(np.array([10.0]), 1.0, 2.0), [10 / 2 + 2 / 1])
    w = np.array([[0, 0, 0], [3.0, 4.0, 0]])
    np.testing.assert_allclose(heuristic_durations(w, 1.5, 10.0), [2 * np.sqrt(5 / 1.5)])
    with pytest.raises(ParameterError):
        heuristic_durations(w, 0.0, 1.0)


@pytest.mark.parametrize("r", [3, 4])
def test_optimised_times_lower_the_objective(r):
    w = random_walk(15, seed=11)
    t0 = heuristic_durations(w, 1.5, 10.0)
    res = optimise_durations(w, t0, r)
    j0 = segment_cost(w, t0, r)[0] + res.time_weight * t0.sum()
    j1 = segment_cost(w, res.durations, r)[0] + res.time_weight * res.durations.sum()
    assert res.objective_final == pytest.approx(j1, rel=1e-9)
    assert res.objective_initial == pytest.approx(j0, rel=1e-9)
    assert j1 < 0.95 * j0
    assert res.iterations <= 200


def test_a_candidate_time_allocation_that_cannot_be_solved_is_a_step_not_taken(monkeypatch):
    """Fault injection: every system but the initial durations' is refused as ill-conditioned (as
    solve_exact refuses one past MAX_CONDITION_BOUND). The optimiser keeps the start, with its
    objective, instead of raising out of scipy's line search; with a refusal only beyond twice a
    start duration it still lowers the objective, staying inside that box."""
    import quadopt.trajectories.time_allocation as ta
    from quadopt.errors import TrajectoryError

    w = random_walk(8, seed=3)
    t0 = heuristic_durations(w, 1.5, 10.0)
    exact = ta.solve_exact

    def refusing(limit):
        def solve(system):
            if np.any(np.abs(system.durations - t0) > limit * t0):
                raise TrajectoryError("the spline's system is numerically singular (injected)")
            return exact(system)
        return solve

    monkeypatch.setattr(ta, "solve_exact", refusing(1e-12))
    res = optimise_durations(w, t0, 4)
    np.testing.assert_array_equal(res.durations, t0)
    assert res.objective_final == res.objective_initial
    monkeypatch.setattr(ta, "solve_exact", refusing(1.0))
    res = optimise_durations(w, t0, 4)
    assert res.objective_final < res.objective_initial and np.all(res.durations <= 2 * t0 * (1 + 1e-12))


def test_cost_gradient_matches_finite_differences():
    w = random_walk(5, seed=2)
    t = heuristic_durations(w, 1.5, 10.0)
    c, g = segment_cost(w, t, 4)
    for i in range(t.size):
        h = 1e-6 * t[i]
        tp, tm = t.copy(), t.copy()
        tp[i] += h
        tm[i] -= h
        fd = (segment_cost(w, tp, 4)[0] - segment_cost(w, tm, 4)[0]) / (2 * h)
        assert g[i] == pytest.approx(fd, rel=1e-5)


def test_optimised_generator_is_faster_at_equal_peak_acceleration():
    w = random_walk(30, seed=1)
    h = MinimumSnap(times="heuristic").generate(w)
    o = MinimumSnap(times="optimised").generate(w)
    assert o.success and o.iterations > 1
    assert o.trajectory.duration < h.trajectory.duration


# ---------------------------------------------------------------------------- collision safety
def exact_check(traj: Trajectory, grid, dt: float = 1e-3) -> bool:
    """Independent of the generator's sampling: every chord of a 1 ms sampling, exact test."""
    t = np.arange(traj.t_start, traj.t_end + dt, dt)
    p = traj(np.minimum(t, traj.t_end))[:, :3]
    return not grid.segments_in_collision(p[:-1], p[1:]).any()


@pytest.fixture(scope="module")
def maze_problems():
    if "astar" not in plugin.names(plugin.PLANNERS):
        pytest.skip("the astar planner is not installed")
    return planned_mazes()


def test_verification_samples_are_step_apart_and_chords_match_the_exact_test(maze_problems):
    """The verification's two shortcuts against brute force: the sample spacing it claims (samples
    are uniform in time, so the fastest stretch decides), and the voxel pre-filter of the chords
    against the exact slab test on every chord."""
    rng = np.random.default_rng(0)
    for prob, w in maze_problems.values():
        tr = MinimumSnap(collision="none").generate(w).trajectory
        step = default_step(prob.grid)
        pts, piece = sample_path(tr, step)
        assert np.linalg.norm(np.diff(pts, axis=0), axis=1).max() <= step
        assert piece.size == pts.shape[0] - 1 and np.all(np.diff(piece) >= 0)
        np.testing.assert_allclose(pts[[0, -1]], tr(np.array([tr.t_start, tr.t_end]))[:, :3])
        np.testing.assert_array_equal(chords_in_collision(prob.grid, pts),
                                      prob.grid.segments_in_collision(pts[:-1], pts[1:]))
        # random short and long chords anywhere in the room, free and not
        lo, hi = prob.world.bounds_lower, prob.world.bounds_upper
        a = rng.uniform(lo, hi, size=(4000, 3))
        b = a + rng.normal(scale=rng.choice([0.02, 0.2, 2.0], size=(4000, 1)), size=(4000, 3))
        pts = np.stack([a, b], axis=1).reshape(-1, 3)
        exact = prob.grid.segments_in_collision(pts[:-1], pts[1:])
        assert 0 < exact.sum() < exact.size
        np.testing.assert_array_equal(chords_in_collision(prob.grid, pts), exact)


@pytest.mark.parametrize("collision", ["corridor", "repair"])
@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_collision_free_on_shipped_mazes(maze_problems, name, collision):
    cls, _ = GENERATORS[name]
    for maze, (prob, w) in maze_problems.items():
        res = cls(collision=collision).generate(w, grid=prob.grid)
        assert res.success, (maze, res.message)
        assert exact_check(res.trajectory, prob.grid), maze
        assert np.abs(res.trajectory(res.trajectory.breaks)[:, :3][[0, -1]] - w[[0, -1]]).max() < 1e-9


def test_unrepaired_min_snap_does_collide_in_a_maze(maze_problems):
    """The reason for item 4: the smooth curve leaves the pruned corridor."""
    hits = 0
    for prob, w in maze_problems.values():
        res = MinimumSnap(collision="none").generate(w, grid=prob.grid)
        hits += res.status is GenerationStatus.COLLISION
    assert hits >= 1


@pytest.mark.parametrize("collision", ["corridor", "repair"])
def test_collision_free_on_corner_world(collision):
    w, grid = corner_world(25, seed=4)
    assert MinimumSnap(collision="none").generate(w, grid=grid).status is GenerationStatus.COLLISION
    res = MinimumSnap(collision=collision).generate(w, grid=grid)
    assert res.success, res.message
    assert exact_check(res.trajectory, grid, dt=2e-3)


def test_colliding_segments_cannot_be_met():
    prob = PlanningProblem.from_world(load_world("maze1"))
    w = np.array([prob.start, prob.goal])  # through two walls
    for collision in ("corridor", "repair"):
        t0 = time.perf_counter()
        res = MinimumSnap(collision=collision).generate(w, grid=prob.grid)
        assert res.status is GenerationStatus.COLLISION and res.trajectory is None
        assert "segment 0" in res.message
        assert time.perf_counter() - t0 < 10.0  # a hang guard, not a speed target (benchmarks/)


def test_budget_exhaustion_is_a_status_not_a_hang():
    w, grid = corner_world(25, seed=4)
    res = MinimumSnap(collision="repair", max_iterations=1).generate(w, grid=grid)
    assert res.status is GenerationStatus.COLLISION and "1 rounds" in res.message
    res = MinimumSnap(collision="repair", max_repairs=0).generate(w, grid=grid)
    assert res.status is GenerationStatus.COLLISION and "max_repairs" in res.message


def test_qp_failure_is_infeasible_or_falls_back(monkeypatch):
    """An answer the verification cannot certify is a status: INFEASIBLE without a grid, the
    fallback to repair with corridors (no verification rounds: every answer is rejected)."""
    monkeypatch.setitem(_corridor_qp.OSQP_SETTINGS, "max_iter", 1)
    monkeypatch.setitem(_corridor_qp.OSQP_SETTINGS_EQUALITY, "max_iter", 1)
    monkeypatch.setattr(_corridor_qp, "REFINE_MAX_ROUNDS", 0)
    w = random_walk(6, seed=0)
    res = MinimumSnap(fast_path=False).generate(w)
    assert res.status is GenerationStatus.INFEASIBLE and "osqp" in res.message and "rejected" in res.message
    w2, grid = corner_world(10, seed=4)
    assert MinimumSnap(collision="none").generate(w2, grid=grid).status is GenerationStatus.COLLISION
    res = MinimumSnap(collision="corridor").generate(w2, grid=grid)  # the corridor QP fails: repair
    assert res.success and "repaired by midpoints" in res.message and res.n_repairs > 0
    assert exact_check(res.trajectory, grid, dt=2e-3)


# ---------------------------------------------------------------------------- QP verification (issue 8)
def dense_deviation(a: Trajectory, b: Trajectory, per_piece: int = 64) -> float:
    """Largest position distance between two trajectories with the same breaks, m."""
    s = np.linspace(0.0, 1.0, per_piece + 1)
    t = (a.breaks[:-1, None] + np.diff(a.breaks)[:, None] * s[None, :]).ravel()
    return float(np.max(np.linalg.norm(a(t)[:, :3] - b(t)[:, :3], axis=1)))


def free_traj(system, free: np.ndarray) -> Trajectory:
    c = coefficients(system, knot_values(system, free))
    return Trajectory.from_local_coefficients(system.durations, with_yaw(c, 0.0))


NO_ROWS = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))


# seeds 0, 7, 14: OSQP 1.1.3 certified "dual infeasible" with the settings before issue 8;
# seed 187: the worst unverified answer (7 micrometres off); the 1 mm case runs OSQP out of iterations
@pytest.mark.parametrize("seed, short_m", [(0, 0.01), (7, 0.01), (14, 0.01), (187, 0.01), (27, 0.001)])
def test_equality_qp_is_the_exact_optimum_on_centimetre_segments(seed, short_m):
    w = shrunk_walk(seed, short_m)
    t = heuristic_durations(w, 1.5, 10.0)
    system = build_system(w, t, 4)
    exact = free_traj(system, solve_exact(system))
    qp = _corridor_qp.solve_qp(system, *NO_ROWS, "osqp")
    assert qp.found, qp.status
    assert dense_deviation(free_traj(system, qp.free_values), exact) < 1e-8
    assert qp.max_violation_m == 0.0
    res = MinimumSnap(fast_path=False, check_feasibility=False).generate(w)
    assert res.success, res.message
    ref = MinimumSnap(fast_path=True, check_feasibility=False).generate(w).trajectory
    assert dense_deviation(res.trajectory, ref) < 1e-7
    assert waypoint_error(res.trajectory, w) < 1e-9


def test_inaccurate_solved_answer_is_refined_and_its_deviation_bounded():
    """A loose OSQP ("solved" at 1e-3) is centimetres off; the verification measures it with a
    bound that holds (convex hull of the control points) and returns the optimum."""
    w = shrunk_walk(3, 0.01)
    t = heuristic_durations(w, 1.5, 10.0)
    system = build_system(w, t, 4)
    exact = free_traj(system, solve_exact(system))
    loose = {"eps_abs": 1e-3, "eps_rel": 1e-3}
    raw = _corridor_qp.solve_qp(system, *NO_ROWS, "osqp", settings=loose, verify=False)
    assert raw.found and raw.status == "solved"
    off = dense_deviation(free_traj(system, raw.free_values), exact)
    assert off > 1e-4
    qp = _corridor_qp.solve_qp(system, *NO_ROWS, "osqp", settings=loose)
    assert qp.found and qp.refined and "refined" in qp.status
    assert off <= qp.deviation_m < 20 * off  # a bound, and not a loose one
    assert dense_deviation(free_traj(system, qp.free_values), exact) < 1e-9


def test_infeasible_corridor_is_rejected_not_solved():
    """Rest at the start pins the first three control points of piece 0 to the start, so
    x <= -1 on them is infeasible: no answer may come back found."""
    w = np.array([[0.0, 0, 1], [1.0, 0, 1], [2.0, 1, 1]])
    system = build_system(w, np.array([1.0, 1.0]), 4)
    qp = _corridor_qp.solve_qp(system, np.array([0]), np.array([[1.0, 0, 0]]), np.array([-1.0]), "osqp")
    assert not qp.found and qp.free_values is None


def test_corridor_qp_matches_an_active_set_solver(monkeypatch):
    """Independent truth for corridor QPs: qpOASES (an active-set method, through CasADi) on the
    very problem handed to OSQP. The verified answer is its optimum to 1e-7 m; OSQP alone (1e-4
    tolerances) is millimetres off."""
    import casadi as ca

    if not ca.has_conic("qpoases"):
        pytest.skip("CasADi without qpOASES")
    problems, outcomes = [], []
    real_solve = _corridor_qp.qpsolvers.solve_problem
    real_qp = min_snap_qp.solve_qp

    def record_problem(problem, **kwargs):
        problems.append(problem)
        return real_solve(problem, **kwargs)

    def record_outcome(system, pieces, *args, **kwargs):
        out = real_qp(system, pieces, *args, **kwargs)
        outcomes.append((system, out))
        return out

    monkeypatch.setattr(_corridor_qp.qpsolvers, "solve_problem", record_problem)
    monkeypatch.setattr(min_snap_qp, "solve_qp", record_outcome)
    w, grid = corner_world(25, seed=0)
    assert MinimumSnap(collision="corridor").generate(w, grid=grid).success
    assert len(problems) == len(outcomes) >= 2
    worst_raw = 0.0
    for problem, (system, out) in zip(problems, outcomes):
        assert out.found and problem.G is not None
        h_ = ca.DM(problem.P)
        a_ = ca.DM(problem.G)
        solver = ca.conic("qp", "qpoases", {"h": h_.sparsity(), "a": a_.sparsity()},
                          {"printLevel": "none", "error_on_fail": True})
        x = np.array(solver(h=h_, g=problem.q, a=a_, lba=-np.inf, uba=problem.h)["x"]).ravel()
        length = float(np.median(np.linalg.norm(np.diff(system.waypoints, axis=0), axis=1)))
        s1 = system.block_preconditioner()
        truth = free_traj(system, length * (s1 @ x.reshape(3, -1).T))
        assert dense_deviation(free_traj(system, out.free_values), truth) < 1e-7
        assert out.max_violation_m <= _corridor_qp.FEASIBILITY_TOL_M
        worst_raw = max(worst_raw, out.deviation_m)
    assert worst_raw > 1e-4  # the unpolished ADMM answer would have been used as is


def test_backend_stdout_goes_to_the_log(capfd, caplog):
    """OSQP 1.1.3 prints "Polishing not needed" on stdout whatever its verbosity (polishing with
    no active row): solve_qp keeps it off stdout and logs it."""
    system = build_system(random_walk(5, seed=1), np.ones(5), 4)
    with caplog.at_level("DEBUG", logger="quadopt.trajectories._corridor_qp"):
        qp = _corridor_qp.solve_qp(system, *NO_ROWS, "osqp", settings={"polish": True})
    assert qp.found
    assert capfd.readouterr().out == ""
    assert "Polishing not needed" in caplog.text


# ---------------------------------------------------------------------------- robustness
@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_waypoints_under_a_centimetre_apart(name):
    cls, _ = GENERATORS[name]
    w = random_walk(40, step_m=0.004, seed=9)  # steps of a few mm
    assert np.linalg.norm(np.diff(w, axis=0), axis=1).max() < 0.02
    res = cls().generate(w)
    assert res.success and waypoint_error(res.trajectory, w) < 1e-6
    # mixed scales: a 5 mm hop between metre-long segments
    w = np.array([[0, 0, 1.0], [2.0, 0, 1.0], [2.005, 0, 1.0], [2.005, 3.0, 1.0], [0.0, 3.0, 2.0]])
    res = cls().generate(w)
    assert res.success and waypoint_error(res.trajectory, w) < 1e-6
    assert np.all(np.isfinite(res.trajectory.local_coefficients()))


@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_collinear_waypoints_stay_on_the_line(name):
    cls, _ = GENERATORS[name]
    u = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    w = np.array([0.0, 0.3, 0.35, 1.7, 4.0, 4.1])[:, None] * u + np.array([1.0, 1.0, 1.0])
    tr = cls().generate(w).trajectory
    p = tr(np.linspace(0, tr.duration, 3000))[:, :3] - w[0]
    off = p - (p @ u)[:, None] * u
    assert np.abs(off).max() < 1e-9
    assert waypoint_error(tr, w) < 1e-9


@pytest.mark.parametrize("name", ["minsnap", "minjerk"])
def test_thousand_segments(name):
    cls, _ = GENERATORS[name]
    w = random_walk(1000, seed=1)
    t0 = time.perf_counter()
    res = cls().generate(w)
    assert time.perf_counter() - t0 < 20.0  # a hang guard; speed lives in benchmarks/bench_trajectories.py
    assert res.success and res.trajectory.n_segments == 1000
    assert waypoint_error(res.trajectory, w) < 1e-6


def test_bad_requests_raise_clear_errors():
    with pytest.raises(ParameterError, match="solver"):
        MinimumSnap(solver="no-such-solver")
    with pytest.raises(ParameterError, match="solver"):
        plugin.create(plugin.TRAJECTORIES, "minsnap", solver="no-such-solver")
    with pytest.raises(ParameterError, match="collision"):
        MinimumSnap(collision="sometimes")
    with pytest.raises(ParameterError, match="unknown parameter"):
        plugin.create(plugin.TRAJECTORIES, "minjerk", order=5)
    with pytest.raises(ParameterError, match="method"):
        fixed_time_coefficients(random_walk(2), np.ones(2), method="dense")
    g = MinimumSnap()
    with pytest.raises(TrajectoryError):
        g.generate(np.array([[0.0, 0, 0]]))
    with pytest.raises(TrajectoryError):
        g.generate(np.array([[0.0, 0, 0], [1.0, np.nan, 0]]))
    with pytest.raises(TrajectoryError):
        g.generate(np.array([[0.0, 0, 0], [0.0, 0, 0]]))
    with pytest.raises(TrajectoryError):
        g.generate(random_walk(3), yaw="north")


def test_plugins_share_the_interface():
    for name in ("bangbang", "minsnap", "minjerk"):
        gen = plugin.create(plugin.TRAJECTORIES, name, accel=2.0, times="heuristic")
        spec = {p.name: p for p in gen.spec.params}
        assert spec["accel"].default == 1.5 and "heuristic" in spec["times"].choices
        r = gen.generate(random_walk(4, seed=2))
        assert r.success and r.generator == name and r.generation_time_s > 0
        assert isinstance(r.trajectory, Trajectory)
    assert set(plugin.names(plugin.TRAJECTORIES)) >= {"bangbang", "minsnap", "minjerk"}


def test_feasibility_enforced_by_time_scaling():
    w = np.array([[0.0, 0, 1], [0.0, 0, 4.0]])  # vertical: thrust m (g + a) at the peak
    r = MinimumSnap(accel=9.0).generate(w)
    assert r.success and any("thrust" in v for v in r.feasibility_violations)
    e = MinimumSnap(accel=9.0, enforce_feasibility=True).generate(w)
    assert e.success and e.time_scale > 1.0 and not e.feasibility_violations
    assert e.trajectory.duration == pytest.approx(r.trajectory.duration * e.time_scale, rel=1e-9)


@pytest.mark.parametrize("hop", [1e-7, 1e-9, 1e-12])
def test_a_nearly_singular_system_is_refused_on_every_machine(hop: float) -> None:
    """A hop of h m between two waypoints makes the snap system singular in floating point; LAPACK's
    factorisation may still succeed (it did on one machine at h = 1e-12 m, giving a 1.45e7 s
    trajectory), so the refusal rests on the condition-number bound, not on LAPACK failing (the
    system solved directly: check_waypoints refuses such waypoints before)."""
    w = np.array([[0, 0, 1], [1, 0, 1], [1 + hop, 0, 1], [2, 0, 1]], dtype=float)
    with pytest.raises(TrajectoryError, match="numerically singular"):
        solve_exact(build_system(w, heuristic_durations(w, 1.0, 2.0), 4))


@pytest.mark.parametrize("generator", ["bangbang", "minsnap", "minjerk", "timeopt"])
def test_waypoints_a_millionth_of_the_longest_segment_apart_are_refused_by_every_generator(generator: str) -> None:
    """Minimum jerk through a 1e-12 m hop returned "success" for a 90 s trajectory 60 m off the
    waypoints: every generator now refuses such a hop, naming it; 1e-6 of the longest passes."""
    from quadopt.generation import MIN_SEGMENT_RATIO

    w = np.array([[0.6, 0.6, 1.0], [2.0, 0.6, 1.0], [2.0 + 1e-12, 0.6, 1.0], [3.0, 0.6, 1.0]])
    with pytest.raises(TrajectoryError, match="waypoints 1 and 2 are 1e-12 m apart, less than 1e-06 of the longest"):
        plugin.load(plugin.TRAJECTORIES, generator)().generate(w)
    ok = w.copy()
    ok[2, 0] = 2.0 + 1.4 * MIN_SEGMENT_RATIO * 1.01  # the longest segment is 1.4 m
    if generator != "timeopt":  # (timeopt's NLP takes seconds; its checks are the same function)
        assert plugin.load(plugin.TRAJECTORIES, generator)().generate(ok).success


def test_the_condition_bound_is_below_the_true_condition_and_keeps_a_1_um_hop() -> None:
    """(max r_ii / min r_ii)^2 of the Cholesky factor never exceeds the 2-norm condition number
    (numpy's, from the dense matrix's singular values); a 1 um hop's system is still solved, and a
    2 um hop's trajectory's duration stays in line with a 1 cm hop's."""
    import scipy.linalg

    from quadopt.trajectories._spline_kernel import MAX_CONDITION_BOUND

    def bound_and_cond(hop: float) -> tuple[float, float]:
        w = np.array([[0, 0, 1], [1, 0, 1], [1 + hop, 0, 1], [2, 0, 1]], dtype=float)
        system = build_system(w, heuristic_durations(w, 1.0, 2.0), 4)
        ab = system.banded_upper()
        r = np.abs(scipy.linalg.cholesky_banded(ab, lower=False)[-1])
        dense = np.zeros((system.n_free, system.n_free))
        u = ab.shape[0] - 1
        for k in range(u + 1):  # upper band k: ab[u - k, j] = A[j - k, j]
            j = np.arange(k, system.n_free)
            dense[j - k, j] = dense[j, j - k] = ab[u - k, j]
        return float((r.max() / r.min()) ** 2), float(np.linalg.cond(dense))

    for hop in (1e-2, 1e-4):
        b, c = bound_and_cond(hop)
        assert b <= c * (1 + 1e-9), (hop, b, c)
    assert bound_and_cond(1e-6)[0] < MAX_CONDITION_BOUND
    d = [MinimumSnap().generate(np.array([[0, 0, 1], [1, 0, 1], [1 + h, 0, 1], [2, 0, 1]], dtype=float))
         .trajectory.duration for h in (1e-2, 2e-6)]  # 2e-6: just above check_waypoints' 1e-6 of the longest
    assert d[1] == pytest.approx(d[0], rel=0.05)
