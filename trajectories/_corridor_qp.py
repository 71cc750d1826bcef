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

Every answer of the backend is verified (:func:`solve_qp`): on its active set (OSQP's polishing
rule) the reduced KKT system is solved exactly (sparse LU with iterative refinement), with
a few primal-dual active-set rounds should that point violate a row or give a negative
multiplier. A point passing these checks is the optimum (primal feasible within
:data:`FEASIBILITY_TOL_M`, multipliers non-negative, stationary and complementary by
construction) and is what :func:`solve_qp` returns, polished as OSQP's polishing would be
but checked. The backend's own answer is measured against it: farther than
:data:`POSITION_TOL_M` (a bound on the whole trajectory: by the convex-hull property no
point of a piece moves further than its Bezier control points), outside the rows, or
without a "solved" status, the outcome says ``refined``; when no KKT point is certified the
answer is rejected (``found`` false). The backend's status is thus advisory: a false "dual
infeasible" certificate or an "inaccurate" stop is refined, and a "solved" answer far from
the optimum is corrected. Whatever the backend prints on ``sys.stdout`` (OSQP 1.1 does,
whatever its verbosity) is routed to the log.
"""

from __future__ import annotations

import contextlib
import io
import logging
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import qpsolvers
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from quadopt.trajectories._spline_kernel import SplineSystem, control_point_rows

__all__ = ["QPOutcome", "solve_qp", "POSITION_TOL_M", "FEASIBILITY_TOL_M"]

logger = logging.getLogger(__name__)

#: OSQP settings of the corridor QP: variables are of order one (lengths over the length
#: scale), so 1e-4 is about 0.1 mm on the control points. No polishing: the verification's
#: active-set KKT solve does what polishing does, checked (and OSQP 1.1.3 prints "Polishing
#: not needed" on stdout whenever no row is active). The QP is feasible (the straight
#: segment at rest) and strictly convex, so an infeasibility certificate is never true.
OSQP_SETTINGS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 50_000, "polish": False,
                 "adaptive_rho_interval": 25, "eps_prim_inf": 1e-9, "eps_dual_inf": 1e-9}
#: Equality-only QP (the comparison with the exact solve). The Hessian is positive definite
#: and every row is inert (infinite bounds), so neither infeasibility can be true; OSQP's
#: default ``eps_dual_inf`` (1e-4) certified "dual infeasible" on well-posed problems with
#: centimetre segments, so both certificates get the smallest value OSQP accepts (it
#: refuses 0).
OSQP_SETTINGS_EQUALITY = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 50_000, "polish": False,
                          "eps_prim_inf": 1e-15, "eps_dual_inf": 1e-15}
#: Accepted distance of an answer from the verified optimum, m: a bound on the largest
#: displacement of any point of the trajectory (Bezier control points of every piece).
POSITION_TOL_M = 1e-6
#: Accepted violation of a corridor row, m (a control point outside its half-space); the
#: corridors keep a buffer of a quarter of the grid resolution, and the collision
#: verification has the last word anyway.
FEASIBILITY_TOL_M = 1e-6
#: Primal-dual active-set rounds of the verification before an answer is rejected.
REFINE_MAX_ROUNDS = 8


@dataclass(frozen=True, slots=True)
class QPOutcome:
    """Result of :func:`solve_qp`.

    Attributes:
        free_values: free knot values (scaled, as the kernel uses them), shape (n_free, 3);
            None when no verified solution was found.
        found: a verified solution (the certified KKT point; the backend's unverified answer
            with ``verify=False``).
        status: the backend's status text, with the verification's verdict appended when it
            refined or rejected the answer.
        iterations: solver iterations (0 if the backend does not report them).
        solve_time_s: wall time in the backend and the verification, s.
        refined: the backend's answer was not accurate (farther than POSITION_TOL_M from the
            optimum, outside a row by more than FEASIBILITY_TOL_M, or not "solved").
        deviation_m: bound on how far the backend's answer lies from the verified optimum,
            m (max over Bezier control points; NaN when not verified or not found).
        max_violation_m: largest violation of a corridor row by the returned values, m
            (0 without rows, NaN when not found).
    """

    free_values: np.ndarray | None
    found: bool
    status: str
    iterations: int
    solve_time_s: float
    refined: bool = False
    deviation_m: float = float("nan")
    max_violation_m: float = float("nan")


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


def _control_point_bound(system: SplineSystem, dz: np.ndarray) -> float:
    """Largest displacement, m, of a Bezier control point when the free knot values change by
    ``dz`` (n_free, 3): a bound on the displacement of every point of the trajectory."""
    if dz.size == 0:
        return 0.0
    zero = np.zeros_like(system.fixed_values).reshape(-1, 3)
    sel = system.free_index >= 0
    zero[sel] = dz[system.free_index[sel]]
    z = zero.reshape(system.fixed_values.shape)  # (n+1, r, 3), fixed values unchanged
    q = np.concatenate([z[:-1], z[1:]], axis=1)  # (n, 2r, 3), before the ratio (in the rows)
    e = control_point_rows(system, np.arange(system.n_pieces))  # (n, 2r-2, 2r)
    b = np.einsum("nmb,nba->nma", e, q)
    return float(np.max(np.linalg.norm(b, axis=2)))


class _KKT:
    """The QP ``min 1/2 x'Px + q'x  s.t.  G x <= h`` and exact solves on an active set."""

    def __init__(self, p: sp.csc_matrix, q: np.ndarray, g: sp.csc_matrix | None, h: np.ndarray | None):
        self.p, self.q = p, q
        self.g = g if g is not None else sp.csc_matrix((0, q.size))
        self.h = h if h is not None else np.zeros(0)

    def solve(self, active: np.ndarray, step_bound: Callable[[np.ndarray], float],
              tol: float) -> tuple[np.ndarray, np.ndarray, bool]:
        """x and the multipliers of ``active`` rows with those rows as equalities, and
        whether the solve converged: its last refinement step moved the trajectory by at
        most ``tol`` (``step_bound`` measures a step of x).

        A sparse LU of the KKT matrix, regularised by ``-delta I`` in the multiplier block
        (dependent active rows), and iterative refinement against the exact matrix.
        """
        n, ga = self.q.size, self.g[active]
        m = ga.shape[0]
        exact = sp.bmat([[self.p, ga.T], [ga, None]], format="csc") if m else self.p
        delta = 1e-12 * max(1.0, float(abs(self.p).max()))
        reg = (exact - sp.block_diag([sp.csc_matrix((n, n)), delta * sp.eye(m)], format="csc")) if m else exact
        lu = sp.linalg.splu(reg.tocsc())
        rhs = np.concatenate([-self.q, self.h[active]])
        sol = lu.solve(rhs)
        converged = False
        for _ in range(10):
            step = lu.solve(rhs - exact @ sol)
            if not np.all(np.isfinite(step)):
                break
            sol = sol + step
            if step_bound(step[:n]) <= tol:
                converged = True
                break
        return sol[:n], sol[n:], converged

    def violation(self, x: np.ndarray) -> np.ndarray:
        """``G x - h``, positive where a row is violated."""
        return self.g @ x - self.h


def _verify(kkt: _KKT, x0: np.ndarray, y0: np.ndarray | None, tol_feasible: float,
            step_bound: Callable[[np.ndarray], float]) -> tuple[np.ndarray | None, str]:
    """The KKT point of ``kkt`` from the guess ``(x0, y0)``, or None and why not.

    Starts from OSQP's polishing rule (a row is active when its slack is below its
    multiplier), then drops rows with negative multipliers and adds violated ones, for at
    most :data:`REFINE_MAX_ROUNDS` rounds. ``tol_feasible`` is the accepted row violation
    in the QP's units; multipliers may be negative by 1e-9 of the gradient's scale; the
    linear solve must converge: its last refinement step moves the trajectory by at most a
    tenth of :data:`POSITION_TOL_M` (``step_bound``, m; rounding alone leaves steps of a few
    1e-8 m with duration ratios near 190, a few 1e-9 m near 20).
    """
    m = kkt.h.size
    y = np.zeros(m) if y0 is None or np.shape(y0) != (m,) or not np.all(np.isfinite(y0)) else np.maximum(y0, 0.0)
    active = np.flatnonzero(-kkt.violation(x0) < np.maximum(y, tol_feasible))
    tol_mult = 1e-9 * max(1.0, float(np.max(np.abs(kkt.q))))
    why = "no rounds"
    for _ in range(REFINE_MAX_ROUNDS):
        try:
            x, lam, converged = kkt.solve(active, step_bound, 0.1 * POSITION_TOL_M)
        except RuntimeError as exc:  # singular KKT matrix
            return None, f"KKT system singular ({exc})"
        if not converged or not np.all(np.isfinite(x)) or not np.all(np.isfinite(lam)):
            return None, "the KKT solve did not converge to a tenth of the position tolerance"
        viol = kkt.violation(x)
        negative = lam < -tol_mult
        violated = np.flatnonzero(viol > tol_feasible)
        if not negative.any() and violated.size == 0:
            return x, "certified"
        why = (f"{int(negative.sum())} negative multipliers, {violated.size} violated rows "
               f"after {REFINE_MAX_ROUNDS} active-set rounds")
        active = np.union1d(active[~negative], violated)
    return None, why


def solve_qp(system: SplineSystem, pieces: np.ndarray, normals: np.ndarray, offsets: np.ndarray,
             solver: str, time_limit: float | None = None, warm_start: np.ndarray | None = None,
             settings: Mapping[str, Any] | None = None, verify: bool = True) -> QPOutcome:
    """Minimise the spline cost with ``normals[j] . p(t) <= offsets[j]`` on the whole of piece
    ``pieces[j]`` (through its Bezier control points; no rows: the equality-only QP).

    The answer is verified (module docstring): the certified KKT point of its active set is
    returned; the backend's answer counts as accurate when within :data:`POSITION_TOL_M`
    (1 micrometre, anywhere on the trajectory) of it and within :data:`FEASIBILITY_TOL_M`
    of every row, else the outcome is ``refined``; with no certified KKT point the answer
    is rejected (``found`` false).

    Args:
        system: the assembled spline problem.
        pieces: piece of each half-space, shape (R,).
        normals: half-space normals, shape (R, 3).
        offsets: half-space offsets, m, shape (R,).
        solver: qpsolvers backend name.
        time_limit: backend wall-time limit, s (OSQP only).
        warm_start: free knot values to start from (a previous solution of the same system).
        settings: OSQP settings replacing the module's (benchmarks, tests).
        verify: False returns the backend's answer unverified (benchmarks: the raw solver).
    """
    nf = system.n_free
    if nf == 0:
        return QPOutcome(np.zeros((0, 3)), True, "no free variables", 0, 0.0, deviation_m=0.0, max_violation_m=0.0)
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
        kwargs = dict(OSQP_SETTINGS if g is not None else OSQP_SETTINGS_EQUALITY)
        kwargs.update(settings or {})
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
    chatter = io.StringIO()
    try:
        with warnings.catch_warnings(), contextlib.redirect_stdout(chatter):
            # qpsolvers warns on a failed solve (we report a status); OSQP writes to sys.stdout
            # whatever its verbosity, which would corrupt a caller's stdout (``--json``)
            warnings.simplefilter("ignore")
            sol = qpsolvers.solve_problem(problem, solver=solver, initvals=init, **kwargs)
    except Exception as exc:  # a backend error is an infeasible outcome, not a crash
        logger.warning("corridor QP: backend %s failed: %s", solver, exc)
        return QPOutcome(None, False, f"{type(exc).__name__}: {exc}", 0, time.perf_counter() - t0)
    finally:
        if chatter.getvalue().strip():
            logger.debug("corridor QP: %s printed: %s", solver, " | ".join(chatter.getvalue().strip().splitlines()))
    info = sol.extras.get("info") if isinstance(sol.extras, dict) else None
    iters = int(getattr(info, "iter", 0) or 0)
    status = str(getattr(info, "status", "solved" if sol.found else "failed"))
    raw = None if sol.x is None else np.asarray(sol.x, dtype=float)
    if raw is None or raw.shape != q.shape or not np.all(np.isfinite(raw)):
        return QPOutcome(None, False, status, iters, time.perf_counter() - t0)

    def values(x: np.ndarray) -> np.ndarray:
        return length_scale * (s1 @ x.reshape(3, nf).T)

    kkt = _KKT(p, q, g, h)
    if not verify:
        if not sol.found:
            return QPOutcome(None, False, status, iters, time.perf_counter() - t0)
        viol = float(max(np.max(kkt.violation(raw), initial=0.0), 0.0)) * length_scale
        return QPOutcome(values(raw), True, status, iters, time.perf_counter() - t0, max_violation_m=viol)
    tol_feasible = FEASIBILITY_TOL_M / length_scale
    best, verdict = _verify(kkt, raw, None if g is None else sol.z, tol_feasible,
                            lambda dx: _control_point_bound(system, values(dx)))
    elapsed = time.perf_counter() - t0
    if best is None:
        logger.info("corridor QP: %s answer (%s) rejected: %s", solver, status, verdict)
        return QPOutcome(None, False, f"{status}; rejected by the verification: {verdict}", iters, elapsed)
    deviation = _control_point_bound(system, values(raw - best))
    raw_violation = float(max(np.max(kkt.violation(raw), initial=0.0), 0.0)) * length_scale
    viol = float(max(np.max(kkt.violation(best), initial=0.0), 0.0)) * length_scale
    refined = not (sol.found and deviation <= POSITION_TOL_M and raw_violation <= FEASIBILITY_TOL_M)
    if refined:
        logger.debug("corridor QP: %s answer (%s) was %.3g m from the optimum and %.3g m outside its rows; "
                    "replaced by the exact KKT solution of its active set", solver, status, deviation, raw_violation)
        status = (f"{status}; refined (the answer was {deviation:.3g} m from the optimum, "
                  f"{raw_violation:.3g} m outside its rows)")
    return QPOutcome(values(best), True, status, iters, elapsed, refined=refined, deviation_m=deviation,
                     max_violation_m=viol)
