"""CasADi kernels of :mod:`quadopt.trajectories.timeopt`: the two NLPs, built once per problem size.

Time-optimal spline (:class:`SplineNLP`)
----------------------------------------
``P`` pieces of degree 7 in the Hermite form of :mod:`quadopt.trajectories._spline_kernel`
(order 4): piece ``i`` of duration ``T_i`` is fixed by position, velocity, acceleration and jerk
at its two knots, so pieces sharing a knot are continuous up to jerk by construction. Each
segment between two waypoints is cut into ``m`` pieces; a waypoint knot has a fixed position
(a parameter) and free derivatives, a sub-knot a free position too, and the first and last
knots are at rest (zero derivatives). Decision variables: the durations ``T_i = tau theta_i``,
the knot derivatives ``d_k = (L / tau^k) xi_k`` (k = 1, 2, 3) and the sub-knot positions, m;
``tau`` and ``L`` (a time and a length scale) make them of order one. Constraints of piece ``i``:

- corridor: its Bezier control points 1..7 satisfy the half-spaces ``n . x <= c`` of its
  segment's corridor, which holds the whole piece inside (convex hull); polynomial in
  ``theta_i`` and linear in the knot values;
- at ``M`` samples ``s_j = j / M`` (j < M) of its normalised time, with ``f = a + g e3``
  (thrust per unit mass): ``|f|^2 <= F^2`` (thrust), ``f_x^2 + f_y^2 <= tan^2(tilt) f_z^2``
  and ``f_z >= f_min > 0`` (tilt cone, upright), ``|f x j|^2 <= w^2 |f|^4`` (roll-pitch rate
  ``|f x j| / |f|^2`` of :mod:`quadopt.flatness`; with ``w = min(rate, yaw_rate cos(tilt))``,
  since at constant yaw the body yaw rate is at most the roll-pitch rate over ``cos(tilt)``),
  and, when an acceleration bound is asked for, ``|a|^2 <= a_max^2``.

Objective: ``sum theta_i`` plus ``reg * sum theta_i^-7 (q_i / L)^T M q_i / L`` (the snap
integral in the scaled units; a small weight, to make the optimum unique). All of it is one
SX piece function mapped over the pieces (``Function.map``) and expanded, so building is
proportional to the number of pieces and evaluation runs in CasADi's SX virtual machine.

Point-mass lower bound (:class:`PointMassNLP`)
----------------------------------------------
Positions and velocities at ``N + 1`` nodes a segment, a constant acceleration on each of the
``N`` intervals of duration ``dt_i`` (one per segment), exact double-integrator steps, nodes
of segment ``i`` in its corridor, the segment's end nodes at the waypoints, rest at both ends,
and every acceleration in ``{a : |a + g e3| <= F, tilt(a + g e3) <= tilt_max, |a| <= a_max}``.
Objective ``sum N dt_i``.

Both are solved by IPOPT (``casadi.nlpsol(..., "ipopt", ...)``) with printing silenced and a
wall-clock deadline enforced by an iteration callback (IPOPT stops with
``User_Requested_Stop``); the solver object is cached per problem size, the data are
parameters, so a second problem of the same size costs only the solve. A cached solver holds
its deadline in its callback: one solve at a time per process (studies run processes, not threads).
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from quadopt.trajectories._spline_kernel import basis

__all__ = ["Limits", "SolveOutcome", "SplineNLP", "spline_nlp", "PointMassNLP", "point_mass_nlp",
           "spline_coefficients"]

_ORDER = 4
_NC = 2 * _ORDER
_N_GLOBAL = 9

# entries of the global parameter vector of the spline NLP
(_TAU, _LEN, _GRAV, _F2, _TAN2, _W2, _A2, _FZMIN, _REG) = range(_N_GLOBAL)

#: IPOPT options of a solve that starts from a (time-optimal) solution of a coarser NLP: a small
#: initial barrier parameter and bound push keep it near that point instead of re-centring.
WARM_OPTIONS = {"ipopt.mu_init": 1e-4, "ipopt.mu_strategy": "monotone", "ipopt.bound_push": 1e-6,
                "ipopt.bound_frac": 1e-6}

_IPOPT_BASE = {
    "ipopt.print_level": 0,
    "print_time": 0,
    "ipopt.sb": "yes",
    "ipopt.mu_strategy": "adaptive",
    "ipopt.tol": 1e-6,
    "ipopt.constr_viol_tol": 1e-7,
    # "acceptable": feasible and the objective stalled (relative change under 1e-5 for 10
    # iterations) -- the degenerate directions of a minimum-time problem otherwise keep IPOPT's
    # dual infeasibility from settling for hundreds of iterations at no gain
    "ipopt.acceptable_tol": 1e2,
    "ipopt.acceptable_dual_inf_tol": 1e10,
    "ipopt.acceptable_constr_viol_tol": 1e-6,
    "ipopt.acceptable_compl_inf_tol": 1e-3,
    "ipopt.acceptable_obj_change_tol": 1e-5,
    "ipopt.acceptable_iter": 10,
    "ipopt.linear_solver": "mumps",
}


@dataclass(frozen=True, slots=True)
class Limits:
    """The limits the NLPs impose, already tightened by the caller's margin.

    Attributes:
        thrust_accel: largest ``|a + g e3|``, m/s^2 (thrust limit over mass).
        tan_tilt: tangent of the largest tilt.
        body_rate: largest roll-pitch rate, rad/s.
        yaw_rate: largest body yaw rate, rad/s.
        accel: largest ``|a|``, m/s^2 (``inf``: none).
        min_thrust_accel: smallest vertical thrust component ``f_z``, m/s^2 (spline NLP only).
        gravity: m/s^2.
    """

    thrust_accel: float
    tan_tilt: float
    body_rate: float
    yaw_rate: float
    accel: float
    min_thrust_accel: float
    gravity: float


@dataclass(frozen=True, slots=True)
class SolveOutcome:
    """What one IPOPT solve returned.

    Attributes:
        x: the last iterate, shape (n_x,).
        status: IPOPT's return status (``Solve_Succeeded``, ``User_Requested_Stop``, ...).
        success: IPOPT reported success.
        iterations: IPOPT iterations.
        solve_time_s: wall time of the solve, s.
        max_violation: largest constraint violation of the iterate (bounds included), in the
            constraints' own scaled units.
    """

    x: np.ndarray
    status: str
    success: bool
    iterations: int
    solve_time_s: float
    max_violation: float


class _Deadline(ca.Callback):
    """IPOPT iteration callback that stops the solve at a wall-clock deadline."""

    def __init__(self, name: str, nx: int, ng: int, np_: int):
        ca.Callback.__init__(self)
        self._dims = {"x": nx, "lam_x": nx, "g": ng, "lam_g": ng, "p": np_, "lam_p": np_, "f": 1}
        self.deadline = math.inf
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = self._dims.get(ca.nlpsol_out(i), 0)
        return ca.Sparsity.scalar() if ca.nlpsol_out(i) == "f" else ca.Sparsity.dense(n)

    def eval(self, arg):  # noqa: ANN001 - CasADi's signature
        return [1 if time.perf_counter() > self.deadline else 0]


def _solve(solver: ca.Function, callback: _Deadline, x0: np.ndarray, p: np.ndarray, lbx: np.ndarray,
           ubx: np.ndarray, lbg: np.ndarray, ubg: np.ndarray, deadline: float) -> SolveOutcome:
    callback.deadline = deadline
    t0 = time.perf_counter()
    sol = solver(x0=x0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    elapsed = time.perf_counter() - t0
    callback.deadline = math.inf
    stats = solver.stats()
    x = np.asarray(sol["x"], dtype=float).ravel()
    g = np.asarray(sol["g"], dtype=float).ravel()
    viol = max(float(np.max(np.maximum(g - ubg, lbg - g), initial=0.0)),
               float(np.max(np.maximum(x - ubx, lbx - x), initial=0.0)))
    return SolveOutcome(x=x, status=str(stats.get("return_status", "unknown")), success=bool(stats.get("success")),
                        iterations=int(stats.get("iter_count", 0)), solve_time_s=elapsed,
                        max_violation=viol if np.all(np.isfinite(x)) else math.inf)


# ---------------------------------------------------------------------------- spline NLP
@functools.cache
def _matrices(samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Hermite -> (Bezier control points 1..7, acceleration and jerk at the samples in s,
    snap cost), each acting on the 8 normalised boundary values q of a piece."""
    b = basis(_ORDER)
    deg = _NC - 1
    to_bezier = np.array([[math.comb(j, i) / math.comb(deg, i) if i <= j else 0.0 for i in range(_NC)]
                          for j in range(_NC)])
    bez = (to_bezier @ b.a_inv)[1:]
    s = np.arange(samples) / samples
    p = np.arange(_NC)

    def deriv(n: int) -> np.ndarray:
        fall = np.array([math.prod(range(j - n + 1, j + 1)) if j >= n else 0.0 for j in p])
        return (fall[None, :] * s[:, None] ** np.maximum(p - n, 0)[None, :]) @ b.a_inv

    return bez, deriv(2), deriv(3), np.array(b.m)


