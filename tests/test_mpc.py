"""The ``mpc`` controller against independent truth: its discrete model against scipy's
discretisation of the equations written here, its unconstrained feedback against the LQR gain of
scipy's Riccati solver, its commands against the thrust and tilt limits, its failures as statuses."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize
import scipy.signal

from quadopt import plugin
from quadopt.cli import main
from quadopt.control import ControlSetup, attitude_loop
from quadopt.controllers import mpc as mpc_module
from quadopt.controllers.mpc import MPC, QPSolution, thrust_polytope
from quadopt.errors import ParameterError
from quadopt.flatness import FeasibilityLimits
from quadopt.pipeline import FlyConfig, FlyStatus, fly
from quadopt.sim import FlightStatus, SimConfig, simulate
from quadopt.trajectory import hover, step
from quadopt.vehicle import crazyflie2

CF = crazyflie2()
LIMITS = FeasibilityLimits()
T_MAX = LIMITS.thrust_fraction * CF.max_thrust  # 0.46 N
SETUP = ControlSetup(model=CF, attitude_loop=attitude_loop(), rate_hz=100.0)


def _started(ref_position=(0.0, 0.0, 1.0), n_rows: int = 400, **params) -> MPC:
    c = MPC(**params)
    ref = np.zeros((n_rows, 14))
    ref[:, 0:3] = ref_position
    c.start(SETUP, ref)
    return c


def test_registered_with_its_parameters():
    assert "mpc" in plugin.names(plugin.CONTROLLERS)
    spec = plugin.load(plugin.CONTROLLERS, "mpc").spec
    d = spec.defaults()
    assert d["horizon_s"] >= 1.0 and d["nodes"] >= 10 and d["solver"] == "daqp"
    assert d["thrust_fraction"] is None and d["max_tilt_deg"] is None  # from setup.limits
    with pytest.raises(ParameterError, match="unknown parameter"):
        MPC(gain=1.0)
    with pytest.raises(ParameterError, match="solver must be one of"):
        MPC(solver="gurobi")
    with pytest.raises(ParameterError, match="nodes"):
        MPC(nodes=0)


def _continuous_model(kind: str) -> tuple[np.ndarray, np.ndarray]:
    """The module docstring's equations, written out again: p' = v, v' = a; x, y:
    a'' + K_w a' + K_R a = K_R u; z: tau a' + a = u."""
    k_r, k_w, tau = 500.0, 70.0, CF.motor_time_constant
    if kind == "double-integrator":
        a = np.block([[np.zeros((3, 3)), np.eye(3)], [np.zeros((3, 6))]])
        return a, np.vstack([np.zeros((3, 3)), np.eye(3)])
    a = np.zeros((11, 11))
    b = np.zeros((11, 3))
    for i in range(3):
        a[i, 3 + i] = 1.0
        a[3 + i, 6 + i] = 1.0
    for i in range(2):
        a[6 + i, 9 + i] = 1.0
        a[9 + i, 6 + i], a[9 + i, 9 + i], b[9 + i, i] = -k_r, -k_w, k_r
    a[8, 8], b[8, 2] = -1.0 / tau, 1.0 / tau
    return a, b


@pytest.mark.parametrize("kind", ["attitude-loop", "double-integrator"])
def test_prediction_model_is_scipys_zero_order_hold(kind):
    c = _started(model=kind)
    m = c.prediction_model
    ac, bc = _continuous_model(kind)
    ad, bd, *_ = scipy.signal.cont2discrete((ac, bc, np.eye(len(ac)), 0), m.dt, method="zoh")
    assert m.dt == pytest.approx(c.params.horizon_s / c.params.nodes)
    np.testing.assert_allclose(m.a, ad, rtol=0, atol=1e-12)
    np.testing.assert_allclose(m.b, bd, rtol=0, atol=1e-12)
    # the attitude-loop poles of the report's gains
    if kind == "attitude-loop":
        assert sorted(np.linalg.eigvals(ac[[6, 9]][:, [6, 9]]).real) == pytest.approx([-61.93, -8.07], abs=0.01)


def _identified_gain(c: MPC, x_ref: np.ndarray, eps: float = 1e-3) -> tuple[np.ndarray, np.ndarray]:
    """The MPC's first command as an affine map of the state, identified by perturbing each state
    (the map is linear while no constraint is active): u0(x) = u_ff - K (x - x_ref)."""
    n = x_ref.size
    base = c.solve_qp(0, x_ref)
    assert base.success and base.active == 0
    k = np.zeros((3, n))
    for j in range(n):
        x = x_ref.copy()
        x[j] += eps
        s = c.solve_qp(0, x)
        assert s.success and s.active == 0
        k[:, j] = -(s.commands[0] - base.commands[0]) / eps
    return k, base.commands[0]


def _weights(c: MPC, n: int) -> tuple[np.ndarray, np.ndarray]:
    """The weights of the parameters, written out again: Q = diag(q_p, q_v, q_a, q_j), R = r I."""
    p = c.params
    w = [p.q_position] * 3 + [p.q_velocity] * 3 + ([p.q_acceleration] * 3 + [p.q_jerk] * 2 if n == 11 else [])
    return np.diag(w), p.r_command * np.eye(3)


@pytest.mark.parametrize("params", [{}, {"model": "double-integrator"},
                                    {"q_position": 50.0, "q_velocity": 5.0, "q_acceleration": 0.1, "r_command": 0.3,
                                     "nodes": 10}],
                         ids=["default", "double-integrator", "other-weights-10-nodes"])
def test_unconstrained_feedback_is_the_lqr_gain(params):
    """With the terminal weight the Riccati solution, the finite-horizon MPC's feedback equals the
    infinite-horizon LQR gain K = (R + B'PB)^-1 B'PA from scipy.linalg.solve_discrete_are."""
    c = _started(**params)
    m = c.prediction_model
    q, r = _weights(c, m.n_states)
    p = scipy.linalg.solve_discrete_are(m.a, m.b, q, r)
    k_lqr = np.linalg.solve(r + m.b.T @ p @ m.b, m.b.T @ p @ m.a)
    x_ref = np.zeros(m.n_states)
    x_ref[2] = 1.0
    k_mpc, u_ff = _identified_gain(c, x_ref)
    np.testing.assert_allclose(u_ff, 0.0, atol=1e-9)  # at the reference: no command beyond gravity
    scale = np.abs(k_lqr).max()
    assert np.abs(k_mpc - k_lqr).max() <= 1e-6 * scale
    np.testing.assert_allclose(c.terminal_weight, p, rtol=1e-8, atol=1e-8 * np.abs(p).max())


def test_long_horizon_with_stage_terminal_weight_approaches_the_lqr_gain():
    """Without the Riccati terminal weight the MPC is the LQR only in the limit of a long horizon."""
    m_short = _started(terminal_cost="stage", horizon_s=0.5, nodes=10)
    m_long = _started(terminal_cost="stage", horizon_s=4.0, nodes=80)
    errs = []
    for c in (m_short, m_long):
        m = c.prediction_model
        q, r = _weights(c, m.n_states)
        p = scipy.linalg.solve_discrete_are(m.a, m.b, q, r)
        k_lqr = np.linalg.solve(r + m.b.T @ p @ m.b, m.b.T @ p @ m.a)
        x_ref = np.zeros(m.n_states)
        x_ref[2] = 1.0
        k_mpc, _ = _identified_gain(c, x_ref)
        errs.append(np.abs(k_mpc - k_lqr).max() / np.abs(k_lqr).max())
    assert errs[1] < 1e-6 < errs[0]


@pytest.mark.parametrize("facets,rings", [(8, 2), (4, 1), (12, 3)])
def test_thrust_polytope_lies_inside_the_limits(facets, rings):
    """Every vertex of {f: G f <= h} (found by linear programs in random directions) has
    |f| <= f_max and a tilt <= 45 deg; the polytope reaches the limits (its generating points)."""
    f_max, tilt = T_MAX / CF.mass, LIMITS.max_tilt_rad
    g, h = thrust_polytope(f_max, tilt, facets, rings)
    rng = np.random.default_rng(0)
    for d in rng.normal(size=(200, 3)):
        res = scipy.optimize.linprog(-d, A_ub=g, b_ub=h, bounds=[(None, None)] * 3, method="highs")
        assert res.status == 0
        f = res.x
        assert np.linalg.norm(f) <= f_max * (1 + 1e-9)
        assert math.hypot(f[0], f[1]) <= math.tan(tilt) * f[2] + 1e-9
    # hover and the pole (full thrust straight up) are inside; a point just beyond the limit is not
    assert np.all(g @ np.array([0, 0, CF.gravity]) <= h)
    assert np.all(g @ np.array([0, 0, f_max]) <= h + 1e-9)
    assert np.any(g @ np.array([0, 0, f_max * 1.001]) > h)


def _tilt_deg(q: np.ndarray) -> np.ndarray:
    """Angle between body z and world z of quaternions (x, y, z, w), deg."""
    b3z = 1.0 - 2.0 * (q[:, 0] ** 2 + q[:, 1] ** 2)
    return np.degrees(np.arccos(np.clip(b3z, -1.0, 1.0)))


@pytest.mark.parametrize("end", [(3.0, 0.0, 1.0), (2.0, -2.0, 3.0), (0.0, 0.0, 3.0)], ids=["x", "xyz", "z"])
def test_commands_never_exceed_the_thrust_and_tilt_limits(end):
    """A step far beyond what the vehicle can do at once: the constraints become active and the
    commanded thrust and tilt stay within 0.8 of the maximum and 45 deg (se3 exceeds both)."""
    traj = step([0.0, 0.0, 1.0], list(end), 4.0, t_step=0.2)
    f = simulate(traj, controller=MPC(), config=SimConfig(settle_time_s=0.0))
    assert f.success, f.message
    assert f.controller_series("qp_active_constraints").max() > 0  # the limits were reached
    assert f.thrust_cmd.max() <= T_MAX * (1 + 1e-12)
    assert _tilt_deg(f.attitude_cmd).max() <= 45.0 + 1e-9
    assert np.linalg.norm(f.position[-1] - end) < 0.05  # and it gets there
    g = simulate(traj, config=SimConfig(settle_time_s=0.0))  # se3: no limits
    assert g.thrust_cmd.max() > T_MAX or _tilt_deg(g.attitude_cmd).max() > 45.0


def test_hover_is_exact_and_a_maze_flight_succeeds_with_its_solve_times():
    f = simulate(hover([0.5, -0.2, 1.0], 2.0), controller=MPC())
    assert f.success and np.abs(f.position_error).max() < 1e-9
    r = fly(FlyConfig(world="maze1", controller="mpc", accel=3.0))
    s = r.summary()
    assert r.status is FlyStatus.SUCCESS and s["controller"] == "mpc"
    assert s["max_position_error_m"] < 0.05
    assert math.isfinite(s["controller_solve_time_median_s"]) and math.isfinite(s["controller_solve_time_p99_s"])
    assert 0 < s["controller_solve_time_median_s"] <= s["controller_solve_time_p99_s"]
    assert s["controller_params"]["solver"] == "daqp"


def test_the_disturbance_estimate_removes_the_mass_offset():
    """A vehicle 13 % heavier than the model: without the estimate the MPC hovers low (as se3 does),
    with it the offset goes and the estimate is the missing acceleration: the model's thrust per
    unit mass must be 1.13 g, so the disturbance is -0.13 g."""
    from quadopt.vehicle import make_plant

    plant = make_plant(mass_scale=1.13)
    with_d = simulate(hover([0, 0, 1], 6.0), plant=plant, controller=MPC(), config=SimConfig(settle_time_s=0.0))
    without = simulate(hover([0, 0, 1], 6.0), plant=plant, controller=MPC(disturbance_time_constant_s=0.0),
                       config=SimConfig(settle_time_s=0.0))
    late = with_d.t > 4.0
    assert 1.0 - without.position[late, 2].mean() > 0.05
    assert abs(1.0 - with_d.position[late, 2].mean()) < 1e-3
    dz = with_d.controller_series("disturbance_z_m_s2")[late]
    assert dz.mean() == pytest.approx(-0.13 * CF.gravity, rel=0.01)


@pytest.mark.parametrize("solver", mpc_module.SOLVERS)
def test_every_listed_solver_gives_the_same_commands(solver, capfd):
    """Each verified QP plugin solves the same constrained QP to the same commands, silently."""
    ref = _started(solver="daqp")
    c = _started(solver=solver)
    x = np.zeros(c.prediction_model.n_states)
    x[0] = -2.0  # 2 m behind: the tilt constraint is active
    x[2] = 1.0
    a, b = ref.solve_qp(0, x), c.solve_qp(0, x)
    assert a.success and b.success and a.active > 0
    np.testing.assert_allclose(b.commands[0], a.commands[0], atol=1e-4)
    out, err = capfd.readouterr()
    assert out == "" and err == ""


def _failing_solve(calls: list[int], fail_from: int):
    real = mpc_module._CondensedQP.solve

    def solve(self, grad, x0, lam0):
        calls.append(1)
        if len(calls) >= fail_from:
            n = self.n
            return QPSolution(False, "forced failure", np.full((n, 3), np.nan), -1, 0, 0.0), np.zeros(self.uba.size)
        return real(self, grad, x0, lam0)

    return solve


def test_one_failed_solve_is_bridged_and_more_end_the_flight(monkeypatch):
    calls: list[int] = []
    monkeypatch.setattr(mpc_module._CondensedQP, "solve", _failing_solve(calls, fail_from=51))
    f = simulate(hover([0, 0, 1], 2.0), controller=MPC(max_failed_solves=1))
    assert f.status is FlightStatus.CONTROLLER_FAILED
    assert "forced failure" in f.message and "mpc" in f.message
    fails = f.controller_series("qp_failures")
    assert fails[50] == 1 and f.t.size == 52  # tick 50 bridged by the previous plan, tick 51 fails
    assert np.isfinite(f.thrust_cmd[:51]).all()


def test_a_solver_at_its_iteration_limit_ends_the_flight_with_a_status():
    """A real failure, not a mock: daqp may take two iterations, enough while no constraint is
    active (hover); the step's active constraints need more, and daqp's own status ends the flight
    as soon as the step enters the horizon (1 s ahead)."""
    traj = step([0.0, 0.0, 1.0], [3.0, 0.0, 1.0], 3.0, t_step=1.5)
    f = simulate(traj, controller=MPC(max_iter=2, max_failed_solves=0))
    assert f.status is FlightStatus.CONTROLLER_FAILED
    assert "QP failed" in f.message and "-4 (iteration limit)" in f.message
    assert 0.4 <= f.t[-1] <= 0.55


def test_cli_reports_a_failed_controller_with_exit_4_and_json_only(monkeypatch, capfd):
    calls: list[int] = []
    monkeypatch.setattr(mpc_module._CondensedQP, "solve", _failing_solve(calls, fail_from=100))
    code = main(["fly", "--world", "maze1", "--controller", "mpc", "--controller-param", "max_failed_solves=0",
                 "--json"])
    out, err = capfd.readouterr()
    assert code == 4
    d = json.loads(out)  # stdout holds the JSON object only
    assert d["status"] == "controller_failed" and "forced failure" in d["message"]
    assert "Traceback" not in err and "controller_failed" in err


def test_cli_flies_mpc_with_json_only_on_stdout(capfd):
    code = main(["fly", "--world", "maze1", "--controller", "mpc", "--controller-param", "nodes=10", "--json"])
    out, err = capfd.readouterr()
    assert code == 0
    d = json.loads(out)
    assert d["controller"] == "mpc" and d["controller_params"]["nodes"] == 10
    assert d["controller_solve_time_median_s"] > 0 and d["controller_solve_time_p99_s"] > 0


def test_latency_compensation_predicts_the_delayed_state():
    """Told the plant's motion-capture latency, the estimate is carried over it with the commands
    sent since: on a maze flown with 30 ms of latency the error shrinks several times."""
    cfg = dict(world="maze1", controller="mpc", accel=3.0, plant={"mocap_latency_s": 0.03})
    a = fly(FlyConfig(**cfg)).summary()
    b = fly(FlyConfig(**cfg, controller_params={"latency_s": 0.03})).summary()
    assert a["status"] == b["status"] == "success"
    assert b["max_position_error_m"] < 0.3 * a["max_position_error_m"]
