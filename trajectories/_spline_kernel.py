"""Kernel of minimum-derivative splines, parameterised by the derivatives at the knots.

Each piece ``i`` of duration ``T_i`` is a polynomial of degree ``2r - 1`` in normalised time
``s = (t - t_i) / T_i`` in [0, 1], written through its boundary values
``q = [p(0), T p'(0), ..., T^(r-1) p^(r-1)(0), p(1), ..., T^(r-1) p^(r-1)(1)]`` (Hermite form,
Bry, Richter and Roy 2015). Neighbouring pieces share the physical derivatives 0..r-1 at their
common knot, so continuity up to derivative ``r - 1`` holds by construction, and the cost

    sum_i  integral_0^T_i |d^r p / dt^r|^2 dt  =  sum_i  T_i^(1 - 2r) q_i^T M q_i

is a block-tridiagonal quadratic in the knot derivatives. Positions are fixed (the waypoints)
and so are the end derivatives (rest), so waypoints are met exactly, whatever a solver's
tolerance. The unconstrained minimiser is the natural spline, continuous up to derivative
``2r - 2`` (Euler-Lagrange), which the exact banded solve finds; the QP form (for inequality
constraints) is built on the same variables.

Conditioning: every piece works in its own unit time, the knot variables are
``z = d^k p / dt^k * tau^k`` with ``tau`` the knot's local time scale, the weights are relative
to the median duration, and the reduced system is Jacobi-equilibrated before the solve; the
QP variables are further divided by a length scale. Centimetre segments and thousands of
pieces stay well within double precision.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp

from quadopt.errors import TrajectoryError

__all__ = ["Basis", "basis", "SplineSystem", "build_system", "solve_exact", "knot_values",
           "coefficients", "cost_and_gradient", "control_point_rows"]


@dataclass(frozen=True, eq=False)
class Basis:
    """Matrices of one derivative order ``r`` on the unit interval.

    Attributes:
        order: r, the minimised derivative (3 jerk, 4 snap).
        n_coef: 2r, coefficients per piece (degree 2r - 1).
        a_inv: boundary values q -> ascending coefficients in s, shape (2r, 2r).
        m: cost matrix on q, shape (2r, 2r).
        m_dt: ``m * (k_a + k_b + 1 - 2r)``, for the derivative of a piece's cost in its duration.
        k: derivative order of each entry of q, shape (2r,).
    """

    order: int
    n_coef: int
    a_inv: np.ndarray
    m: np.ndarray
    m_dt: np.ndarray
    k: np.ndarray


def _falling(j: int, k: int) -> float:
    """j (j-1) ... (j-k+1): the factor of s^(j-k) in the k-th derivative of s^j."""
    return float(math.prod(range(j - k + 1, j + 1))) if j >= k else 0.0


@functools.cache
def basis(order: int) -> Basis:
    """The unit-interval matrices of derivative order ``order`` (2 to 6)."""
    r = int(order)
    n = 2 * r
    a = np.zeros((n, n))
    for k in range(r):
        a[k, k] = _falling(k, k)  # k-th derivative at s = 0
        for j in range(n):
            a[r + k, j] = _falling(j, k)  # k-th derivative at s = 1
    q = np.zeros((n, n))
    for i in range(r, n):
        for j in range(r, n):
            q[i, j] = _falling(i, r) * _falling(j, r) / (i + j - 2 * r + 1)
    a_inv = np.linalg.inv(a)
    m = a_inv.T @ q @ a_inv
    m = 0.5 * (m + m.T)
    k = np.concatenate([np.arange(r), np.arange(r)])
    m_dt = m * (k[:, None] + k[None, :] + 1 - 2 * r)
    for arr in (a_inv, m, m_dt, k):
        arr.setflags(write=False)
    return Basis(order=r, n_coef=n, a_inv=a_inv, m=m, m_dt=m_dt, k=k)


@dataclass(frozen=True, eq=False)
class SplineSystem:
    """The reduced quadratic problem for fixed waypoints and durations.

    Attributes:
        basis: the order's matrices.
        waypoints: knot positions, m, shape (n+1, 3).
        durations: piece durations, s, shape (n,).
        ratio: ``(T_i / tau_knot)^k`` for the 2r boundary values of each piece, shape (n, 2r).
        weights: ``(T_i / T_ref)^(1 - 2r)``, shape (n,).
        t_ref: reference duration (median), s.
        free_index: for each global knot value ``j * r + k``, its index among the free
            values or -1, shape ((n+1) r,).
        n_free: number of free values per axis: (n - 1)(r - 1).
        ff_rows, ff_cols, ff_vals: COO entries of the free-free block (both triangles).
        rhs: right-hand side of the free values, ``-H_FP z_P``, shape (n_free, 3).
        jacobi: ``1 / sqrt(diag H_FF)``, shape (n_free,).
        fixed_values: knot values with the free ones zero, shape (n+1, r, 3).
    """

    basis: Basis
    waypoints: np.ndarray
    durations: np.ndarray
    ratio: np.ndarray
    weights: np.ndarray
    t_ref: float
    free_index: np.ndarray
    n_free: int
    ff_rows: np.ndarray
    ff_cols: np.ndarray
    ff_vals: np.ndarray
    rhs: np.ndarray
    jacobi: np.ndarray
    fixed_values: np.ndarray

    @property
    def n_pieces(self) -> int:
        """Number of pieces."""
        return int(self.durations.size)

    def banded_upper(self) -> np.ndarray:
        """The Jacobi-scaled free-free matrix in LAPACK upper banded storage."""
        r = self.basis.order
        u = max(2 * r - 3, 0)
        upper = self.ff_rows <= self.ff_cols
        rows, cols = self.ff_rows[upper], self.ff_cols[upper]
        vals = self.ff_vals[upper] * self.jacobi[rows] * self.jacobi[cols]
        flat = (u + rows - cols) * self.n_free + cols
        ab = np.bincount(flat, weights=vals, minlength=(u + 1) * self.n_free)
        return ab.reshape(u + 1, self.n_free)

    def hessian(self) -> sp.csc_matrix:
        """The free-free matrix (one axis), sparse, in the scaled knot values."""
        h = sp.coo_matrix((self.ff_vals, (self.ff_rows, self.ff_cols)), shape=(self.n_free, self.n_free))
        return h.tocsc()

    def block_preconditioner(self) -> sp.csc_matrix:
        """``S``, block diagonal per knot, with ``S^T H S`` having identity diagonal blocks.

        ``S_j = L_j^-T`` for the Cholesky factor ``L_j`` of knot ``j``'s diagonal block: the
        derivatives of one knot are strongly coupled, and whitening them divides the
        condition number of the snap system by about five (ADMM converges faster).
        """
        b = self.basis.order - 1
        nb = self.n_free // b
        same = (self.ff_rows // b) == (self.ff_cols // b)
        flat = (self.ff_rows[same] // b) * b * b + (self.ff_rows[same] % b) * b + self.ff_cols[same] % b
        blocks = np.bincount(flat, weights=self.ff_vals[same], minlength=nb * b * b).reshape(nb, b, b)
        lower = np.linalg.cholesky(blocks)
        s_blocks = np.linalg.inv(lower).transpose(0, 2, 1)  # L^-T
        rows = (np.arange(nb)[:, None, None] * b + np.arange(b)[None, :, None]).repeat(b, axis=2)
        cols = (np.arange(nb)[:, None, None] * b + np.arange(b)[None, None, :]).repeat(b, axis=1)
        return sp.csc_matrix((s_blocks.ravel(), (rows.ravel(), cols.ravel())), shape=(self.n_free, self.n_free))


def build_system(waypoints: np.ndarray, durations: np.ndarray, order: int) -> SplineSystem:
    """Assemble the reduced problem: free knot derivatives 1..r-1 at interior knots.

    Args:
        waypoints: knot positions, m, shape (n+1, 3); validated by the caller.
        durations: piece durations, s, shape (n,), all > 0.
        order: minimised derivative r.
    """
    b = basis(order)
    r, nc = b.order, b.n_coef
    w = np.asarray(waypoints, dtype=float)
    t = np.asarray(durations, dtype=float)
    n = t.size
    t_ref = float(np.median(t))
    tau = np.empty(n + 1)
    tau[0], tau[-1] = t[0], t[-1]
    if n > 1:
        tau[1:-1] = np.sqrt(t[:-1] * t[1:])
    kk = np.arange(r)
    ratio = np.concatenate([(t / tau[:-1])[:, None] ** kk, (t / tau[1:])[:, None] ** kk], axis=1)
    weights = (t / t_ref) ** (1 - 2 * r)
    blocks = weights[:, None, None] * ratio[:, :, None] * b.m[None] * ratio[:, None, :]  # (n, 2r, 2r)

    n_knots = n + 1
    k_of = np.tile(kk, n_knots)
    j_of = np.repeat(np.arange(n_knots), r)
    free = (k_of >= 1) & (j_of > 0) & (j_of < n)
    free_index = np.full(n_knots * r, -1, dtype=np.int64)
    n_free = int(free.sum())
    free_index[free] = np.arange(n_free)

    fixed_values = np.zeros((n_knots, r, 3))
    fixed_values[:, 0, :] = w
    zfix = fixed_values.reshape(n_knots * r, 3)

    g = (np.arange(n) * r)[:, None] + np.arange(nc)[None, :]  # global value index, (n, 2r)
    gr = np.broadcast_to(g[:, :, None], blocks.shape).ravel()
    gc = np.broadcast_to(g[:, None, :], blocks.shape).ravel()
    vals = blocks.ravel()
    fr, fc = free_index[gr], free_index[gc]
    ff = (fr >= 0) & (fc >= 0)
    fp = (fr >= 0) & (fc < 0)
    rhs = np.zeros((n_free, 3))
    if n_free:
        contrib = -vals[fp, None] * zfix[gc[fp]]
        for a in range(3):
            rhs[:, a] = np.bincount(fr[fp], weights=contrib[:, a], minlength=n_free)
        diag = np.bincount(fr[ff & (fr == fc)], weights=vals[ff & (fr == fc)], minlength=n_free)
        jacobi = 1.0 / np.sqrt(diag)
    else:
        jacobi = np.zeros(0)
    return SplineSystem(basis=b, waypoints=w, durations=t, ratio=ratio, weights=weights, t_ref=t_ref,
                        free_index=free_index, n_free=n_free, ff_rows=fr[ff], ff_cols=fc[ff],
                        ff_vals=vals[ff], rhs=rhs, jacobi=jacobi, fixed_values=fixed_values)


#: Largest lower bound (max r_ii / min r_ii)^2 on the condition number of the equilibrated system
#: that :func:`solve_exact` solves. The bound underestimates by orders of magnitude where the times
#: of neighbouring pieces differ by orders (one nearly coincident waypoint pair): measured for
#: minimum snap through (0,0,1), (1,0,1), (1+h,0,1), (2,0,1), the bound is 5e8 at h = 1 um (a 4.38 s
#: trajectory, in line with 4.22-4.33 s for h = 1 cm-10 um) and 1.6e10 at h = 0.1 um, whose solution
#: is already wrong (23.6 s); the shipped mazes stay below 10.
MAX_CONDITION_BOUND = 1e9


def solve_exact(system: SplineSystem) -> np.ndarray:
    """The unconstrained minimiser: free knot values, shape (n_free, 3).

    A banded Cholesky solve (LAPACK pbtrf, pbtrs) of the Jacobi-equilibrated system, one
    factorisation for the three axes. The system is positive definite in exact arithmetic; in
    floating point it is refused as singular when the factorisation fails or when the lower bound
    (max r_ii / min r_ii)^2 of its condition number, from the factor's diagonal, reaches
    :data:`MAX_CONDITION_BOUND` (whether LAPACK's factorisation fails on such a matrix depends on
    the machine; a factorisation that succeeds solves nothing).

    Raises:
        TrajectoryError: the system is numerically singular (waypoints nearly coincide).
    """
    if system.n_free == 0:
        return np.zeros((0, 3))
    ab = system.banded_upper()
    d = system.jacobi
    try:
        factor = scipy.linalg.cholesky_banded(ab, lower=False, check_finite=False)
        pivots = np.abs(factor[-1])  # the diagonal of the upper factor R, A = R^T R
        if not (pivots.min() > 0 and (pivots.max() / pivots.min()) ** 2 < MAX_CONDITION_BOUND):
            raise np.linalg.LinAlgError("condition number beyond what double precision resolves")
    except np.linalg.LinAlgError:
        t = np.asarray(system.durations, dtype=float)
        raise TrajectoryError(f"the spline's system is numerically singular: its segment times run from "
                              f"{t.min():.3g} to {t.max():.3g} s; waypoints nearly coincide (closer than the "
                              "trajectory can resolve): remove one of each such pair") from None
    y = scipy.linalg.cho_solve_banded((factor, False), system.rhs * d[:, None], check_finite=False)
    return y * d[:, None]


def knot_values(system: SplineSystem, free_values: np.ndarray) -> np.ndarray:
    """All scaled knot values (fixed and free), shape (n+1, r, 3)."""
    z = system.fixed_values.copy().reshape(-1, 3)
    sel = system.free_index >= 0
    z[sel] = free_values[system.free_index[sel]]
    return z.reshape(system.fixed_values.shape)


def _piece_boundary_values(system: SplineSystem, z: np.ndarray) -> np.ndarray:
    """Normalised boundary values q of each piece, shape (n, 2r, 3)."""
    q = np.concatenate([z[:-1], z[1:]], axis=1)  # (n, 2r, 3)
    return q * system.ratio[:, :, None]


def coefficients(system: SplineSystem, z: np.ndarray) -> np.ndarray:
    """Local-time coefficients, ascending powers, of each piece, shape (n, 2r, 3), m/s^p."""
    q = _piece_boundary_values(system, z)
    c = np.einsum("pq,nqa->npa", system.basis.a_inv, q)
    powers = np.arange(system.basis.n_coef)
    return c / system.durations[:, None, None] ** powers[None, :, None]


def cost_and_gradient(system: SplineSystem, z: np.ndarray) -> tuple[float, np.ndarray]:
    """Physical cost ``sum integral |p^(r)|^2 dt`` and its gradient in the durations.

    With ``z`` the minimiser for these durations, the envelope theorem makes the gradient the
    partial derivative at fixed knot derivatives (positions and rest ends do not depend on
    the durations). Units: m^2 s^(1-2r) and m^2 s^(-2r).
    """
    q = _piece_boundary_values(system, z)
    t = system.durations
    r = system.basis.order
    quad = np.einsum("nia,ij,nja->n", q, system.basis.m, q)
    quad_dt = np.einsum("nia,ij,nja->n", q, system.basis.m_dt, q)
    cost = float(np.sum(t ** (1 - 2 * r) * quad))
    grad = t ** (-2 * r) * quad_dt
    return cost, grad


def control_point_rows(system: SplineSystem, pieces: np.ndarray) -> np.ndarray:
    """Weights of the interior Bezier control points of ``pieces`` on their 2r knot values.

    A polynomial piece lies in the convex hull of its Bernstein (Bezier) control points, so
    control points inside a convex region keep the whole piece, in continuous time, inside
    it. The end control points are the waypoints. Returns ``E`` of shape
    (len(pieces), 2r - 2, 2r): control point j of piece i is ``sum_b E[i, j-1, b] * value_b``.
    """
    nc = system.basis.n_coef
    deg = nc - 1
    to_bezier = np.array([[math.comb(j, i) / math.comb(deg, i) if i <= j else 0.0 for i in range(nc)]
                          for j in range(nc)])  # monomial (in s) -> Bernstein coefficients
    e = (to_bezier @ system.basis.a_inv)[1:-1]  # (2r-2, 2r) weights on q
    return e[None, :, :] * system.ratio[pieces][:, None, :]