def snap_cost_matrix() -> np.ndarray:
    """``M`` with ``integral_0^1 |d^4 p / ds^4|^2 ds = q^T M q`` per axis, q the 8 normalised
    boundary values of a piece."""
    return _matrices(2)[3]


def _cross(a: ca.SX, b: ca.SX) -> ca.SX:
    """Row-wise cross product of (M, 3) matrices."""
    return ca.horzcat(a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                      a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0])


def _row_dot(a: ca.SX, b: ca.SX) -> ca.SX:
    return ca.sum2(a * b)


@functools.cache
def _piece_function(rows: int, samples: int, accel_rows: bool) -> ca.Function:
    """Constraints (corridor rows, then 6 per sample) and snap regulariser of one piece."""
    pa, pb = ca.SX.sym("pa", 3), ca.SX.sym("pb", 3)
    xa, xb = ca.SX.sym("xa", 9), ca.SX.sym("xb", 9)
    th = ca.SX.sym("theta")
    nrm = ca.SX.sym("nrm", 3 * rows)
    off = ca.SX.sym("off", rows)
    glob = ca.SX.sym("glob", _N_GLOBAL)
    tau, length, grav = glob[_TAU], glob[_LEN], glob[_GRAV]
    q = ca.vertcat(pa.T, length * th * xa[0:3].T, length * th**2 * xa[3:6].T, length * th**3 * xa[6:9].T,
                   pb.T, length * th * xb[0:3].T, length * th**2 * xb[3:6].T, length * th**3 * xb[6:9].T)
    bez, w2, w3, msnap = (ca.DM(m) for m in _matrices(samples))
    out = []
    if rows:
        cps = ca.mtimes(bez, q)  # (7, 3)
        n = ca.reshape(nrm, rows, 3)
        out.append(ca.vec(ca.mtimes(n, cps.T) - ca.repmat(off, 1, _NC - 1)))
    t = tau * th
    acc = ca.mtimes(w2, q) / t**2  # (M, 3), m/s^2
    jrk = ca.mtimes(w3, q) / t**3  # (M, 3), m/s^3
    f = acc + ca.repmat(ca.horzcat(0, 0, grav), samples, 1)
    f2 = _row_dot(f, f)
    fz = f[:, 2]
    out.append(f2 / glob[_F2] - 1.0)  # thrust
    out.append((f[:, 0] ** 2 + f[:, 1] ** 2 - glob[_TAN2] * fz**2) / glob[_F2])  # tilt cone
    out.append((glob[_FZMIN] - fz) / grav)  # upright
    fxj = _cross(f, jrk)
    out.append((_row_dot(fxj, fxj) - glob[_W2] * f2**2) / (glob[_W2] * grav**4))  # body rate |db3/dt|
    if accel_rows:
        out.append(_row_dot(acc, acc) / glob[_A2] - 1.0)
    qs = q / length
    reg = glob[_REG] * ca.sum1(ca.sum2(qs * ca.mtimes(msnap, qs))) / th**7
    return ca.Function("timeopt_piece", [pa, xa, pb, xb, th, nrm, off, glob], [ca.vertcat(*out), reg])


