"""``mpc``: a linear model-predictive position controller, its QP built once with CasADi.

Model (linearised about hover, per world axis; what the position loop sees of the vehicle)::

    p' = v,   v' = a + d                                        (double integrator)
    a'' + K_w a' + K_R a = K_R a_cmd      (x and y: the onboard attitude loop, eqs. 8-9)
    tau_m a_z' + a_z = a_cmd,z            (z: the rotor lag, the model's motor time constant)

``a`` is the acceleration the thrust vector gives, ``a_cmd`` the commanded one (without
gravity), ``d`` a constant acceleration disturbance. Near hover the horizontal acceleration is
``g`` times the tilt, and the tilt follows the commanded tilt through the attitude loop's error
equation ``e'' + K_w e' + K_R e = 0`` (poles -8.1 and -61.9 rad/s for the report's gains, from
``setup.attitude_loop``); the collective thrust follows its command through the rotors'
first-order lag. With ``model = "double-integrator"`` the lags are left out (``a = a_cmd``).
State, 11 entries (6 for the double integrator): position (3), velocity (3), acceleration (3),
horizontal jerk (2).

Optimal control problem (``nodes`` intervals of ``horizon_s / nodes``, zero-order hold,
discretised exactly with the matrix exponential)::

    min  sum_{i=1}^{N-1} |x_i - r_i|_Q^2 + |x_N - r_N|_P^2 + sum_{i=0}^{N-1} |u_i - u_ref,i|_R^2
    s.t. x_{i+1} = A x_i + B u_i + B_d d,   x_0 = the estimate,   u_i + g e3 in C  (every node)

``Q = diag(q_position, q_velocity, q_acceleration, q_jerk)`` per axis, ``R = r_command I``,
``P`` the solution of the discrete algebraic Riccati equation for the same ``A, B, Q, R``
(``terminal_cost = "lqr"``: with the constraints inactive the MPC's feedback *is* the
infinite-horizon LQR gain, whatever the horizon) or ``Q`` (``"stage"``). The targets ``r_i``
(position, velocity, acceleration ``- d``, jerk) and ``u_ref,i = a + (K_w j + s) / K_R - d``
(x, y), ``a_z + tau_m j_z - d_z`` (z), the command that makes the model follow the reference
exactly (snap ``s`` by differences of the reference's jerk), are read from the reference rows
over the horizon (linear interpolation between rows; the reference holds its last row).

``C`` is the set of flyable specific thrusts: ``|f| <= thrust_fraction T_max / m`` and the
angle between ``f`` and ``e3`` at most ``max_tilt`` (defaults from ``setup.limits``,
:class:`~quadopt.flatness.FeasibilityLimits`: 0.8 of ``4 k_f w_max^2`` and 45 degrees). It is
replaced by an inscribed polytope (:func:`thrust_polytope`: the convex hull of the apex and of
points on the limiting sphere, ``facets`` longitudes and ``rings`` latitudes), so the plan never
exceeds the limits (the defaults, 8 and 2, give up at most 2.3 degrees of tilt and 4 % of
thrust); an exact projection of the command guards against solver round-off. The polytope is
linear in ``u`` and the same at every node, so the QP is condensed onto the commands (``3 N``
variables): its Hessian, constraint matrix and bounds are constant and only the gradient changes
(matrix-vector products). The CasADi ``conic`` (``solver``: daqp, a dual active-set method, by
default) is built once per :class:`~quadopt.control.ControlSetup` and solved at every tick,
warm-started from the previous plan shifted by one tick (and its multipliers, for the plugins
that use them).

Estimate, at every tick: position and velocity from motion capture; the lag states (the
acceleration the thrust gives and its rate) from the model driven by the commands sent
(``estimator = "internal"``: no measurement noise or delay enters the fast states), or from
the measured attitude and body rates (``"measured"``: ``a = (T / m) b3 - g e3`` and
``a' = (T / m) R (w x e3)`` with ``T`` from a copy of the rotor lag). The disturbance ``d``
follows the velocity's departure from the model's one-tick prediction with time constant
``disturbance_time_constant_s`` (offset-free tracking: a vehicle heavier than the model does
not hover low); with ``latency_s`` > 0 the estimate is carried forward over the
motion-capture latency with the commands sent since.

The first command becomes thrust and attitude exactly as ``se3`` does: ``F = m (a_cmd + g
e3)``, ``u1 = b3 . F``, attitude from :func:`~quadopt.control.attitude_from_force` with the
reference's yaw, body-rate command the yaw rate about the desired z.

A failed solve (the plugin's status not a success, or a command that is not finite) is
bridged by the previous plan, held from where it was made, for at most
``max_failed_solves`` consecutive ticks (counted in the log, ``qp_failures``); one more
failure raises :class:`~quadopt.errors.ControllerError` with the solver's status, which ends
the flight with status ``controller_failed``.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import casadi as ca
import numpy as np
import scipy.linalg
import scipy.sparse
from scipy.spatial import ConvexHull

from quadopt.control import Command, CommandMode, ControlSetup, attitude_from_force
from quadopt.dynamics import FlightState
from quadopt.errors import ControllerError, ParameterError
from quadopt.plugin import ParamSpec, PluginSpec
from quadopt.vehicle import VehicleParams

logger = logging.getLogger(__name__)

__all__ = ["MPC", "LinearModel", "hover_model", "zero_order_hold", "thrust_polytope", "QPSolution",
           "SOLVERS", "MODELS", "ESTIMATORS"]

#: The QP plugins verified here: each builds, stays silent and solves the controller's QP, also with
#: active constraints (qrqp, the active-set method written in CasADi, is left out: on this dense QP
#: with active constraints it reached its iteration limit in 0.4 s). Only daqp meets the 5 ms
#: budget with the constraints active (osqp and proxqp: 10-50 ms).
SOLVERS = ("daqp", "osqp", "proxqp")
#: The prediction models (see the module docstring).
MODELS = ("attitude-loop", "double-integrator")
#: Where the lag states come from (see the module docstring).
ESTIMATORS = ("internal", "measured")

#: Silencing and accuracy options per plugin (``print_time`` and ``error_on_fail`` for all).
_SOLVER_OPTIONS: dict[str, dict[str, Any]] = {
    "daqp": {},
    # polish off: osqp 0.6 prints "Polishing not needed" even when not verbose
    "osqp": {"osqp": {"verbose": False, "eps_abs": 1e-5, "eps_rel": 1e-5, "polish": False},
             "warm_start_primal": True, "warm_start_dual": True},
    "proxqp": {"proxqp": {"eps_abs": 1e-9}, "warm_start_primal": True, "warm_start_dual": True},
}
#: DAQP's exit flags (daqp's constants), for the messages.
_DAQP_STATUS = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling", -3: "unbounded",
                -4: "iteration limit", -5: "nonconvex", -6: "overdetermined initial active set", -7: "time limit"}
#: Where each plugin takes its iteration limit, and the limit used when ``max_iter`` is not set.
_ITER_OPTION = {"daqp": ("daqp", "iter_limit", 1000), "osqp": ("osqp", "max_iter", 20000),
                "proxqp": ("proxqp", "max_iter", 10000)}

_MPC_PARAMS = (
    ParamSpec("horizon_s", 1.0, low=0.05, high=10.0, description="prediction horizon, s"),
    ParamSpec("nodes", 20, low=1, high=200, description="intervals over the horizon (each horizon_s / nodes)"),
    ParamSpec("model", "attitude-loop", choices=MODELS,
              description="prediction model: the attitude loop and rotor lag, or a plain double integrator"),
    ParamSpec("estimator", "internal", choices=ESTIMATORS,
              description="lag states from the model driven by the commands sent (internal), or from the measured "
                          "attitude and body rates (measured)"),
    ParamSpec("q_position", 2000.0, low=0.0, high=1e8, description="weight of the position error, 1/m^2"),
    ParamSpec("q_velocity", 400.0, low=0.0, high=1e8, description="weight of the velocity error, s^2/m^2"),
    ParamSpec("q_acceleration", 0.0, low=0.0, high=1e8,
              description="weight of the achieved-acceleration error, s^4/m^2 (attitude-loop model)"),
    ParamSpec("q_jerk", 0.0, low=0.0, high=1e8,
              description="weight of the horizontal-jerk error, s^6/m^2 (attitude-loop model)"),
    ParamSpec("r_command", 1.0, low=1e-9, high=1e8,
              description="weight of the commanded acceleration's departure from the reference's, s^4/m^2"),
    ParamSpec("terminal_cost", "lqr", choices=("lqr", "stage"),
              description="terminal weight: the Riccati solution (unconstrained MPC = LQR) or the stage weight"),
    ParamSpec("disturbance_time_constant_s", 0.5, low=0.0, high=1e3,
              description="time constant of the constant-acceleration disturbance estimate, s (0: none)"),
    ParamSpec("latency_s", 0.0, low=0.0, high=0.5,
              description="motion-capture latency the estimate is carried over with the commands sent, s"),
    ParamSpec("solver", "daqp", choices=SOLVERS, description="CasADi conic plugin solving the QP"),
    ParamSpec("max_iter", None, low=1, high=1e6,
              description="iteration limit of the QP solver (None: daqp 1000, osqp 20000, proxqp 10000)"),
    ParamSpec("thrust_fraction", None, low=0.01, high=1.0,
              description="largest collective thrust, fraction of 4 k_f w_max^2 (None: setup.limits, 0.8)"),
    ParamSpec("max_tilt_deg", None, low=1.0, high=89.0,
              description="largest angle of the thrust from vertical, deg (None: setup.limits, 45)"),
    ParamSpec("facets", 8, low=3, high=64, description="longitudes of the inscribed thrust polytope"),
    ParamSpec("rings", 2, low=1, high=16, description="latitudes of the inscribed thrust polytope's cap"),
    ParamSpec("max_failed_solves", 1, low=0, high=1000,
              description="consecutive failed solves bridged by the previous plan before the flight fails"),
)


@dataclass(frozen=True, slots=True)
class LinearModel:
    """A linear time-invariant model ``x' = a x + b u`` (``dt = 0``) or ``x+ = a x + b u`` (``dt > 0``).

    Attributes:
        a: state matrix, shape (n, n).
        b: input matrix, shape (n, 3); the input is the commanded acceleration, m/s^2.
        state_names: name and unit of each state, (n,).
        dt: sampling period, s (0: continuous time).
    """

    a: np.ndarray
    b: np.ndarray
    state_names: tuple[str, ...]
    dt: float = 0.0

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.a.shape[0]


def hover_model(vehicle: VehicleParams, k_r: float, k_w: float, kind: str = "attitude-loop") -> LinearModel:
    """The continuous-time model of the module docstring, linearised about hover.

    Args:
        vehicle: the controller's model (its ``motor_time_constant`` is the vertical lag).
        k_r: attitude gain K_R of the onboard loop (roll and pitch), 1/s^2.
        k_w: rate gain K_w (roll and pitch), 1/s.
        kind: ``"attitude-loop"`` (11 states) or ``"double-integrator"`` (6 states).
    """
    if kind == "double-integrator":
        a = np.zeros((6, 6))
        a[0:3, 3:6] = np.eye(3)
        b = np.zeros((6, 3))
        b[3:6] = np.eye(3)
        names: tuple[str, ...] = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s")
        return LinearModel(a=a, b=b, state_names=names)
    if kind != "attitude-loop":
        raise ParameterError(f"mpc: model must be one of {list(MODELS)}, got {kind!r}")
    tau = vehicle.motor_time_constant
    a = np.zeros((11, 11))
    b = np.zeros((11, 3))
    a[0:3, 3:6] = np.eye(3)  # p' = v
    a[3:6, 6:9] = np.eye(3)  # v' = a
    for i in range(2):  # a_xy' = j_xy, j_xy' = K_R (u - a) - K_w j
        a[6 + i, 9 + i] = 1.0
        a[9 + i, 6 + i] = -k_r
        a[9 + i, 9 + i] = -k_w
        b[9 + i, i] = k_r
    a[8, 8] = -1.0 / tau  # tau a_z' + a_z = u_z
    b[8, 2] = 1.0 / tau
    names = ("x_m", "y_m", "z_m", "vx_m_s", "vy_m_s", "vz_m_s", "ax_m_s2", "ay_m_s2", "az_m_s2",
             "jx_m_s3", "jy_m_s3")
    return LinearModel(a=a, b=b, state_names=names)


def zero_order_hold(model: LinearModel, dt: float) -> LinearModel:
    """The exact discretisation of the continuous ``model`` with the input held over ``dt`` (s)."""
    n, m = model.b.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n] = model.a
    big[:n, n:] = model.b
    e = scipy.linalg.expm(big * dt)
    return LinearModel(a=e[:n, :n], b=e[:n, n:], state_names=model.state_names, dt=dt)


def thrust_polytope(f_max: float, max_tilt_rad: float, facets: int = 8, rings: int = 2) -> tuple[np.ndarray,
                                                                                                  np.ndarray]:
    """An inner polyhedral approximation ``{f: G f <= h}`` of the flyable specific thrusts
    ``{f: |f| <= f_max, angle(f, e3) <= max_tilt_rad}``.

    The convex hull of the origin and of points on the sphere of radius ``f_max`` at ``rings``
    latitudes up to the tilt limit and ``facets`` longitudes (plus the pole): every point of it
    lies in the exact set, which is convex.

    Args:
        f_max: largest specific thrust, m/s^2.
        max_tilt_rad: largest tilt, rad, in (0, pi/2).
        facets: longitudes, >= 3.
        rings: latitudes, >= 1.
    Returns:
        ``G`` (n_facets, 3) with unit rows and ``h`` (n_facets,), m/s^2.
    """
    if not (0 < max_tilt_rad < math.pi / 2) or not f_max > 0 or facets < 3 or rings < 1:
        raise ParameterError(f"mpc: thrust polytope needs f_max > 0, a tilt in (0, pi/2), facets >= 3 and "
                             f"rings >= 1, got {f_max!r}, {max_tilt_rad!r}, {facets!r}, {rings!r}")
    pts = [np.zeros(3), np.array([0.0, 0.0, f_max])]
    for k in range(1, rings + 1):
        phi = max_tilt_rad * k / rings
        lam = 2 * math.pi * np.arange(facets) / facets + (math.pi / facets) * (k % 2)
        pts.extend(f_max * np.column_stack([math.sin(phi) * np.cos(lam), math.sin(phi) * np.sin(lam),
                                            np.full(facets, math.cos(phi))]))
    hull = ConvexHull(np.array(pts))
    eq = hull.equations  # n . x + c <= 0 inside, |n| = 1
    eq = eq[np.lexsort(np.round(eq, 9).T[::-1])]
    keep = np.ones(len(eq), dtype=bool)
    keep[1:] = np.any(np.abs(np.diff(eq, axis=0)) > 1e-9, axis=1)  # coplanar triangles: one plane
    eq = eq[keep]
    return np.ascontiguousarray(eq[:, :3]), np.ascontiguousarray(-eq[:, 3])


def _project_exact(f: np.ndarray, f_max: float, tan_tilt: float) -> np.ndarray:
    """``f`` (3,) moved into the exact flyable set (tilt, then norm); a guard against round-off."""
    h = math.hypot(f[0], f[1])
    if f[2] <= 0.0:
        return np.zeros(3)
    if h > tan_tilt * f[2]:
        f = np.array([f[0] * tan_tilt * f[2] / h, f[1] * tan_tilt * f[2] / h, f[2]])
    n = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2])
    if n > f_max:
        f = f * (f_max / n)
    return f


@dataclass(frozen=True, slots=True)
class QPSolution:
    """One solve of the controller's QP.

    Attributes:
        success: the plugin reports a solution and every command is finite.
        status: the plugin's return status, as it gives it (string or integer), as text.
        commands: commanded accelerations per interval, m/s^2, shape (N, 3).
        iterations: the plugin's iteration count (-1 when it reports none).
        active: constraints with a nonzero multiplier.
        solve_time_s: wall time of the plugin's call, s.
    """

    success: bool
    status: str
    commands: np.ndarray
    iterations: int
    active: int
    solve_time_s: float


class _CondensedQP:
    """The condensed QP of one setup: constant Hessian and constraints, gradient affine in the
    state estimate and the targets; the CasADi conic built once."""

    def __init__(self, disc: LinearModel, b_d: np.ndarray, q: np.ndarray, r: np.ndarray, p: np.ndarray, n: int,
                 g_f: np.ndarray, h_f: np.ndarray, gravity: float, solver: str, max_iter: int | None):
        nx, nu = disc.b.shape
        a, b = disc.a, disc.b
        # X = Phi x0 + Gamma U over x_1..x_N
        phi = np.zeros((n * nx, nx))
        gam = np.zeros((n * nx, n * nu))
        ak = np.eye(nx)
        powers = [ak]
        for _ in range(n):
            ak = a @ ak
            powers.append(ak)
        for i in range(n):
            phi[i * nx:(i + 1) * nx] = powers[i + 1]
            for j in range(i + 1):
                gam[i * nx:(i + 1) * nx, j * nu:(j + 1) * nu] = powers[i - j] @ b
        qbar = scipy.linalg.block_diag(*([q] * (n - 1) + [p]))
        rbar = scipy.linalg.block_diag(*([r] * n))
        gq = gam.T @ qbar
        self.hessian = 2.0 * (gq @ gam + rbar)
        self.hessian = 0.5 * (self.hessian + self.hessian.T)
        self.f_x = 2.0 * gq @ phi  # gradient = f_x x0 - f_r Xr - f_u Ur
        self.f_r = 2.0 * gq
        self.f_u = 2.0 * rbar
        # the response of x_1..x_N to a constant acceleration disturbance d (b_d: its input matrix)
        gam_d = np.zeros((n * nx, nu))
        acc = np.zeros((nx, nu))
        for i in range(n):
            acc = a @ acc + b_d
            gam_d[i * nx:(i + 1) * nx] = acc
        self.f_d = self.f_r @ gam_d  # gradient += f_d d
        self.n, self.nx, self.nu = n, nx, nu
        self.a_con = np.kron(np.eye(n), g_f)
        self.uba = np.tile(h_f - g_f @ np.array([0.0, 0.0, gravity]), n)
        opts: dict[str, Any] = {"print_time": False, "error_on_fail": False}
        for key, value in _SOLVER_OPTIONS[solver].items():
            opts[key] = dict(value) if isinstance(value, dict) else value
        group, key, default = _ITER_OPTION[solver]
        opts.setdefault(group, {})[key] = int(default if max_iter is None else max_iter)
        self.solver = solver
        h_dm = ca.DM(self.hessian)
        a_dm = ca.DM(scipy.sparse.csc_matrix(self.a_con))
        self._conic = ca.conic("mpc_qp", solver, {"h": h_dm.sparsity(), "a": a_dm.sparsity()}, opts)
        self._args = {"h": h_dm, "a": a_dm, "lba": ca.DM(np.full(self.uba.size, -np.inf)),
                      "uba": ca.DM(self.uba)}

    def solve(self, grad: np.ndarray, x0: np.ndarray, lam0: np.ndarray) -> tuple[QPSolution, np.ndarray]:
        """Solve with gradient ``grad``, primal start ``x0`` and dual start ``lam0``; returns the
        solution and the constraints' multipliers."""
        t0 = time.perf_counter()
        try:
            res = self._conic(g=grad, x0=x0, lam_a0=lam0, **self._args)
            stats = self._conic.stats()
        except RuntimeError as exc:  # a plugin that raises despite error_on_fail=False
            return (QPSolution(False, f"exception: {exc}", np.full((self.n, self.nu), np.nan), -1, 0,
                               time.perf_counter() - t0), np.zeros(self.uba.size))
        dt = time.perf_counter() - t0
        u = np.asarray(res["x"]).reshape(self.n, self.nu)
        lam = np.asarray(res["lam_a"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(u)))
        it = stats.get("iter_count", -1)
        status = stats.get("return_status", "unknown")
        if self.solver == "daqp" and status in _DAQP_STATUS:
            status = f"{status} ({_DAQP_STATUS[status]})"
        return QPSolution(ok, str(status), u, int(it if it is not None else -1),
                          int(np.count_nonzero(np.abs(lam) > 1e-12)), dt), lam


