"""The geometric controller against an independent vector implementation of eqs. 1-5."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from quadopt.control import Command, CommandMode, ControlSetup, attitude_control, attitude_loop
from quadopt.controllers.se3 import SE3, se3_gains
from quadopt.dynamics import FlightState, hover_state
from quadopt.errors import ParameterError
from quadopt.linear import closed_loop_poles
from quadopt.sim import SimConfig, simulate
from quadopt.trajectory import hover
from quadopt.vehicle import crazyflie2, make_plant

CF = crazyflie2()
KP, KD = se3_gains(SE3().params)
LOOP = attitude_loop()


def position_control(p, v, q, ref, model=CF, **params) -> Command:
    """se3's command for one measurement and reference row (through its Python path)."""
    c = SE3(**params)
    c.start(ControlSetup(model=model, attitude_loop=LOOP, rate_hz=100.0), np.asarray(ref, float)[None, :])
    state = FlightState(position=np.asarray(p, float), velocity=np.asarray(v, float), attitude=np.asarray(q, float),
                        body_rates=np.zeros(3), rotor_speeds=np.zeros(4))
    return c.step(0, 0.0, state)[0]


def reference_position_loop(p, v, q, ref, m=CF.mass, g=CF.gravity):
    kp, kd = KP, KD
    a_des = ref[6:9] - kd * (v - ref[3:6]) - kp * (p - ref[0:3])          # (1)
    F = m * a_des + np.array([0, 0, m * g])                                # (2)
    b3 = Rotation.from_quat(q).as_matrix()[:, 2]
    u1 = b3 @ F                                                            # (3)
    b3d = F / np.linalg.norm(F)                                            # (4)
    a_psi = np.array([np.cos(ref[12]), np.sin(ref[12]), 0.0])
    b2d = np.cross(b3d, a_psi)
    b2d /= np.linalg.norm(b2d)
    b1d = np.cross(b2d, b3d)                                               # (5)
    return u1, np.column_stack([b1d, b2d, b3d])


def test_report_gains() -> None:
    np.testing.assert_array_equal(KP, [5.0, 5.0, 11.0])
    np.testing.assert_allclose(KD, 2 * np.sqrt([5.0, 5.0, 11.0]))
    assert LOOP.k_r == (500.0,) * 3 and LOOP.k_w == (70.0,) * 3
    with pytest.raises(ParameterError, match="kp_z"):
        SE3(kp_z=-1.0)
    with pytest.raises(ParameterError, match="unknown parameter"):
        SE3(kp=5.0)


def test_position_loop_matches_equations() -> None:
    rng = np.random.default_rng(0)
    for _ in range(50):
        p, v = rng.normal(size=3), rng.normal(size=3)
        q = Rotation.from_rotvec(rng.normal(scale=0.3, size=3)).as_quat()
        ref = np.concatenate([rng.normal(size=12), [rng.uniform(-np.pi, np.pi), rng.normal()]])
        cmd = position_control(p, v, q, ref)
        u1, Rd = reference_position_loop(p, v, q, ref)
        assert cmd.thrust == pytest.approx(u1, rel=1e-12)
        np.testing.assert_allclose(Rotation.from_quat(cmd.attitude).as_matrix(), Rd, atol=1e-12)
        assert cmd.attitude[3] >= 0  # one hemisphere
        # without feed-forward the desired body rates are the yaw rate about the desired body z
        np.testing.assert_allclose(cmd.body_rates, [0, 0, ref[13] * Rd[2, 2]], atol=1e-12)


def test_hover_command_is_weight_and_level() -> None:
    ref = np.zeros(14)
    ref[0:3] = [1, 2, 1]
    ref[12] = 0.4
    cmd = position_control(np.array([1.0, 2, 1]), np.zeros(3), Rotation.from_euler("z", 0.4).as_quat(), ref)
    assert cmd.thrust == pytest.approx(CF.weight)
    np.testing.assert_allclose(cmd.attitude, Rotation.from_euler("z", 0.4).as_quat(), atol=1e-12)
    n = attitude_control(cmd.attitude, np.zeros(3), cmd, CF)
    np.testing.assert_allclose(n, CF.hover_rotor_speed, rtol=1e-12)


