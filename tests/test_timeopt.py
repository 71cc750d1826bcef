"""Time-optimal generator (timeopt) and its point-mass lower bound: closed forms (bang-bang time,
the septic rest-to-rest piece, the tilt-limited acceleration), the NLP's limit formulas against
quadopt.flatness, the properties every generator has (waypoints, rest, continuity to jerk read off
the coefficients, collision-free and within the limits on a dense sample), robustness statuses."""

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
from quadopt.crazyflie import MAX_PIECES, crazyflie_rows
from quadopt.errors import ParameterError, TrajectoryError
from quadopt.flatness import FeasibilityLimits, _kinematics, check_feasibility
from quadopt.generation import GenerationStatus, TimeAllocation
from quadopt.occupancy import OccupancyGrid
from quadopt.pipeline import FlyConfig, fly
from quadopt.planning import PlanningProblem
from quadopt.trajectories import _timeopt_nlp as nlp
from quadopt.trajectories.min_snap_qp import MinimumSnap
from quadopt.trajectories.synthetic import corner_world, random_walk
from quadopt.trajectories.timeopt import TimeOptimal, nlp_limits, point_mass_lower_bound, waypoint_times
from quadopt.trajectory import Trajectory
from quadopt.vehicle import crazyflie2
from quadopt.world import World, load_world

#: Limits that leave only an ``accel`` bound (thrust and tilt out of reach, rates unbounded).
ACCEL_ONLY = FeasibilityLimits(thrust_fraction=1.0, max_tilt_rad=math.radians(89.0),
                               max_body_rate_rad_s=1e4, max_yaw_rate_rad_s=1e4)


def exact_check(traj: Trajectory, grid: OccupancyGrid, dt: float = 1e-3) -> bool:
    """Independent of the generator's sampling: every chord of a 1 ms sampling, exact slab test."""
    t = np.arange(traj.t_start, traj.t_end + dt, dt)
    p = traj(np.minimum(t, traj.t_end))[:, :3]
    return not grid.segments_in_collision(p[:-1], p[1:]).any()


def assert_generator_properties(traj: Trajectory, w: np.ndarray, limits: FeasibilityLimits | None = None) -> None:
    """Degree <= 7, waypoints in order, rest at both ends, continuous up to jerk, within the
    flatness limits on a 1 ms sample."""
    assert traj.degree <= 7
    assert np.abs(traj(waypoint_times(traj))[:, :3] - traj.waypoints).max() < 1e-9
    assert np.abs(traj.waypoints[[0, -1]] - w[[0, -1]]).max() == 0.0
    # every given waypoint is a knot, in order (minimum snap may have inserted more)
    idx = [int(np.argmin(np.linalg.norm(traj.waypoints - p, axis=1))) for p in w]
    assert np.all(np.diff(idx) > 0) and np.abs(traj.waypoints[idx] - w).max() == 0.0
    for nu in (1, 2, 3):
        assert np.abs(start_derivative(traj, nu)[:3]).max() < 1e-9
        assert np.abs(end_derivative(traj, nu)[:3]).max() < 1e-6 * max(1.0, np.abs(traj.local_coefficients()).max())
    scale = [np.abs(traj(np.linspace(0, traj.duration, 500), nu)[:, :3]).max() + 1.0 for nu in range(4)]
    for nu in range(4):
        assert jumps(traj, nu)[:, :3].max() < 1e-7 * scale[nu], nu
    rep = check_feasibility(traj, limits=limits, dt=1e-3)
    assert rep.feasible, rep.violations


# ---------------------------------------------------------------------------- closed forms
def test_straight_line_approaches_the_bang_bang_time():
    """Only |a| <= a: the minimum time is bang-bang's sqrt(4 L / a). The spline needs zero
    acceleration and jerk at the rest ends and continuous jerk, so it ramps; with five pieces and
    a tiny regulariser it comes within 5 %, and never below the bound."""
    length, a = 4.0, 3.0
    w = np.array([[0.0, 0.0, 1.0], [length, 0.0, 1.0]])
    bang = math.sqrt(4 * length / a)
    res = TimeOptimal(limits=ACCEL_ONLY, accel=a, end_pieces=5, smoothing=1e-6).generate(w)
    assert res.success, res.message
    tr = res.trajectory
    assert bang <= tr.duration <= 1.05 * bang, tr.duration / bang
    assert tr.peak_norm(2) <= a * (1 + 1e-6)
    p = tr(np.linspace(0, tr.duration, 2001))[:, :3]
    assert np.abs(p[:, 1:] - w[0, 1:]).max() < 1e-4  # stays on the line (to the solver tolerance)
    assert np.all(np.diff(p[:, 0]) >= -1e-9)  # never backs up
    assert_generator_properties(tr, w, ACCEL_ONLY)
    # the point mass is bang-bang itself
    lb = point_mass_lower_bound(w, limits=ACCEL_ONLY, accel=a)
    assert lb.success and lb.duration_s == pytest.approx(bang, rel=1e-6)


