"""The sparse QP of minimum-derivative splines with corridor inequalities, via qpsolvers.

Variables are the free knot derivatives of the three axes (see :mod:`quadopt.trajectories._spline_kernel`),
whitened per knot (:meth:`~quadopt.trajectories._spline_kernel.SplineSystem.block_preconditioner`)
and divided by a length scale, so that they are of order one and the Hessian has identity
diagonal blocks. Waypoints and
rest ends are not variables, so they hold exactly whatever the solver tolerance. Each
constrained piece keeps its Bezier control points inside its convex corridor
(:mod:`quadopt.trajectories.corridor`), hence the whole piece in continuous time (convex-hull
property): one-sided rows ``n . b_j <= c``, the ``G x <= h`` form of qpsolvers (two-sided
rows would have to be stacked, which stalls OSQP's ADMM).
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass

import numpy as np
import qpsolvers
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from quadopt.trajectories._spline_kernel import SplineSystem, control_point_rows

__all__ = ["QPOutcome", "solve_qp"]

logger = logging.getLogger(__name__)

#: OSQP settings of the corridor QP: variables are of order one (lengths over the length
#: scale), so 1e-4 is about 0.1 mm on the control points, inside the corridors' buffers;
#: polishing usually makes the active constraints exact, and the verification decides anyway.
OSQP_SETTINGS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 50_000, "polish": True,
                 "adaptive_rho_interval": 25, "eps_prim_inf": 1e-9, "eps_dual_inf": 1e-9}
#: Equality-only QP (the comparison with the exact solve): converges in tens of iterations.
OSQP_SETTINGS_EQUALITY = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 50_000, "polish": False}


@dataclass(frozen=True, slots=True)
class QPOutcome:
    """Result of :func:`solve_qp`.

    Attributes:
        free_values: free knot values (scaled, as the kernel uses them), shape (n_free, 3);
            None when the solver failed.
        found: the solver reported a solution.
        status: the solver's status text.
        iterations: solver iterations (0 if the backend does not report them).
        solve_time_s: wall time in the backend, s.
    """

    free_values: np.ndarray | None
    found: bool
    status: str
    iterations: int
    solve_time_s: float


def _halfspace_rows(system: SplineSystem, pieces: np.ndarray, normals: np.ndarray,
                    offsets: np.ndarray) -> tuple[sp.csr_matrix, np.ndarray]:
    """Rows ``G z <= h`` on the free knot values of the three axes (axis-major columns):
    ``normals[j] . b <= offsets[j]`` for every interior Bezier control point ``b`` of piece
    ``pieces[j]``."""
    r, nc = system.basis.order, system.basis.n_coef
    nf = system.n_free
    e = control_point_rows(system, pieces)  # (R, M, 2r)
    g = (pieces * r)[:, None] + np.arange(nc)[None, :]  # global knot-value index (R, 2r)
    fidx = system.free_index[g]
    zfix = system.fixed_values.reshape(-1, 3)[g]  # (R, 2r, 3), zero where free
    k, m = e.shape[0], e.shape[1]
    const = np.einsum("kmb,kba,ka->km", e, zfix, normals)  # n . b_fixed
    h = (offsets[:, None] - const).ravel()
    row = np.arange(k * m).reshape(k, m)
    rr = np.broadcast_to(row[:, :, None, None], (k, m, nc, 3))
    ff = np.broadcast_to(fidx[:, None, :, None], (k, m, nc, 3))
    ax = np.broadcast_to(np.arange(3)[None, None, None, :], (k, m, nc, 3))
    val = np.broadcast_to(e[:, :, :, None] * normals[:, None, None, :], (k, m, nc, 3))
    keep = ff >= 0
    gmat = sp.csr_matrix((val[keep], (rr[keep], ax[keep] * nf + ff[keep])), shape=(k * m, 3 * nf))
    return gmat, h


def _unprecondition(s1: sp.csc_matrix, z: np.ndarray) -> np.ndarray:
    """x with ``s1 @ x = z`` per axis (s1 block upper triangular), axis-major flat."""
    x = sp.linalg.spsolve_triangular(s1.tocsr(), z, lower=False)
    return np.asarray(x).T.ravel()


def solve_qp(system: SplineSystem, pieces: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
             solver: str, time_limit: float | None = None, warm_start: np.ndarray | None = None) -> QPOutcome:
    """Minimise the spline cost with ``normals[j] . p(t) <= offsets[j]`` on the whole of piece
    ``pieces[j]`` (through its Bezier control points; no rows: the equality-only QP).

    Args:
        system: the assembled spline problem.
        pieces: piece of each half-space, shape (R,).
        normals: half-space normals, shape (R, 3).
        offsets: half-space offsets, m, shape (R,).
        solver: qpsolvers backend name.
        time_limit: backend wall-time limit, s (OSQP only).
        warm_start: free knot values to start from (a previous solution of the same system).
    """
    nf = system.n_free
    if nf == 0:
        return QPOutcome(np.zeros((0, 3)), True, "no free variables", 0, 0.0)
    length_scale = max(float(np.median(np.linalg.norm(np.diff(system.waypoints, axis=0), axis=1))), 1e-9)
    # variables x: z = length_scale * S x per axis, S the block preconditioner (unit blocks)
    s1 = system.block_preconditioner()
    p1 = (s1.T @ system.hessian() @ s1).tocsc()
    p1 = 0.5 * (p1 + p1.T)
    p = sp.block_diag([p1, p1, p1], format="csc") * 2.0
    q = (-2.0 * (s1.T @ system.rhs) / length_scale).T.ravel()
    g = h = None
    if pieces.size:
        gz, hz = _halfspace_rows(system, np.asarray(pieces), np.asarray(normals, float), np.asarray(offsets, float))
        g = (gz @ sp.block_diag([s1, s1, s1], format="csc")).tocsc()
        h = hz / length_scale
    kwargs = {}
    if solver == "osqp":
        # no rows: nothing to polish (and OSQP would say so on stdout)
        kwargs = dict(OSQP_SETTINGS if g is not None else OSQP_SETTINGS_EQUALITY)
        if time_limit is not None:
            kwargs["time_limit"] = max(float(time_limit), 1e-3)
    lb = ub = None
    if g is None:
        # OSQP 1.x does not converge with zero constraint rows; infinite bounds are inert rows
        lb, ub = np.full(q.size, -np.inf), np.full(q.size, np.inf)
    problem = qpsolvers.Problem(p, q, g, h, lb=lb, ub=ub)
    init = None
    if warm_start is not None and warm_start.shape == (nf, 3):
        init = _unprecondition(s1, warm_start / length_scale)
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # qpsolvers warns on a failed solve; we report a status
        try:
            sol = qpsolvers.solve_problem(problem, solver=solver, initvals=init, **kwargs)
        except Exception as exc:  # a backend error is an infeasible outcome, not a crash
            logger.warning("corridor QP: backend %s failed: %s", solver, exc)
            return QPOutcome(None, False, f"{type(exc).__name__}: {exc}", 0, time.perf_counter() - t0)
    elapsed = time.perf_counter() - t0
    info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
    iters = int(getattr(info, "iter", 0) or 0)
    status = str(getattr(info, "status", "solved" if sol.found else "failed"))
    if not sol.found or sol.x is None or not np.all(np.isfinite(sol.x)):
        return QPOutcome(None, False, status, iters, elapsed)
    x = np.asarray(sol.x).reshape(3, nf).T
    return QPOutcome(length_scale * (s1 @ x), True, status, iters, elapsed)
