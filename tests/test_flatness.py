"""Differential flatness against analytic truth and finite differences; feasibility checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadopt.errors import ParameterError, TrajectoryError
from quadopt.flatness import (
    FeasibilityLimits,
    check_feasibility,
    feasibility_time_scale,
    flat_state,
    trajectory_flat_state,
)
from quadopt.trajectory import Trajectory, hover
from quadopt.vehicle import crazyflie2

V = crazyflie2()
G = V.gravity


def circle(radius: float, omega: float, t: np.ndarray, yaw_follows: bool):
    c, s = np.cos(omega * t), np.sin(omega * t)
    z = np.zeros_like(t)
    acc = np.stack([-radius * omega**2 * c, -radius * omega**2 * s, z], axis=1)
    jerk = np.stack([radius * omega**3 * s, -radius * omega**3 * c, z], axis=1)
    snap = np.stack([radius * omega**4 * c, radius * omega**4 * s, z], axis=1)
    if yaw_follows:
        return acc, jerk, snap, omega * t + 0.3, np.full_like(t, omega), z
    return acc, jerk, snap, np.full_like(t, 0.3), z, z


def test_hover_is_weight_and_identity():
    st = flat_state(np.zeros((3, 3)), np.zeros((3, 3)), np.zeros((3, 3)), np.zeros(3), np.zeros(3))
    np.testing.assert_allclose(st.thrust, V.mass * G)
    np.testing.assert_allclose(st.quaternion, [[0, 0, 0, 1]] * 3, atol=1e-15)
    np.testing.assert_allclose(st.body_rates, 0.0)
    np.testing.assert_allclose(st.torque, 0.0)
    st = trajectory_flat_state(hover([1, 1, 1], 2.0, yaw=0.5), np.array([0.5]))
    np.testing.assert_allclose(st.quaternion[0], Rotation.from_euler("z", 0.5).as_quat(), atol=1e-14)


@pytest.mark.parametrize("a", [0.5, 1.5, 5.0])
def test_constant_acceleration_tilt(a):
    acc = np.array([[a, 0.0, 0.0], [0.0, -a, 0.0]])
    st = flat_state(acc, np.zeros((2, 3)), np.zeros((2, 3)), np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(st.tilt, math.atan(a / G), rtol=1e-12)
    np.testing.assert_allclose(st.thrust, V.mass * math.hypot(a, G), rtol=1e-12)
    # pitching forward for +x: body z leans to +x
    assert st.rotation[0, 0, 2] > 0 and st.rotation[1, 1, 2] < 0


def test_circle_with_yaw_following_rotates_uniformly():
    """The body frame rotates about world z at omega: omega_body = R^T (0, 0, omega), alpha = 0."""
    t = np.linspace(0, 4, 9)
    radius, omega = 1.2, 1.7
    st = flat_state(*circle(radius, omega, t, yaw_follows=True), vehicle=V)
    expected = omega * st.rotation[:, 2, :]  # R^T e3 = third row of R
    np.testing.assert_allclose(st.body_rates, expected, atol=1e-12)
    np.testing.assert_allclose(st.angular_acceleration, 0.0, atol=1e-10)
    inertia = np.array(V.inertia)
    np.testing.assert_allclose(st.torque, np.cross(st.body_rates, st.body_rates * inertia), atol=1e-15)
    np.testing.assert_allclose(st.tilt, math.atan(radius * omega**2 / G), rtol=1e-12)


def test_rates_and_angular_acceleration_match_finite_differences():
    """Independent of the formulas: omega = vee(R^T dR/dt), alpha = d omega/dt, numerically."""
    h = 1e-5
    t0 = np.array([0.4, 1.1, 2.3])
    for follows in (False, True):
        states = [flat_state(*circle(0.8, 2.1, t0 + k * h, follows)) for k in (-1, 0, 1)]
        r_dot = (states[2].rotation - states[0].rotation) / (2 * h)
        skew = np.einsum("nji,njk->nik", states[1].rotation, r_dot)
        omega_fd = np.stack([skew[:, 2, 1], skew[:, 0, 2], skew[:, 1, 0]], axis=1)
        np.testing.assert_allclose(states[1].body_rates, omega_fd, atol=1e-6)
        alpha_fd = (states[2].body_rates - states[0].body_rates) / (2 * h)
        np.testing.assert_allclose(states[1].angular_acceleration, alpha_fd, atol=1e-5)


def test_quaternion_is_xyzw_of_the_rotation():
    t = np.linspace(0, 1, 5)
    st = flat_state(*circle(1.0, 1.0, t, True))
    np.testing.assert_allclose(Rotation.from_quat(st.quaternion).as_matrix(), st.rotation, atol=1e-12)
    assert st.quaternion.shape == (5, 4)


def test_shape_errors():
    with pytest.raises(TrajectoryError, match="jerk"):
        flat_state(np.zeros((3, 3)), np.zeros((2, 3)), None, np.zeros(3), np.zeros(3))
    with pytest.raises(TrajectoryError, match="acceleration"):
        flat_state(np.zeros((3, 2)), np.zeros((3, 2)), None, np.zeros(3), np.zeros(3))


def _constant_acceleration(a: np.ndarray, duration: float = 1.0) -> Trajectory:
    c = np.zeros((1, 3, 4))
    c[0, 2, :3] = 0.5 * np.asarray(a)
    return Trajectory.from_local_coefficients([duration], c)


def test_check_feasibility_thrust_and_tilt():
    ok = check_feasibility(hover([0, 0, 1], 1.0))
    assert ok.feasible and ok.max_thrust_n == pytest.approx(V.mass * G)
    assert ok.thrust_limit_n == pytest.approx(0.8 * 0.575)
    up = check_feasibility(_constant_acceleration([0, 0, 8.0]))
    assert not up.feasible and "thrust" in up.violations[0]
    side = check_feasibility(_constant_acceleration([12.0, 0, 0]), limits=FeasibilityLimits(thrust_fraction=1.0))
    assert any("tilt" in v for v in side.violations)
    assert side.max_tilt_rad == pytest.approx(math.atan(12.0 / G))


def test_check_feasibility_body_rates():
    # yaw spinning at 40 rad/s exceeds the 17.45 rad/s yaw-rate limit
    c = np.zeros((1, 2, 4))
    c[0, 1, 3] = 40.0
    rep = check_feasibility(Trajectory.from_local_coefficients([1.0], c))
    assert any("yaw rate" in v for v in rep.violations)
    assert rep.max_yaw_rate_rad_s == pytest.approx(40.0)


def test_acceleration_jump_reported():
    c = np.zeros((2, 3, 4))
    c[0, 2, 0] = 0.5
    c[1, 0, 0], c[1, 1, 0], c[1, 2, 0] = 0.5, 1.0, -0.5
    rep = check_feasibility(Trajectory.from_local_coefficients([1.0, 1.0], c))
    assert rep.max_acceleration_jump_m_s2 == pytest.approx(2.0)


def test_time_scale_is_the_smallest_feasible_stretch():
    traj = _constant_acceleration([0, 0, 8.0])
    k = feasibility_time_scale(traj)
    assert k is not None and k > 1
    assert check_feasibility(traj.time_scaled(k)).feasible
    assert not check_feasibility(traj.time_scaled(k / 1.01)).feasible
    # analytic: m (g + 8 / k^2) = 0.8 * 0.575
    k_true = math.sqrt(8.0 / (0.8 * 0.575 / V.mass - G))
    assert k == pytest.approx(k_true, rel=0.006)
    assert feasibility_time_scale(hover([0, 0, 1], 1.0)) == 1.0
    assert feasibility_time_scale(traj, limits=FeasibilityLimits(thrust_fraction=0.5)) is None  # below hover


def test_bad_limits_and_dt():
    with pytest.raises(ParameterError):
        FeasibilityLimits(thrust_fraction=1.5)
    with pytest.raises(ParameterError):
        FeasibilityLimits(max_tilt_rad=0.0)
    with pytest.raises(ParameterError):
        check_feasibility(hover([0, 0, 1], 1.0), dt=0.0)


def test_speed_limit_is_checked_and_enforced():
    """Far-apart waypoints at a modest acceleration: bang-bang's peak speed sqrt(a L) far exceeds the
    10 m/s limit, which the report now says; stretching time brings it to the limit."""
    from quadopt.pipeline import generate

    w = np.array([[0.0, 0.0, 1.0], [1000.0, 0.0, 1.0]])
    r = generate(w, "bangbang", accel=1.5)
    peak = np.sqrt(1.5 * 1000.0)  # rest to rest: v_max = a T / 2 = sqrt(a L)
    assert r.trajectory.peak_norm(1) == pytest.approx(peak, rel=1e-9)
    assert any(v.startswith(f"speed {peak:.2f} m/s exceeds 10 m/s") for v in r.feasibility_violations)
    fixed = generate(w, "bangbang", accel=1.5, enforce_feasibility=True)
    assert not fixed.feasibility_violations
    assert fixed.trajectory.peak_norm(1) == pytest.approx(10.0, rel=0.01)
    assert fixed.time_scale == pytest.approx(peak / 10.0, rel=0.01)