@dataclass(frozen=True)
class _Prepared:
    """What a setup fixes: the models, the weights, the QP and the limits."""

    cont: LinearModel
    disc: LinearModel
    q: np.ndarray
    r: np.ndarray
    p: np.ndarray
    qp: _CondensedQP
    f_max: float
    tan_tilt: float
    k_r: float
    k_w: float
    tau: float
    a_tick: np.ndarray  # the model over one offboard tick: x+ = a_tick x + b_tick u + d_tick d
    b_tick: np.ndarray
    d_tick: np.ndarray


def _disturbance_input(n_states: int) -> np.ndarray:
    """Input matrix of a constant acceleration disturbance (it acts on the velocity), (n, 3)."""
    b = np.zeros((n_states, 3))
    b[3:6] = np.eye(3)
    return b


class MPC:
    """Linear MPC of the position loop (see the module docstring), on the Python path.

    Args:
        **params: the parameters of ``spec`` (``quadopt controllers`` lists them): ``horizon_s``,
            ``nodes``, ``model``, ``estimator``, the weights ``q_position``, ``q_velocity``,
            ``q_acceleration``, ``q_jerk``, ``r_command``, ``terminal_cost``,
            ``disturbance_time_constant_s``, ``latency_s``, ``solver``, ``max_iter``,
            ``thrust_fraction``, ``max_tilt_deg``, ``facets``, ``rings``, ``max_failed_solves``.
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="mpc",
        description="linear MPC on the hover model with the attitude-loop lag; thrust and tilt limits as "
                    "constraints (condensed QP, CasADi daqp by default)",
        params=_MPC_PARAMS,
        capabilities=frozenset({"python", "solver", "constrained"}),
    )
    log_names: tuple[str, ...] = ("qp_iterations", "qp_active_constraints", "qp_failures", "qp_solve_time_s",
                                  "disturbance_x_m_s2", "disturbance_y_m_s2", "disturbance_z_m_s2")

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)
        self._cache: dict[ControlSetup, _Prepared] = {}
        self._prep: _Prepared | None = None

    @property
    def commands_body_rates(self) -> bool:
        """False: the commands carry the yaw rate only."""
        return False

    def compiled(self, setup: ControlSetup) -> None:
        """None for any ``setup``: the MPC runs on the Python path (it calls a solver)."""
        return None

    # ------------------------------------------------------------ set-up (once per setup)

    def weights(self, n_states: int) -> tuple[np.ndarray, np.ndarray]:
        """The stage weights ``Q`` (``n_states`` x ``n_states``) and ``R`` (3 x 3) of the parameters."""
        p = self.params
        w = [p.q_position] * 3 + [p.q_velocity] * 3
        if n_states == 11:
            w += [p.q_acceleration] * 3 + [p.q_jerk] * 2
        return np.diag(np.array(w, dtype=float)), p.r_command * np.eye(3)

    def _started(self) -> _Prepared:
        if self._prep is None:
            raise ParameterError("mpc: call start(setup, reference) first")
        return self._prep

    @property
    def prediction_model(self) -> LinearModel:
        """The discrete model of the QP (interval ``horizon_s / nodes``), after :meth:`start`."""
        return self._started().disc

    @property
    def terminal_weight(self) -> np.ndarray:
        """The terminal weight ``P`` of the QP, after :meth:`start`."""
        return self._started().p

    def _prepare(self, setup: ControlSetup) -> _Prepared:
        if setup in self._cache:
            return self._cache[setup]
        p = self.params
        k_r = float(np.mean(setup.attitude_loop.k_r[:2]))
        k_w = float(np.mean(setup.attitude_loop.k_w[:2]))
        cont = hover_model(setup.model, k_r, k_w, p.model)
        disc = zero_order_hold(cont, p.horizon_s / p.nodes)
        q, r = self.weights(disc.n_states)
        if p.terminal_cost == "lqr":
            try:
                pt = scipy.linalg.solve_discrete_are(disc.a, disc.b, q, r)
            except (np.linalg.LinAlgError, ValueError) as exc:
                raise ParameterError(f"mpc: the weights have no stabilising Riccati solution ({exc}); "
                                     "use terminal_cost=stage") from None
            pt = 0.5 * (pt + pt.T)
        else:
            pt = q
        frac = setup.limits.thrust_fraction if p.thrust_fraction is None else p.thrust_fraction
        tilt = setup.limits.max_tilt_rad if p.max_tilt_deg is None else math.radians(p.max_tilt_deg)
        tilt = min(tilt, math.radians(89.0))
        f_max = frac * setup.model.max_thrust / setup.model.mass
        g_f, h_f = thrust_polytope(f_max, tilt, p.facets, p.rings)
        nx = cont.n_states
        b_d = _disturbance_input(nx)
        both = zero_order_hold(LinearModel(cont.a, np.hstack([cont.b, b_d]), cont.state_names), disc.dt)
        qp = _CondensedQP(disc, both.b[:, 3:], q, r, pt, p.nodes, g_f, h_f, setup.model.gravity, p.solver,
                          p.max_iter)
        tick = zero_order_hold(LinearModel(cont.a, np.hstack([cont.b, b_d]), cont.state_names), setup.dt)
        prep = _Prepared(cont=cont, disc=disc, q=q, r=r, p=pt, qp=qp, f_max=f_max, tan_tilt=math.tan(tilt), k_r=k_r,
                         k_w=k_w, tau=setup.model.motor_time_constant, a_tick=tick.a, b_tick=tick.b[:, :3],
                         d_tick=tick.b[:, 3:])
        self._cache[setup] = prep
        return prep

    def start(self, setup: ControlSetup, reference: np.ndarray) -> None:
        """Prepare a flight: build (or reuse) the QP for ``setup``, tabulate the targets of the
        ``reference`` rows (one per offboard tick), reset the warm start and the estimates."""
        prep = self._prepare(setup)
        self._prep = prep
        ref = np.ascontiguousarray(reference, dtype=float)
        self._ref = ref
        dt = setup.dt
        n_rows = ref.shape[0]
        nx = prep.disc.n_states
        pos, vel, acc, jerk = ref[:, 0:3], ref[:, 3:6], ref[:, 6:9], ref[:, 9:12]
        snap = np.gradient(jerk, dt, axis=0) if n_rows > 1 else np.zeros_like(jerk)
        if nx == 11:
            xr = np.hstack([pos, vel, acc, jerk[:, :2]])
            ur = acc.copy()
            ur[:, :2] += (prep.k_w * jerk[:, :2] + snap[:, :2]) / prep.k_r
            ur[:, 2] += prep.tau * jerk[:, 2]
        else:
            xr = np.hstack([pos, vel])
            ur = acc.copy()
        self._xr, self._ur = np.ascontiguousarray(xr), np.ascontiguousarray(ur)
        n = self.params.nodes
        h = prep.disc.dt / dt  # rows per interval
        sx, su = np.arange(1, n + 1) * h, np.arange(n) * h
        self._ix, self._wx = np.floor(sx + 1e-9).astype(np.int64), sx - np.floor(sx + 1e-9)
        self._iu, self._wu = np.floor(su + 1e-9).astype(np.int64), su - np.floor(su + 1e-9)
        self._last = n_rows - 1
        self._rows_per_interval = h
        self._u_warm = np.tile(ur[0], n)
        self._lam_warm = np.zeros(prep.qp.uba.size)
        self._plan: np.ndarray | None = None  # last good plan (N, 3) and the tick it was made at
        self._plan_k = 0
        self._failures = 0
        self._mass, self._g, self._dt = setup.model.mass, setup.model.gravity, dt
        # estimator: the thrust (rotor lag) and the lag states of the model, the disturbance
        self._thrust = setup.model.mass * setup.model.gravity
        self._alpha = math.exp(-dt / setup.model.motor_time_constant)
        self._lag = np.zeros(nx - 6)
        self._d = np.zeros(3)
        self._gain_d = 0.0 if self.params.disturbance_time_constant_s == 0 else \
            min(1.0, dt / self.params.disturbance_time_constant_s)
        # delay line of the motion capture: the commands and lag states of the last n_lat ticks
        self._n_lat = int(round(self.params.latency_s / dt))
        self._u_hist = np.zeros((self._n_lat + 1, 3))
        self._lag_hist = np.zeros((self._n_lat + 1, nx - 6))
        self._x_prev: np.ndarray | None = None  # the delayed estimate of the last tick

    # ------------------------------------------------------------ per tick

    def _measured_lag(self, state: FlightState) -> np.ndarray:
        """The lag states from the measured attitude and body rates and the thrust estimate (5,)."""
        qx, qy, qz, qw = (float(v) for v in state.attitude)
        b1 = (1.0 - 2.0 * (qy * qy + qz * qz), 2.0 * (qx * qy + qw * qz), 2.0 * (qx * qz - qw * qy))
        b2 = (2.0 * (qx * qy - qw * qz), 1.0 - 2.0 * (qx * qx + qz * qz), 2.0 * (qy * qz + qw * qx))
        b3 = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
        wx, wy = float(state.body_rates[0]), float(state.body_rates[1])
        s = self._thrust / self._mass
        return np.array([s * b3[0], s * b3[1], s * b3[2] - self._g, s * (wy * b1[0] - wx * b2[0]),
                         s * (wy * b1[1] - wx * b2[1])])

    def model_state(self, state: FlightState) -> np.ndarray:
        """The model's state at the time of ``state`` (the measurement: ``latency_s`` old): position
        and velocity measured, the lag states from the estimator, shape (n,)."""
        pos, vel = np.asarray(state.position, float), np.asarray(state.velocity, float)
        if self._lag.size == 0:
            return np.concatenate([pos, vel])
        if self.params.estimator == "measured":
            lag = self._measured_lag(state)
        else:
            lag = self._lag_hist[0]  # the internal model's lag states n_lat ticks ago
        return np.concatenate([pos, vel, lag])

    def _predict_now(self, x: np.ndarray) -> np.ndarray:
        """The delayed estimate ``x`` carried over the latency with the commands sent since."""
        prep = self._started()
        for i in range(1, self._n_lat + 1):  # u_hist: the commands of ticks k - 1 - n_lat ... k - 1
            x = prep.a_tick @ x + prep.b_tick @ self._u_hist[i] + prep.d_tick @ self._d
        return x

    def _targets(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        last = self._last
        i0 = np.minimum(k + self._ix, last)
        i1 = np.minimum(i0 + 1, last)
        w = self._wx[:, None]
        xr = self._xr[i0] * (1.0 - w) + self._xr[i1] * w
        j0 = np.minimum(k + self._iu, last)
        j1 = np.minimum(j0 + 1, last)
        v = self._wu[:, None]
        ur = self._ur[j0] * (1.0 - v) + self._ur[j1] * v
        if self._lag.size:
            xr[:, 6:9] -= self._d  # the thrust-given acceleration that, with d, follows the reference
        return xr.ravel(), (ur - self._d).ravel()

    def solve_qp(self, k: int, x: np.ndarray) -> QPSolution:
        """The QP at tick ``k`` from the model state ``x`` (now, :meth:`model_state`), warm-started from
        the last solution; does not change the controller's plan (call after :meth:`start`)."""
        qp = self._started().qp
        xr, ur = self._targets(k)
        grad = qp.f_x @ x - qp.f_r @ xr - qp.f_u @ ur + qp.f_d @ self._d
        sol, lam = qp.solve(grad, self._u_warm, self._lam_warm)
        if sol.success:
            self._lam_warm = lam
        return sol

    def _update_disturbance(self, x_del: np.ndarray) -> None:
        """Move the disturbance estimate toward what the last tick's velocity change says."""
        if self._gain_d == 0.0 or self._x_prev is None:
            return
        prep = self._started()
        pred = prep.a_tick @ self._x_prev + prep.b_tick @ self._u_hist[0] + prep.d_tick @ self._d
        self._d = self._d + self._gain_d * (x_del[3:6] - pred[3:6]) / self._dt

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        """The command at tick ``k`` (time ``t``, s) from the estimate ``state``, and the log values
        (iterations, active constraints, consecutive failures, the plugin's wall time in s, the
        disturbance estimate in m/s^2)."""
        x_del = self.model_state(state)
        self._update_disturbance(x_del)
        self._x_prev = x_del
        x = self._predict_now(x_del)
        sol = self.solve_qp(k, x)
        if sol.success:
            self._failures = 0
            plan = sol.commands
            self._plan, self._plan_k = plan, k
            self._u_warm = self._shifted(plan, 1)  # the next tick's warm start: this plan one tick on
            a_cmd = plan[0]
        else:
            self._failures += 1
            if self._plan is None or self._failures > self.params.max_failed_solves:
                raise ControllerError(f"mpc: the {self.params.solver} QP failed at t = {t:.3f} s with status "
                                      f"{sol.status!r} ({self._failures} consecutive failure(s), "
                                      f"{self.params.max_failed_solves} allowed)")
            logger.warning("mpc: the %s QP failed at t = %.3f s with status %r; holding the plan of t = %.3f s",
                           self.params.solver, t, sol.status, t - (k - self._plan_k) * self._dt)
            a_cmd = self._shifted(self._plan, k - self._plan_k).reshape(-1, 3)[0]
        prep = self._started()
        f = _project_exact(a_cmd + np.array([0.0, 0.0, self._g]), prep.f_max, prep.tan_tilt)
        m = self._mass
        qx, qy, qz, qw = (float(v) for v in state.attitude)
        b3 = (2.0 * (qx * qz + qw * qy), 2.0 * (qy * qz - qw * qx), 1.0 - 2.0 * (qx * qx + qy * qy))
        fx, fy, fz = m * f[0], m * f[1], m * f[2]
        u1 = b3[0] * fx + b3[1] * fy + b3[2] * fz
        att = np.empty(13)
        row = self._ref[min(k, self._last)]
        attitude_from_force(fx, fy, fz, float(row[12]), att)
        rates = np.array([0.0, 0.0, float(row[13]) * att[12]])
        # estimator: the thrust lag, the internal lag states and the delay line advance one tick
        self._thrust = u1 + (self._thrust - u1) * self._alpha
        u_applied = f - np.array([0.0, 0.0, self._g])
        if self._lag.size:
            self._lag = (prep.a_tick[6:, 6:] @ self._lag + prep.b_tick[6:] @ u_applied)
        self._u_hist = np.roll(self._u_hist, -1, axis=0)
        self._u_hist[-1] = u_applied
        self._lag_hist = np.roll(self._lag_hist, -1, axis=0)
        self._lag_hist[-1] = self._lag
        log = np.array([float(sol.iterations), float(sol.active), float(self._failures), sol.solve_time_s,
                        *self._d])
        return Command(thrust=float(u1), attitude=att[0:4].copy(), body_rates=rates, mode=CommandMode.ATTITUDE), log

    def _shifted(self, plan: np.ndarray, ticks: int) -> np.ndarray:
        """``plan`` (N, 3) as seen ``ticks`` offboard ticks later (held at its last command), flat."""
        n = plan.shape[0]
        idx = np.minimum(((np.arange(n) * self._rows_per_interval + ticks) / self._rows_per_interval
                          + 1e-9).astype(np.int64), n - 1)
        return plan[idx].ravel()