def test_one_rest_to_rest_piece_is_the_septic_closed_form():
    """One degree-7 piece at rest at both ends has no freedom but its duration: the septic
    smoothstep L (35 s^4 - 84 s^5 + 70 s^6 - 20 s^7), whose fastest time under |a| <= a is
    sqrt(L max|s''| / a), the peak at s = (5 - sqrt(5)) / 10."""
    length, a = 2.5, 4.0
    s = (5 - math.sqrt(5)) / 10
    peak = 420 * s**2 - 1680 * s**3 + 2100 * s**4 - 840 * s**5
    w = np.array([[1.0, 1.0, 1.0], [1.0, 1.0 + length, 1.0]])
    res = TimeOptimal(limits=ACCEL_ONLY, accel=a, end_pieces=1).generate(w)
    assert res.success and res.trajectory.n_segments == 1
    assert res.trajectory.duration == pytest.approx(math.sqrt(length * peak / a), rel=1e-3)


def _slab_grid(length: float, half_height: float) -> OccupancyGrid:
    """An empty room whose free space is a thin horizontal slab around z = 1 (no vertical detour)."""
    world = World.from_dict({"bounds": {"extents": [-1.0, length + 1.0, -1.0, 1.0, 0.5, 1.5]}, "blocks": []},
                            source="<slab>", name="slab")
    return OccupancyGrid.build(world, 0.05, 0.1, bounds_margin=[0.1, 0.1, 0.1, 0.1, 0.5 - half_height,
                                                                 0.5 - half_height])


def test_tilt_limited_segment_against_the_closed_form():
    """Level flight with tilt <= theta allows |a| <= g tan(theta): bang-bang time
    sqrt(4 L / (g tan theta)). The point mass meets it; the spline (ramps, as on the straight line)
    is within 8 % of it; the tilt limit is what binds."""
    length, tilt = 3.0, math.radians(30.0)
    lim = FeasibilityLimits(thrust_fraction=1.0, max_tilt_rad=tilt, max_body_rate_rad_s=1e4,
                            max_yaw_rate_rad_s=1e4)
    g = crazyflie2().gravity
    bang = math.sqrt(4 * length / (g * math.tan(tilt)))
    w = np.array([[0.0, 0.0, 1.0], [length, 0.0, 1.0]])
    grid = _slab_grid(length, 0.01)
    lb = point_mass_lower_bound(w, grid, limits=lim)
    assert lb.success and lb.duration_s == pytest.approx(bang, rel=5e-3)
    res = TimeOptimal(limits=lim, end_pieces=5, smoothing=1e-6).generate(w, grid=grid)
    assert res.success, res.message
    tr = res.trajectory
    assert bang * (1 - 5e-3) <= tr.duration <= 1.08 * bang, tr.duration / bang
    rep = check_feasibility(tr, limits=lim, dt=1e-3)
    assert rep.feasible and rep.max_tilt_rad > 0.97 * tilt
    assert exact_check(tr, grid)