def global_params(tau: float, length: float, limits: Limits, regulariser: float) -> np.ndarray:
    """The spline NLP's parameters shared by all pieces, shape (9,).

    Args:
        tau: time scale, s.
        length: length scale, m.
        limits: tightened limits.
        regulariser: weight of the snap term (scaled units).
    """
    glob = np.zeros(_N_GLOBAL)
    glob[_TAU], glob[_LEN], glob[_GRAV] = tau, length, limits.gravity
    glob[_F2], glob[_TAN2] = limits.thrust_accel**2, limits.tan_tilt**2
    # |r| <= |db3/dt| / cos(tilt) at constant yaw, so one bound covers roll-pitch and yaw rates
    cos_tilt = 1.0 / math.sqrt(1.0 + limits.tan_tilt**2)
    glob[_W2] = min(limits.body_rate, limits.yaw_rate * cos_tilt) ** 2
    glob[_A2] = min(limits.accel, 1e6) ** 2
    glob[_FZMIN] = limits.min_thrust_accel
    glob[_REG] = regulariser
    return glob


@dataclass(frozen=True, eq=False)
class SplineNLP:
    """The time-optimal spline NLP of one size, and the IPOPT solver built for it.

    Attributes:
        counts: pieces of each segment.
        rows: corridor half-spaces per piece (padded), 0 without corridor.
        samples: constraint samples per piece, M.
        n_x: decision variables: durations, interior knot derivatives, sub-knot positions.
        n_g: constraints.
        build_time_s: wall time of building the solver, s.
    """

    counts: tuple[int, ...]
    rows: int
    samples: int
    accel_rows: bool
    n_x: int
    n_g: int
    build_time_s: float
    solver: ca.Function
    callback: _Deadline

    @property
    def n_segments(self) -> int:
        """Segments (waypoints minus one)."""
        return len(self.counts)

    @property
    def n_pieces(self) -> int:
        """Pieces P, the sum of ``counts``."""
        return int(sum(self.counts))

    @property
    def waypoint_knots(self) -> np.ndarray:
        """Index of the knot at each waypoint, shape (n_segments + 1,)."""
        return np.concatenate([[0], np.cumsum(self.counts)])

    @property
    def rows_per_piece(self) -> int:
        """Constraint rows of one piece."""
        return 7 * self.rows + (5 if self.accel_rows else 4) * self.samples

    def pack(self, theta: np.ndarray, derivs: np.ndarray, sub_positions: np.ndarray) -> np.ndarray:
        """The decision vector.

        Args:
            theta: piece durations over tau, shape (P,).
            derivs: scaled velocity, acceleration and jerk of the interior knots, shape (P-1, 9).
            sub_positions: positions of the knots inside segments, m, shape (P - n_segments, 3).
        """
        return np.concatenate([theta, np.asarray(derivs).ravel(), np.asarray(sub_positions).ravel()])

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``theta``, ``derivs`` and ``sub_positions`` of the decision vector ``x`` (:meth:`pack`)."""
        p = self.n_pieces
        n_sub = p - self.n_segments
        theta = x[:p]
        derivs = x[p:p + 9 * (p - 1)].reshape(p - 1, 9)
        sub = x[p + 9 * (p - 1):].reshape(n_sub, 3)
        return theta, derivs, sub

    def solve(self, x0: np.ndarray, params: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              deadline: float) -> SolveOutcome:
        """Solve from ``x0`` with parameter vector ``params`` (:meth:`params`), variable bounds
        ``lbx`` and ``ubx``, every constraint at most zero, stopping at the wall-clock ``deadline``
        (``time.perf_counter()`` seconds)."""
        return _solve(self.solver, self.callback, x0, params, lbx, ubx, np.full(self.n_g, -np.inf),
                      np.zeros(self.n_g), deadline)

    def params(self, waypoints: np.ndarray, normals: np.ndarray, offsets: np.ndarray, tau: float,
               length: float, limits: Limits, regulariser: float) -> np.ndarray:
        """The parameter vector.

        Args:
            waypoints: m, shape (n_segments + 1, 3).
            normals: unit normals of each piece's half-spaces, shape (P, rows, 3) (padding: zero).
            offsets: m, shape (P, rows) (padding: positive).
            tau: time scale, s.
            length: length scale, m.
            limits: tightened limits.
            regulariser: weight of the snap term.
        """
        glob = global_params(tau, length, limits, regulariser)
        # column i of the (3 rows, P) normals parameter is piece i's (rows, 3) block, column-major
        nrm = np.asarray(normals, dtype=float).reshape(self.n_pieces, self.rows, 3).transpose(0, 2, 1)
        return np.concatenate([np.asarray(waypoints, dtype=float).ravel(), nrm.ravel(),
                               np.asarray(offsets, dtype=float).ravel(), glob])


@functools.lru_cache(maxsize=32)
def spline_nlp(counts: tuple[int, ...], rows: int, samples: int, accel_rows: bool,
               max_iterations: int, warm: bool = False) -> SplineNLP:
    """The spline NLP of this size (``counts[i]`` pieces in segment i), built once (cached) with its
    IPOPT solver."""
    t0 = time.perf_counter()
    n = len(counts)
    p = int(sum(counts))
    at_waypoint = {int(k): i for i, k in enumerate(np.concatenate([[0], np.cumsum(counts)]))}
    theta = ca.MX.sym("theta", p)
    derivs = ca.MX.sym("xi", 9, p - 1)
    n_sub = p - n
    sub = ca.MX.sym("sub", 3, n_sub)
    wp = ca.MX.sym("wp", 3, n + 1)
    nrm = ca.MX.sym("nrm", 3 * rows, p)
    off = ca.MX.sym("off", rows, p)
    glob = ca.MX.sym("glob", _N_GLOBAL)
    pos_cols, der_cols = [], []
    j = 0
    for k in range(p + 1):
        if k in at_waypoint:
            pos_cols.append(wp[:, at_waypoint[k]])
        else:
            pos_cols.append(sub[:, j])
            j += 1
        der_cols.append(ca.MX.zeros(9, 1) if k in (0, p) else derivs[:, k - 1])
    pos = ca.horzcat(*pos_cols)
    der = ca.horzcat(*der_cols)
    fmap = _piece_function(rows, samples, accel_rows).map(p, "serial")
    g, reg = fmap(pos[:, :-1], der[:, :-1], pos[:, 1:], der[:, 1:], theta.T, nrm, off, ca.repmat(glob, 1, p))
    x = ca.vertcat(theta, ca.vec(derivs), ca.vec(sub))
    par = ca.vertcat(ca.vec(wp), ca.vec(nrm), ca.vec(off), glob)
    obj = ca.sum1(theta) + ca.sum2(reg)
    gv = ca.vec(g)
    cb = _Deadline(f"timeopt_deadline_{p}_{n}_{rows}_{samples}", x.shape[0], gv.shape[0], par.shape[0])
    opts = dict(_IPOPT_BASE, expand=True, iteration_callback=cb)
    opts["ipopt.max_iter"] = int(max_iterations)
    if warm:
        opts.update(WARM_OPTIONS)
    solver = ca.nlpsol("timeopt", "ipopt", {"x": x, "p": par, "f": obj, "g": gv}, opts)
    return SplineNLP(counts=tuple(int(c) for c in counts), rows=rows, samples=samples, accel_rows=accel_rows,
                     n_x=int(x.shape[0]),
                     n_g=int(gv.shape[0]), build_time_s=time.perf_counter() - t0, solver=solver, callback=cb)


def spline_coefficients(positions: np.ndarray, derivs: np.ndarray, durations: np.ndarray) -> np.ndarray:
    """Local-time coefficients (ascending powers) of the degree-7 Hermite pieces, shape (P, 8, 3).

    Args:
        positions: knot positions, m, shape (P + 1, 3).
        derivs: physical knot velocity, acceleration and jerk, shape (P + 1, 3, 3) (m/s^k).
        durations: piece durations, s, shape (P,).
    """
    t = np.asarray(durations, dtype=float)[:, None, None]
    kk = np.arange(1, _ORDER)[None, :, None]
    za = np.concatenate([positions[:-1, None, :], derivs[:-1] * t**kk], axis=1)
    zb = np.concatenate([positions[1:, None, :], derivs[1:] * t**kk], axis=1)
    q = np.concatenate([za, zb], axis=1)  # (P, 8, 3)
    c = np.einsum("pq,nqa->npa", basis(_ORDER).a_inv, q)
    return c / t ** np.arange(_NC)[None, :, None]


# ---------------------------------------------------------------------------- point-mass NLP
@functools.cache
def _interval_function() -> ca.Function:
    """Dynamics defects (6) and acceleration-set rows (4) of one interval."""
    p0, v0, p1, v1, a = (ca.SX.sym(s, 3) for s in ("p0", "v0", "p1", "v1", "a"))
    dt = ca.SX.sym("dt")
    lim = ca.SX.sym("lim", 5)  # g, F^2, tan^2, a_max^2, velocity scale
    grav, f2max, tan2, a2, vs = lim[0], lim[1], lim[2], lim[3], lim[4]
    f = a + ca.vertcat(0, 0, grav)
    defect = ca.vertcat(p1 - p0 - v0 * dt - 0.5 * a * dt**2, (v1 - v0 - a * dt) / vs)
    sets = ca.vertcat(ca.sumsqr(f) / f2max - 1.0, (f[0] ** 2 + f[1] ** 2 - tan2 * f[2] ** 2) / f2max,
                      -f[2] / grav, ca.sumsqr(a) / a2 - 1.0)
    return ca.Function("point_mass_interval", [p0, v0, p1, v1, a, dt, lim], [defect, sets])


@dataclass(frozen=True, eq=False)
class PointMassNLP:
    """The point-mass lower-bound NLP of one size and its IPOPT solver.

    Attributes:
        n_segments: segments.
        nodes: intervals per segment, N.
        rows: corridor half-spaces per segment (padded), 0 without corridor.
        n_x: variables: dt (n), interior node positions, node velocities, accelerations.
        n_g: constraints (dynamics equalities first, then inequalities).
        n_eq: equality rows.
    """

    n_segments: int
    nodes: int
    rows: int
    n_x: int
    n_g: int
    n_eq: int
    solver: ca.Function
    callback: _Deadline

    def unpack(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The decision vector ``x`` as interval durations dt (n,), s, interior node positions
        (n, N-1, 3), m, velocities at nodes 1..nN-1 (nN-1, 3), m/s, accelerations (nN, 3), m/s^2."""
        n, nn = self.n_segments, self.nodes
        i = 0
        dt = x[i:i + n]
        i += n
        pos = x[i:i + 3 * n * (nn - 1)].reshape(n, nn - 1, 3)
        i += 3 * n * (nn - 1)
        vel = x[i:i + 3 * (n * nn - 1)].reshape(n * nn - 1, 3)
        i += 3 * (n * nn - 1)
        acc = x[i:].reshape(n * nn, 3)
        return dt, pos, vel, acc

    def pack(self, dt: np.ndarray, pos: np.ndarray, vel: np.ndarray, acc: np.ndarray) -> np.ndarray:
        """The decision vector of ``dt``, ``pos``, ``vel`` and ``acc`` (shapes of :meth:`unpack`)."""
        return np.concatenate([np.ravel(dt), np.ravel(pos), np.ravel(vel), np.ravel(acc)])

    def solve(self, x0: np.ndarray, params: np.ndarray, lbx: np.ndarray, ubx: np.ndarray,
              deadline: float) -> SolveOutcome:
        """Solve from ``x0`` with parameter vector ``params`` (:meth:`params`), variable bounds
        ``lbx`` and ``ubx`` (dynamics equal to zero, the other rows at most zero), stopping at the
        wall-clock ``deadline`` (``time.perf_counter()`` seconds)."""
        lbg = np.concatenate([np.zeros(self.n_eq), np.full(self.n_g - self.n_eq, -np.inf)])
        return _solve(self.solver, self.callback, x0, params, lbx, ubx, lbg, np.zeros(self.n_g), deadline)

    def params(self, waypoints: np.ndarray, normals: np.ndarray, offsets: np.ndarray, limits: Limits,
               velocity_scale: float) -> np.ndarray:
        """The parameter vector.

        Args:
            waypoints: m, shape (n+1, 3).
            normals: each segment's half-space normals, shape (n, rows, 3).
            offsets: their offsets, m, shape (n, rows).
            limits: the acceleration set.
            velocity_scale: scale of the velocity defects, m/s.
        """
        lim = np.array([limits.gravity, limits.thrust_accel**2, limits.tan_tilt**2, min(limits.accel, 1e6) ** 2,
                        velocity_scale])
        return np.concatenate([np.asarray(waypoints, float).ravel(), np.asarray(normals, float).ravel(),
                               np.asarray(offsets, float).ravel(), lim])


