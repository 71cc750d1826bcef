"""Bang-bang, the report's baseline: the physics of section 3.2 made exact."""

from __future__ import annotations

import numpy as np
import pytest
from _trajectory_checks import jumps

from quadopt import plugin
from quadopt.errors import ParameterError, TrajectoryError
from quadopt.generation import GenerationStatus
from quadopt.planning import PlanningProblem
from quadopt.trajectories.bangbang import BangBang
from quadopt.world import load_world

W = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [1.0, 2.0, 1.5], [-0.5, 2.0, 0.5]])


def test_registered_with_report_default():
    gen = plugin.create(plugin.TRAJECTORIES, "bangbang")
    assert gen.params.accel == 1.5
    assert {p.name for p in gen.spec.params} >= {"accel", "times"}


@pytest.mark.parametrize("accel", [0.5, 1.5, 4.0])
def test_segment_time_is_sqrt_4L_over_a_exactly(accel):
    r = BangBang(accel=accel).generate(W)
    assert r.success
    tr = r.trajectory
    length = np.linalg.norm(np.diff(W, axis=0), axis=1)
    seg_t = tr.durations.reshape(-1, 2).sum(axis=1)
    np.testing.assert_allclose(seg_t, np.sqrt(4 * length / accel), rtol=1e-14)
    np.testing.assert_allclose(tr.duration, np.sqrt(4 * length / accel).sum(), rtol=1e-14)
    assert tr.degree == 2 and tr.n_segments == 2 * (W.shape[0] - 1)


def test_acceleration_is_plus_then_minus_a_along_the_segment():
    a = 1.5
    tr = BangBang(accel=a).generate(W).trajectory
    u = np.diff(W, axis=0)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    mid = tr.breaks[:-1] + 0.5 * tr.durations
    acc = tr(mid, 2)[:, :3]
    np.testing.assert_allclose(acc[0::2], a * u, atol=1e-12)
    np.testing.assert_allclose(acc[1::2], -a * u, atol=1e-12)
    t = np.linspace(0, tr.duration, 4001)
    assert np.linalg.norm(tr(t, 2)[:, :3], axis=1).max() == pytest.approx(a, rel=1e-12)


def test_passes_and_rests_at_every_waypoint():
    tr = BangBang().generate(W).trajectory
    t_wp = tr.breaks[0::2]
    np.testing.assert_allclose(tr(t_wp)[:, :3], W, atol=1e-12)
    np.testing.assert_allclose(tr(t_wp, 1)[:, :3], 0.0, atol=1e-12)
    # p(t) = w + u a t^2 / 2 on the first half
    t = 0.3 * tr.durations[0]
    np.testing.assert_allclose(tr(t)[:3], W[0] + np.array([1, 0, 0]) * 1.5 * t**2 / 2, atol=1e-12)


def test_position_and_velocity_continuous_acceleration_jumps():
    tr = BangBang().generate(W).trajectory
    assert jumps(tr, 0).max() < 1e-12
    assert jumps(tr, 1).max() < 1e-12
    assert jumps(tr, 2).max() > 1.0  # bang-bang switches


def test_path_is_the_polyline():
    tr = BangBang().generate(W).trajectory
    t = np.linspace(0, tr.duration, 2001)
    p = tr(t)[:, :3]
    seg = np.searchsorted(tr.breaks[0::2], t, side="right") - 1
    seg = np.clip(seg, 0, W.shape[0] - 2)
    a, b = W[seg], W[seg + 1]
    u = (b - a) / np.linalg.norm(b - a, axis=1, keepdims=True)
    off = (p - a) - np.einsum("ij,ij->i", p - a, u)[:, None] * u
    assert np.abs(off).max() < 1e-12


def test_constant_yaw_column():
    tr = BangBang().generate(W, yaw=0.7).trajectory
    t = np.linspace(0, tr.duration, 50)
    np.testing.assert_allclose(tr.yaw(t), 0.7)
    np.testing.assert_allclose(tr.yaw(t, 1), 0.0)


def test_optimised_times_are_its_own_and_bad_input_is_refused():
    """Bang-bang's timing already is the minimum-time rest-to-rest motion of each segment under
    |a| <= accel (Pontryagin: full acceleration, then full deceleration), so 'optimised' is the same."""
    a = BangBang(accel=2.0).generate(W).trajectory
    b = plugin.create(plugin.TRAJECTORIES, "bangbang", accel=2.0, times="optimised").generate(W).trajectory
    np.testing.assert_array_equal(a.ppoly.c, b.ppoly.c)
    with pytest.raises(ParameterError, match="times"):
        BangBang(times="fastest")
    with pytest.raises(ParameterError, match="accel"):
        BangBang(accel=-1.0)
    with pytest.raises(TrajectoryError):
        BangBang().generate(np.array([[0, 0, 0], [0, 0, 0.0]]))
    with pytest.raises(TrajectoryError):
        BangBang().generate(W, yaw=float("nan"))


def test_grid_collision_is_a_status():
    prob = PlanningProblem.from_world(load_world("maze1"))
    through_wall = np.array([prob.start, prob.goal])  # straight through the walls
    r = BangBang().generate(through_wall, grid=prob.grid)
    assert r.status is GenerationStatus.COLLISION and r.trajectory is None
    assert "segment 0" in r.message


def test_feasibility_reported_and_enforced():
    w = np.array([[0, 0, 1.0], [0, 0, 3.0]])  # vertical climb: thrust m (g + a)
    r = BangBang(accel=8.0).generate(w)
    assert r.success and any("thrust" in v for v in r.feasibility_violations)
    e = BangBang(accel=8.0, enforce_feasibility=True).generate(w)
    assert e.success and e.time_scale > 1.0 and not e.feasibility_violations
    # the stretched bang-bang accelerates at a / k^2
    acc = np.abs(e.trajectory(0.01, 2)[2])
    assert acc == pytest.approx(8.0 / e.time_scale**2, rel=1e-9)