def test_nlp_limit_rows_match_flatness():
    """The NLP's sampled rows against quadopt.flatness on random pieces: thrust row = |f|^2/F^2 - 1,
    the tilt cone's sign is the tilt limit's, the rate row's zero is the roll-pitch rate limit, and
    at constant yaw |body yaw rate| <= roll-pitch rate / cos(tilt) (the conservative bound the NLP
    imposes instead of a yaw-rate row)."""
    rng = np.random.default_rng(3)
    v = crazyflie2()
    lim = nlp_limits(v, FeasibilityLimits(), None)
    samples = 8
    fn = nlp._piece_function(0, samples, False)
    yaw = 0.4
    glob = nlp.global_params(0.7, 0.5, lim, 0.0)
    tilt_lim = math.atan(lim.tan_tilt)
    checked = 0
    for _ in range(40):
        pa, pb = rng.normal(size=3), rng.normal(size=3)
        xa, xb = rng.normal(scale=0.5, size=9), rng.normal(scale=0.5, size=9)
        theta = rng.uniform(0.5, 2.0)
        g_rows, _ = fn(pa, xa, pb, xb, theta, np.zeros(0), np.zeros(0), glob)
        rows = np.asarray(g_rows).ravel().reshape(4, samples)
        # the same piece through the independent Hermite -> coefficients path
        tau, length = 0.7, 0.5
        scale = (length / tau ** np.arange(1, 4))[:, None]
        d = lambda x, scale=scale: np.stack([x[0:3], x[3:6], x[6:9]]) * scale  # noqa: E731
        c = nlp.spline_coefficients(np.stack([pa, pb]), np.stack([d(xa), d(xb)]), np.array([tau * theta]))
        tr = Trajectory.from_local_coefficients([tau * theta], np.concatenate([c, np.zeros((1, 8, 1))], axis=2))
        t = np.arange(samples) / samples * tau * theta
        acc, jrk = tr(t, 2)[:, :3], tr(t, 3)[:, :3]
        k = _kinematics(acc, jrk, np.full(samples, yaw), np.zeros(samples), v.gravity)
        np.testing.assert_allclose(rows[0], (k.nrm / lim.thrust_accel) ** 2 - 1, rtol=1e-9, atol=1e-9)
        tilt = np.arccos(np.clip(k.b3[:, 2], -1, 1))
        upright = k.b3[:, 2] > 0
        assert np.all((rows[1][upright] <= 0) == (tilt[upright] <= tilt_lim))
        rate = np.hypot(k.omega[:, 0], k.omega[:, 1])
        w2 = glob[nlp._W2]
        assert np.all((rows[3] <= 0) == (rate <= math.sqrt(w2)))
        ok = upright & (tilt <= tilt_lim)
        assert np.all(np.abs(k.omega[ok, 2]) <= rate[ok] / np.cos(tilt[ok]) * (1 + 1e-9) + 1e-12)
        checked += int(ok.sum())
    assert checked > 50


# ---------------------------------------------------------------------------- mazes
@pytest.fixture(scope="module")
def maze_results():
    if "astar" not in plugin.names(plugin.PLANNERS):
        pytest.skip("the astar planner is not installed")
    out = {}
    for name, (prob, waypoints) in planned_mazes().items():
        out[name] = (prob, waypoints, TimeOptimal().generate(waypoints, grid=prob.grid))
    return out


def test_mazes_collision_free_feasible_and_faster_than_minimum_snap(maze_results):
    """On maze1-3: the property suite on a dense sample, collision-free at 1 ms, faster than the
    flatness-limited minimum snap it starts from (computed here independently), and no faster than
    the point-mass lower bound through the same corridors."""
    for maze, (prob, w, res) in maze_results.items():
        assert res.success and "minimum-snap initial guess" not in res.message, (maze, res.message)
        tr = res.trajectory
        assert_generator_properties(tr, w)
        assert exact_check(tr, prob.grid), maze
        ms = MinimumSnap(accel=1e3, max_speed=1e3, times="optimised",
                         enforce_feasibility=True).generate(w, grid=prob.grid)
        assert ms.success and not ms.feasibility_violations
        assert tr.duration < 0.9 * ms.trajectory.duration, (maze, tr.duration, ms.trajectory.duration)
        lb = point_mass_lower_bound(tr.waypoints, prob.grid, initial=tr)
        assert lb.success and lb.duration_s < tr.duration < 1.3 * lb.duration_s, (maze, tr.duration, lb.duration_s)
        assert tr.n_segments <= MAX_PIECES and crazyflie_rows(tr).shape == (tr.n_segments, 33)


def test_deterministic(maze_results):
    prob, w, first = maze_results["maze2"]
    again = TimeOptimal().generate(w, grid=prob.grid)
    np.testing.assert_array_equal(again.trajectory.local_coefficients(), first.trajectory.local_coefficients())
    np.testing.assert_array_equal(again.trajectory.breaks, first.trajectory.breaks)