def test_attitude_loop_matches_independent_implementation() -> None:
    rng = np.random.default_rng(3)
    J = np.diag(CF.inertia)
    A = CF.allocation_matrix()
    for _ in range(30):
        R = Rotation.from_rotvec(rng.normal(scale=0.2, size=3))
        Rd = Rotation.from_rotvec(rng.normal(scale=0.2, size=3))
        w, wd = rng.normal(size=3), rng.normal(size=3)
        thrust = CF.weight * rng.uniform(0.8, 1.2)
        cmd = Command(thrust=thrust, attitude=Rd.as_quat(), body_rates=wd)
        n = attitude_control(R.as_quat(), w, cmd, CF)
        M = Rd.as_matrix().T @ R.as_matrix()
        S = M - M.T
        e_r = 0.5 * np.array([S[2, 1], S[0, 2], S[1, 0]])
        tau = J @ (-500 * e_r - 70 * (w - wd)) + np.cross(w, J @ w)
        n2 = np.clip(np.linalg.solve(A, np.concatenate([[thrust], tau])), 0, CF.rotor_speed_max**2)
        np.testing.assert_allclose(n, np.sqrt(n2), rtol=1e-9)


def test_mixer_saturates() -> None:
    cmd = Command(thrust=10.0, attitude=np.array([0, 0, 0, 1.0]), body_rates=np.zeros(3))
    np.testing.assert_allclose(attitude_control(np.array([0, 0, 0, 1.0]), np.zeros(3), cmd, CF),
                               CF.rotor_speed_max)
    cmd = Command(thrust=-1.0, attitude=np.array([0, 0, 0, 1.0]), body_rates=np.zeros(3))
    np.testing.assert_allclose(attitude_control(np.array([0, 0, 0, 1.0]), np.zeros(3), cmd, CF), 0.0)


def test_rates_mode_ignores_the_attitude_error() -> None:
    """In rates mode the onboard loop tracks the body rates only: a tilted vehicle at the commanded
    rates gets no corrective moment, while in attitude mode it does."""
    R = Rotation.from_euler("x", 0.3)
    rates = np.array([0.2, -0.1, 0.3])
    level = np.array([0.0, 0.0, 0.0, 1.0])
    att = attitude_control(R.as_quat(), rates, Command(CF.weight, level, rates, CommandMode.ATTITUDE), CF)
    rat = attitude_control(R.as_quat(), rates, Command(CF.weight, level, rates, CommandMode.BODY_RATES), CF)
    J = np.diag(CF.inertia)
    tau = np.cross(rates, J @ rates)  # no error: only the gyroscopic term
    n2 = np.linalg.solve(CF.allocation_matrix(), np.concatenate([[CF.weight], tau]))
    np.testing.assert_allclose(rat, np.sqrt(n2), rtol=1e-9)
    assert np.abs(att - rat).max() > 10.0  # rad/s: attitude mode corrects the 0.3 rad roll


def test_linearised_loops_are_stable() -> None:
    for k in range(3):
        assert np.all(closed_loop_poles(KP[k], KD[k]).real < 0)
        assert np.all(closed_loop_poles(KP[k], KD[k], LOOP.k_r[k], LOOP.k_w[k]).real < 0)
    # the ideal loop is critically damped: a double pole at -sqrt(Kp)
    np.testing.assert_allclose(closed_loop_poles(5.0, 2 * np.sqrt(5.0)), -np.sqrt(5.0), atol=1e-6)


@pytest.mark.parametrize("tau", [0.015, 0.03, 0.05, 0.07])
def test_attitude_loop_recovers_over_published_motor_lags(tau: float) -> None:
    """From a 0.5 rad roll and a 3 rad/s yaw rate, the 500 Hz loop levels the vehicle for every published lag."""
    x0 = hover_state(np.array([0.0, 0.0, 1.0]), CF)
    x0[6:10] = Rotation.from_euler("x", 0.5).as_quat()
    x0[12] = 3.0
    f = simulate(hover([0, 0, 1], 4.0), plant=make_plant(motor_time_constant=tau), x0=x0,
                 config=SimConfig(settle_time_s=0.0))
    assert f.success
    tilt = np.degrees(np.arccos(Rotation.from_quat(f.attitude).as_matrix()[:, 2, 2]))
    late = f.t > 2.0
    assert tilt[late].max() < 0.5
    assert np.abs(Rotation.from_quat(f.attitude[-1]).as_euler("xyz")[2]) < 0.01  # back to yaw 0
    assert np.abs(f.body_rates[late]).max() < 0.05
