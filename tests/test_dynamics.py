"""Rigid-body and rotor dynamics against analytic truth and an independent implementation."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadopt.dynamics import hover_state, rk4_step, state_derivative
from quadopt.vehicle import crazyflie2

CF = crazyflie2()


def reference_derivative(x: np.ndarray, ncmd: np.ndarray, v=CF) -> np.ndarray:
    """A second implementation with scipy Rotation and numpy cross products."""
    R = Rotation.from_quat(x[6:10]).as_matrix()
    w = x[10:13]
    n2 = x[13:17] ** 2
    u = v.allocation_matrix() @ n2
    J = np.diag(v.inertia)
    dv = (R @ np.array([0, 0, u[0]]) - np.array(v.drag) * x[3:6]) / v.mass - np.array([0, 0, v.gravity])
    dw = np.linalg.solve(J, u[1:] - np.cross(w, J @ w))
    # q' = 0.5 * q (x) (w, 0), Hamilton product, scalar last
    Omega = np.array([[0, w[2], -w[1], w[0]], [-w[2], 0, w[0], w[1]], [w[1], -w[0], 0, w[2]],
                      [-w[0], -w[1], -w[2], 0]])
    dq = 0.5 * Omega @ x[6:10]
    dn = (ncmd - x[13:17]) / v.motor_time_constant
    return np.concatenate([x[3:6], dv, dq, dw, dn])


def test_derivative_matches_independent_model() -> None:
    rng = np.random.default_rng(1)
    v = dataclasses.replace(CF, drag=(0.01, 0.02, 0.03))
    for _ in range(20):
        x = np.concatenate([rng.normal(size=3), rng.normal(size=3), Rotation.random(random_state=rng).as_quat(),
                            rng.normal(scale=3, size=3), rng.uniform(500, 2500, 4)])
        ncmd = rng.uniform(0, 2500, 4)
        np.testing.assert_allclose(state_derivative(x, ncmd, v), reference_derivative(x, ncmd, v), rtol=1e-10,
                                   atol=1e-10)


def test_hover_is_an_equilibrium() -> None:
    x = hover_state(np.array([1.0, 2.0, 1.5]), CF, yaw=0.7)
    dx = state_derivative(x, x[13:17], CF)
    np.testing.assert_allclose(dx, 0.0, atol=1e-12)
    # and stays put under RK4
    for _ in range(1000):
        x = rk4_step(x, x[13:17], CF, 1e-3)
    np.testing.assert_allclose(x[0:3], [1.0, 2.0, 1.5], atol=1e-9)


def test_free_fall_is_exact() -> None:
    x = hover_state(np.zeros(3), CF)
    x[13:17] = 0.0
    x[3:6] = [1.0, -0.5, 2.0]
    dt, n = 1e-3, 1500
    for _ in range(n):
        x = rk4_step(x, np.zeros(4), CF, dt)
    t = dt * n
    # RK4 integrates a quadratic exactly
    np.testing.assert_allclose(x[0:3], [1.0 * t, -0.5 * t, 2.0 * t - 0.5 * CF.gravity * t**2], atol=1e-10)
    np.testing.assert_allclose(x[3:6], [1.0, -0.5, 2.0 - CF.gravity * t], atol=1e-10)


def test_pure_yaw_torque() -> None:
    """Rotor pairs at different speeds, total thrust = weight: constant yaw acceleration, no tilt."""
    a2 = CF.weight / (4 * CF.thrust_coefficient) * 1.2
    b2 = CF.weight / (2 * CF.thrust_coefficient) - a2
    n = np.sqrt([a2, b2, a2, b2])
    x = hover_state(np.zeros(3), CF)
    x[13:17] = n
    tz = CF.drag_torque_coefficient * 2 * (a2 - b2)
    alpha = tz / CF.inertia[2]
    dt, steps = 1e-3, 200  # yaw stays below pi
    for _ in range(steps):
        x = rk4_step(x, n, CF, dt)
    t = dt * steps
    assert x[12] == pytest.approx(alpha * t, rel=1e-9)
    yaw = Rotation.from_quat(x[6:10]).as_euler("xyz")
    assert yaw[2] == pytest.approx(0.5 * alpha * t**2, rel=1e-8)
    np.testing.assert_allclose(yaw[:2], 0.0, atol=1e-12)
    np.testing.assert_allclose(x[0:6], 0.0, atol=1e-9)


def test_torque_free_rotation_conserves_momentum_and_energy() -> None:
    v = dataclasses.replace(CF, inertia=(1.0e-5, 2.0e-5, 3.0e-5))  # asymmetric: tumbling
    x = hover_state(np.zeros(3), v)
    x[13:17] = 0.0
    x[10:13] = [3.0, 0.2, -1.5]
    J = np.diag(v.inertia)

    def invariants(s):
        R = Rotation.from_quat(s[6:10]).as_matrix()
        w = s[10:13]
        return R @ J @ w, 0.5 * w @ J @ w

    L0, E0 = invariants(x)
    for _ in range(4000):
        x = rk4_step(x, np.zeros(4), v, 5e-4)
    L1, E1 = invariants(x)
    np.testing.assert_allclose(L1, L0, rtol=1e-7, atol=1e-14)
    assert E1 == pytest.approx(E0, rel=1e-7)
    assert np.linalg.norm(x[6:10]) == pytest.approx(1.0, abs=1e-12)


def test_rk4_is_fourth_order() -> None:
    v = dataclasses.replace(CF, inertia=(1.0e-5, 2.0e-5, 3.0e-5))
    x0 = hover_state(np.zeros(3), v)
    x0[10:13] = [3.0, 0.2, -1.5]
    x0[13:17] = [1500, 1800, 1600, 1700]
    cmd = np.array([2000.0, 1000, 1900, 1200])

    def run(dt, T=0.2):
        x = x0.copy()
        for _ in range(int(round(T / dt))):
            x = rk4_step(x, cmd, v, dt)
        return x

    ref = run(1e-5)
    e1 = np.abs(run(2e-3) - ref).max()
    e2 = np.abs(run(1e-3) - ref).max()
    assert 10 < e1 / e2 < 22  # 2^4 = 16 for a fourth-order method


def test_rotor_lag_and_saturation() -> None:
    x = hover_state(np.zeros(3), CF)
    x[13:17] = 0.0
    dt = 1e-4
    for _ in range(int(CF.motor_time_constant / dt)):
        x = rk4_step(x, np.full(4, 1e6), CF, dt)  # command saturates at the top speed
    # first order lag: after one time constant, 1 - 1/e of the (saturated) command
    np.testing.assert_allclose(x[13:17], CF.rotor_speed_max * (1 - np.exp(-1)), rtol=1e-6)