def test_accel_bound_is_respected_by_both(maze_results):
    prob, w, free = maze_results["maze1"]
    res = TimeOptimal(accel=5.0).generate(w, grid=prob.grid)
    assert res.success
    assert res.trajectory.peak_norm(2) <= 5.0 * (1 + 1e-6)
    assert res.trajectory.duration > free.trajectory.duration
    lb = point_mass_lower_bound(res.trajectory.waypoints, prob.grid, accel=5.0, initial=res.trajectory)
    assert lb.success and np.linalg.norm(lb.accelerations, axis=1).max() <= 5.0 * (1 + 1e-6)
    assert lb.duration_s < res.trajectory.duration


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(n=st.integers(1, 6), seed=st.integers(0, 50))
def test_property_random_waypoints(n, seed):
    w = random_walk(n, seed=seed)
    res = TimeOptimal().generate(w)
    assert res.success, res.message
    assert_generator_properties(res.trajectory, w)


def test_corner_world_corridors_hold():
    w, grid = corner_world(10, seed=4)
    res = TimeOptimal().generate(w, grid=grid)
    assert res.success and "collision-free (verified)" in res.message, res.message
    assert exact_check(res.trajectory, grid)
    w, grid = corner_world(25, seed=4)
    unconstrained = TimeOptimal(collision="none").generate(w, grid=grid)  # cuts a corner
    assert unconstrained.status is GenerationStatus.COLLISION and "collision='none'" in unconstrained.message


# ---------------------------------------------------------------------------- robustness
def test_limits_too_tight_are_a_status():
    w = random_walk(3, seed=1)
    res = TimeOptimal(limits=FeasibilityLimits(thrust_fraction=0.4)).generate(w)  # 0.4 x 1.95 weights
    assert res.status is GenerationStatus.INFEASIBLE and "limits too tight" in res.message
    assert res.trajectory is None


def test_colliding_segment_is_a_status():
    prob = PlanningProblem.from_world(load_world("maze1"))
    res = TimeOptimal().generate(np.array([prob.start, prob.goal]), grid=prob.grid)
    assert res.status is GenerationStatus.COLLISION and "segment 0" in res.message


def test_solver_failure_falls_back_or_is_a_status():
    """A 50 % margin leaves the NLP less thrust than hover needs: IPOPT finds it infeasible. The
    result is the (feasible) minimum-snap guess with the reason, or INFEASIBLE without fallback."""
    w = random_walk(4, seed=2)
    res = TimeOptimal(margin=0.5).generate(w)
    assert res.success and "returning the minimum-snap initial guess" in res.message and "IPOPT" in res.message
    assert "minimum-snap initial guess" in res.fallback  # said apart from a success of its own
    ms = MinimumSnap(accel=1e3, max_speed=1e3, times="optimised", enforce_feasibility=True).generate(w)
    assert res.trajectory.duration == pytest.approx(ms.trajectory.duration, rel=1e-12)
    strict = TimeOptimal(margin=0.5, fallback=False).generate(w)
    assert strict.status is GenerationStatus.INFEASIBLE and strict.trajectory is None and "IPOPT" in strict.message
    assert strict.fallback == "" and TimeOptimal().generate(w).fallback == ""


def test_a_flight_on_the_fallback_says_so():
    """The mission's warnings and its record (runs.csv's ``trajectory_fallback``) tell a flight
    on timeopt's minimum-snap fallback from one on its own solution."""
    from quadopt.pipeline import FlyConfig, fly
    fell = fly(FlyConfig(world="maze1", trajectory="timeopt", trajectory_params={"margin": 0.5}))
    own = fly(FlyConfig(world="maze1", trajectory="timeopt"))
    assert fell.summary()["trajectory_fallback"] is True and own.summary()["trajectory_fallback"] is False
    assert any("timeopt returned its fallback" in w for w in fell.warnings)
    assert not any("fallback" in w for w in own.warnings)


def test_time_limit_is_honoured():
    w = random_walk(12, seed=3)
    TimeOptimal().generate(w)  # build the NLPs of this size first
    t0 = time.perf_counter()
    res = TimeOptimal(time_limit=0.05).generate(w)
    assert time.perf_counter() - t0 < 2.0  # a hang guard: the deadline stops IPOPT
    assert res.success  # the minimum-snap guess at worst