@functools.lru_cache(maxsize=16)
def point_mass_nlp(n_segments: int, nodes: int, rows: int, max_iterations: int) -> PointMassNLP:
    """The point-mass NLP of this size, built once (cached) with its IPOPT solver."""
    n, nn = n_segments, nodes
    dt = ca.MX.sym("dt", n)
    pint = ca.MX.sym("p", 3, n * (nn - 1))
    vint = ca.MX.sym("v", 3, n * nn - 1)
    acc = ca.MX.sym("a", 3, n * nn)
    wp = ca.MX.sym("wp", 3, n + 1)
    nrm = ca.MX.sym("nrm", 3, rows * n)
    off = ca.MX.sym("off", rows * n)
    lim = ca.MX.sym("lim", 5)
    pos_cols, vel_cols = [], []
    for i in range(n):
        pos_cols.append(wp[:, i])
        pos_cols += [pint[:, i * (nn - 1) + k] for k in range(nn - 1)]
    pos_cols.append(wp[:, n])
    vel_cols = [ca.MX.zeros(3, 1)] + [vint[:, k] for k in range(n * nn - 1)] + [ca.MX.zeros(3, 1)]
    pos = ca.horzcat(*pos_cols)
    vel = ca.horzcat(*vel_cols)
    dts = ca.repmat(dt.T, nn, 1)
    dts = ca.reshape(dts, 1, n * nn)
    fmap = _interval_function().map(n * nn, "serial")
    defect, sets = fmap(pos[:, :-1], vel[:, :-1], pos[:, 1:], vel[:, 1:], acc, dts, ca.repmat(lim, 1, n * nn))
    g = [ca.vec(defect)]
    if rows:
        cor = []
        for i in range(n):
            ni = nrm[:, i * rows:(i + 1) * rows].T  # (rows, 3)
            pts = pint[:, i * (nn - 1):(i + 1) * (nn - 1)]  # (3, N-1)
            cor.append(ca.vec(ca.mtimes(ni, pts) - ca.repmat(off[i * rows:(i + 1) * rows], 1, nn - 1)))
        g.append(ca.vertcat(*cor))
    g.append(ca.vec(sets))
    gv = ca.vertcat(*g)
    x = ca.vertcat(dt, ca.vec(pint), ca.vec(vint), ca.vec(acc))
    par = ca.vertcat(ca.vec(wp), ca.vec(nrm), off, lim)
    cb = _Deadline(f"point_mass_deadline_{n}_{nn}_{rows}", x.shape[0], gv.shape[0], par.shape[0])
    opts = dict(_IPOPT_BASE, expand=True, iteration_callback=cb)
    opts["ipopt.max_iter"] = int(max_iterations)
    solver = ca.nlpsol("point_mass", "ipopt", {"x": x, "p": par, "f": nn * ca.sum1(dt), "g": gv}, opts)
    return PointMassNLP(n_segments=n, nodes=nn, rows=rows, n_x=int(x.shape[0]), n_g=int(gv.shape[0]),
                        n_eq=6 * n * nn, solver=solver, callback=cb)