def test_parameters_and_interface():
    gen = plugin.create(plugin.TRAJECTORIES, "timeopt")
    spec = {p.name: p for p in gen.spec.params}
    assert spec["accel"].default is None and spec["times"].choices == (TimeAllocation.OPTIMISED,)
    assert {"time_limit", "collision", "samples_per_piece", "check_feasibility"} <= set(spec)
    with pytest.raises(ParameterError, match="times"):
        plugin.create(plugin.TRAJECTORIES, "timeopt", times="heuristic")
    with pytest.raises(ParameterError, match="unknown parameter"):
        plugin.create(plugin.TRAJECTORIES, "timeopt", order=5)
    with pytest.raises(ParameterError, match="accel"):
        TimeOptimal(accel=-1.0)
    with pytest.raises(ParameterError, match="collision"):
        TimeOptimal(collision="repair")
    with pytest.raises(TrajectoryError):
        gen.generate(np.array([[0.0, 0, 0]]))
    with pytest.raises(TrajectoryError):
        gen.generate(random_walk(2), yaw="north")
    r = plugin.create(plugin.TRAJECTORIES, "timeopt", accel=4.0, times="optimised").generate(random_walk(3, seed=5),
                                                                                           yaw=0.3)
    assert r.success and r.generator == "timeopt" and r.generation_time_s > 0
    assert isinstance(r.trajectory, Trajectory) and np.all(r.trajectory(np.linspace(0, 1, 5))[:, 3] == 0.3)
    with pytest.raises(TrajectoryError, match="nodes_per_segment"):
        point_mass_lower_bound(random_walk(2), nodes_per_segment=1)


def test_flies_in_the_pipeline():
    r = fly(FlyConfig(world="maze1", trajectory="timeopt", controller_params={"feedforward": True}))
    assert r.success and r.metrics.reached_goal, r.message
    s = r.summary()
    assert s["trajectory"] == "timeopt" and s["times"] == "optimised" and s["accel"] is None



def test_a_failed_flight_at_the_vehicles_limits_names_the_limit():
    """timeopt at its defaults uses nearly all of the tilt limit: with the feed-forward off se3 cannot
    track it, and the warning says which limit and what to turn on; with it on the flight succeeds."""
    from quadopt.flatness import FeasibilityLimits, check_feasibility
    from quadopt.pipeline import FlyConfig, fly
    off = fly(FlyConfig(world="maze1", trajectory="timeopt"))
    on = fly(FlyConfig(world="maze1", trajectory="timeopt", controller_params={"feedforward": True}))
    share = check_feasibility(off.trajectory).max_tilt_rad / FeasibilityLimits().max_tilt_rad
    assert not off.success and share > 0.9 and on.success
    hint = [w for w in off.warnings if "of the vehicle's tilt limit" in w]
    assert hint and hint[0].startswith(f"the reference uses {share:.0%}") and "feedforward=true" in hint[0]
    assert not any("of the vehicle's" in w for w in on.warnings)


def test_a_nanometre_path_falls_back_instead_of_crashing() -> None:
    """One segment of 1 nm: the NLP's time scale to the eighth power underflows (it raised
    ZeroDivisionError); the minimum-snap guess is returned as the fallback, and says why."""
    import quadopt

    r = quadopt.generate(np.array([[0.6, 0.6, 1.0], [0.6, 0.6, 1.0 + 1e-9]]), "timeopt")
    assert r.success and r.fallback and "too short for the NLP's scaling" in r.message


def test_an_nlp_beyond_the_memory_limit_is_refused_before_it_is_built(monkeypatch) -> None:
    """1000 waypoints made a 3.57 GB NLP under a 2 GB limit: the estimate (pieces x samples) refuses it first."""
    import quadopt
    from quadopt.errors import ResourceLimitError
    from quadopt.resources import MEMORY_LIMIT_ENV

    monkeypatch.setenv(MEMORY_LIMIT_ENV, "2")
    w = np.array([[i % 2 * 1.0, 0.0, 0.0] for i in range(1000)])
    with pytest.raises(ResourceLimitError, match="timeopt's NLP .about 1003 pieces x 8 samples."):
        quadopt.generate(w, "timeopt")
    # one segment is both the first and the last: end_pieces (3) pieces in all, as the NLP builds it
    monkeypatch.setenv(MEMORY_LIMIT_ENV, "0.005")  # 5 MB: above the waypoint check, below 3 x 8 x 450 kB
    with pytest.raises(ResourceLimitError, match="timeopt's NLP .about 3 pieces x 8 samples."):
        quadopt.generate(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0]]), "timeopt")
