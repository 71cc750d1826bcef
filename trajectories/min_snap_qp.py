"""Minimum snap and minimum jerk trajectories (Mellinger and Kumar 2011), collision-safe.

One code for both: the derivative order ``r`` is a parameter (snap 4 with 7th-order pieces,
jerk 3 with 5th-order pieces; degree ``2r - 1``, the natural spline degree).

Pipeline of :meth:`MinimumSnap.generate`:

1. Time allocation (:mod:`quadopt.trajectories.time_allocation`): trapezoidal heuristic, or that
   refined by Mellinger and Kumar's gradient on the segment times (``times="optimised"``).
2. Solve. Pieces share the physical derivatives 0..r-1 at each knot (continuity up to
   derivative 3 for snap, 2 for jerk, by construction), the waypoints are met exactly and the
   ends are at rest (zero derivatives 1..r-1). With no inequality constraint this is the
   natural spline, continuous up to derivative ``2r - 2`` (6 for snap, 4 for jerk), found by
   an exact banded Cholesky solve (the fast path). Inequality constraints (corridors) go to a
   sparse QP through qpsolvers (OSQP by default, any installed backend by name). Every QP
   answer is verified (:mod:`quadopt.trajectories._corridor_qp`): the exact KKT solution of its
   active set replaces it (within 1 micrometre of the optimum anywhere on the trajectory,
   corridor rows held within 1 micrometre), and the pieces must meet the waypoints within
   1 micrometre; an answer that cannot be certified is status INFEASIBLE (or, for a
   corridor QP, the fallback to repair), never a silently wrong trajectory.
3. Collision safety, with a grid: the pieces are verified with the exact occupancy test at
   fine arc-length sampling (:mod:`quadopt.trajectories.collision`). ``collision="repair"`` inserts
   the midpoint of each colliding piece's straight segment as a waypoint and re-solves
   (Richter, Bry and Roy 2013) with the exact solve; ``"corridor"`` instead confines each
   colliding piece to a collision-free convex corridor around its segment
   (:mod:`quadopt.trajectories.corridor`) through QP inequalities on its Bezier control points,
   which holds the whole piece in continuous time (convex-hull property), and splits a
   piece only if the verification still finds it colliding; ``"none"`` only verifies. The
   straight segments must themselves be collision-free (checked first: the planner's
   pruned segments are), so inserted midpoints are free and corridors exist; rounds,
   inserted waypoints and wall time are bounded, and when the budget runs out the status
   is COLLISION, never a hang.
4. Time scaling (geometry unchanged): the trajectory is stretched or compressed so that its
   peak acceleration equals ``accel`` (exact: acceleration scales as ``1/k^2``), unless
   ``max_speed`` binds first. ``accel`` is thus the acceleration limit of the allocation.
5. Feasibility (:mod:`quadopt.flatness`): thrust, tilt and body-rate limits of the Crazyflie;
   violations are reported, and with ``enforce_feasibility`` removed by stretching time
   (``result.time_scale > 1``).
"""

from __future__ import annotations

import enum
import logging
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import qpsolvers

from quadopt.errors import ParameterError, TrajectoryError
from quadopt.flatness import FeasibilityLimits
from quadopt.generation import REPORT_ACCEL_M_S2, GenerationResult, GenerationStatus, TimeAllocation, check_waypoints
from quadopt.occupancy import OccupancyGrid
from quadopt.plugin import ParamSpec, PluginSpec
from quadopt.trajectories._common import check_vehicle_args, check_yaw, failed, finish_feasibility, with_yaw
from quadopt.trajectories._corridor_qp import POSITION_TOL_M, solve_qp
from quadopt.trajectories._spline_kernel import build_system, coefficients, knot_values, solve_exact
from quadopt.trajectories.collision import colliding_pieces, default_step, polyline_collision_message, warm_up
from quadopt.trajectories.corridor import safe_corridors
from quadopt.trajectories.time_allocation import heuristic_durations, optimise_durations, trapezoid_time
from quadopt.trajectory import Trajectory
from quadopt.vehicle import VehicleParams

__all__ = ["MinimumSnap", "MinimumJerk", "MinimumDerivative", "fixed_time_coefficients", "waypoint_miss",
           "CollisionHandling"]

logger = logging.getLogger(__name__)


class CollisionHandling(enum.StrEnum):
    """What a minimum-derivative generator does with a grid (its ``collision`` parameter)."""

    CORRIDOR = "corridor"
    """Confine colliding pieces to convex corridors (QP inequalities), then split if needed."""
    REPAIR = "repair"
    """Insert the midpoint of each colliding piece's segment and re-solve."""
    NONE = "none"
    """Only verify: a colliding trajectory is status COLLISION."""


def _params() -> tuple[ParamSpec, ...]:
    return (
        ParamSpec("accel", REPORT_ACCEL_M_S2, 1e-3, 1e3,
                  description="acceleration limit, m/s^2: the trajectory is time-scaled so its peak "
                              "|acceleration| equals it (the report's 1.5)"),
        ParamSpec("times", TimeAllocation.HEURISTIC, choices=tuple(TimeAllocation),
                  description="segment time allocation: trapezoid heuristic, or optimised "
                              "(cost + weight * total time, Mellinger-Kumar gradient)"),
        ParamSpec("max_speed", 10.0, 1e-3, 1e3,
                  description="speed limit of the allocation, m/s (peak speed stays below it)"),
        ParamSpec("collision", CollisionHandling.CORRIDOR, choices=tuple(CollisionHandling),
                  description="with a grid: corridor (QP corridor constraints on colliding pieces, "
                              "then midpoints), repair (insert midpoints) or none (verify only)"),
        ParamSpec("solver", "osqp", choices=tuple(qpsolvers.available_solvers),
                  description="qpsolvers backend of the constrained QP"),
        ParamSpec("fast_path", True,
                  description="exact banded solve when no inequality is active (False: always the QP)"),
        ParamSpec("max_iterations", 40, 1, 10_000,
                  description="collision rounds (solve, verify, repair) before giving up"),
        ParamSpec("max_repairs", 2000, 0, 10_000_000, description="waypoints repair may insert"),
        ParamSpec("time_limit", 10.0, 1e-3, 1e5, description="wall-time budget of collision handling, s"),
        ParamSpec("check_feasibility", True,
                  description="report thrust, tilt and body-rate violations (quadopt.flatness)"),
        ParamSpec("enforce_feasibility", False,
                  description="stretch time until the feasibility limits hold"),
    )


class MinimumDerivative:
    """Minimum-derivative spline generator; subclasses fix ``order`` and ``spec``.

    Args:
        vehicle: model for the feasibility check (default Crazyflie 2.0); not a plugin parameter.
        limits: feasibility limits (default :class:`~quadopt.flatness.FeasibilityLimits`).
        **params: the parameters of ``spec`` (``quadopt trajectories`` lists them, with ranges):
            accel, times, max_speed, collision, solver, fast_path, max_iterations, max_repairs,
            time_limit, check_feasibility, enforce_feasibility.
    """

    spec: ClassVar[PluginSpec]
    order: ClassVar[int]

    def __init__(self, *, vehicle: VehicleParams | None = None, limits: FeasibilityLimits | None = None,
                 **params: Any):
        self.params = self.spec.bind(params)
        check_vehicle_args(self.spec.name, vehicle, limits)
        self.vehicle = vehicle
        self.limits = limits

    # ------------------------------------------------------------------ public
    def generate(self, waypoints: np.ndarray, grid: OccupancyGrid | None = None,
                 yaw: float = 0.0) -> GenerationResult:
        """A trajectory through ``waypoints`` (n, 3), m, at constant ``yaw`` (rad), resting at both ends.

        With ``grid`` it stays outside the inflated obstacles (verified), else the status
        says why not. Raises TrajectoryError on malformed waypoints or yaw.
        """
        if grid is not None:
            warm_up(grid)
        t_start = time.perf_counter()
        name = self.spec.name
        w = check_waypoints(waypoints)
        yaw = check_yaw(yaw, name)

        def fail(status: GenerationStatus, message: str, iterations: int = 0, repairs: int = 0) -> GenerationResult:
            return failed(name, t_start, status, message, iterations, repairs)

        bad = None if grid is None else polyline_collision_message(grid, w)
        if bad is not None:
            return fail(GenerationStatus.COLLISION, f"{bad}: waypoints must be joined by collision-free segments")
        durations = heuristic_durations(w, self.params.accel, self.params.max_speed)
        candidates = [durations]
        iterations = 0
        if self.params.times is TimeAllocation.OPTIMISED:
            # Collision handling bends the curve and the acceleration limit stretches it after the
            # allocation; solve the heuristic timing too and keep the faster result, so the
            # optimised allocation is never slower than the heuristic one.
            alloc = optimise_durations(w, durations, self.order)
            candidates.insert(0, alloc.durations)
            iterations = alloc.iterations
        best = None
        for cand in candidates:
            out = self._solve_safe(w, cand, grid, t_start)
            iterations += out.iterations
            if out.status is not GenerationStatus.SUCCESS:
                if best is None and cand is candidates[-1]:
                    return fail(out.status, out.message, iterations, out.repairs)
                continue
            raw = Trajectory.from_local_coefficients(out.durations, with_yaw(out.coeffs, yaw),
                                                     waypoints=out.waypoints, name=name)
            peak_acc = raw.peak_norm(2)
            k = max(np.sqrt(peak_acc / self.params.accel), raw.peak_norm(1) / self.params.max_speed)
            if best is None or raw.duration * k < best[0].duration * best[1]:
                best = (raw, k, peak_acc, out)
        raw, k, peak_acc, out = best
        traj = raw.time_scaled(k)
        done = finish_feasibility(traj, name, self.params.check_feasibility, self.params.enforce_feasibility,
                                  self.vehicle, self.limits)
        msg = (f"{traj.n_segments} pieces through {w.shape[0]} waypoints"
               + (f" (+{out.repairs} inserted)" if out.repairs else "")
               + f", {done.trajectory.duration:.3f} s, peak acceleration "
                 f"{peak_acc / k**2 / done.time_scale**2:.3f} m/s^2"
               + ("" if grid is None else ", collision-free (verified)") + out.message
               + (f"; feasibility: {'; '.join(done.violations)}" if done.violations else ""))
        return GenerationResult(GenerationStatus.SUCCESS, msg, name, done.trajectory,
                                time.perf_counter() - t_start, iterations=iterations, n_repairs=out.repairs,
                                feasibility_violations=done.violations, time_scale=done.time_scale)

    # ------------------------------------------------------------------ internals
    def _solve(self, w: np.ndarray, durations: np.ndarray, constrained: np.ndarray,
               grid: OccupancyGrid | None, deadline: float,
               warm: np.ndarray | None) -> tuple[np.ndarray | None, np.ndarray | None, int, str]:
        """Coefficients (n, 2r, 3) and free knot values for fixed times; the QP when any
        piece is constrained (warm-started from ``warm``, free values of the same system)."""
        system = build_system(w, durations, self.order)
        if self.params.fast_path and not constrained.any():
            z_free = solve_exact(system)
            return coefficients(system, knot_values(system, z_free)), z_free, 1, "exact"
        pieces = np.flatnonzero(constrained)
        rows_piece, normals, offsets = np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
        if pieces.size:
            res = float(np.max(grid.resolution))
            length = np.linalg.norm(w[pieces + 1] - w[pieces], axis=1)
            cor = safe_corridors(grid, w[pieces], w[pieces + 1], leash=np.maximum(0.5 * length, 2.0 * res),
                                 buffer=0.25 * float(np.min(grid.resolution)))
            rows_piece, normals, offsets = pieces[cor.owner], cor.normals, cor.offsets
        qp = solve_qp(system, rows_piece, normals, offsets, self.params.solver,
                      time_limit=max(deadline - time.perf_counter(), 1e-3), warm_start=warm)
        if not qp.found:
            return None, None, qp.iterations, qp.status
        coeffs = coefficients(system, knot_values(system, qp.free_values))
        miss, at = waypoint_miss(coeffs, durations, w)
        if not miss <= POSITION_TOL_M:
            return None, None, qp.iterations, (f"{qp.status}; rejected: the pieces miss waypoint {at} by {miss:.3g} m "
                                               f"(tolerance {POSITION_TOL_M:g} m)")
        return coeffs, qp.free_values, qp.iterations, qp.status

    def _solve_safe(self, w: np.ndarray, durations: np.ndarray, grid: OccupancyGrid | None,
                    t_start: float) -> _Outcome:
        """Solve, verify against ``grid`` and repair until collision-free or out of budget."""
        deadline = t_start + self.params.time_limit
        constrained = np.zeros(durations.size, dtype=bool)
        iterations = repairs = 0
        mode = self.params.collision
        note = ""
        step = None if grid is None else default_step(grid)
        warm = None

        def failed(status: GenerationStatus, message: str) -> _Outcome:
            return _Outcome(status, message, iterations=iterations, repairs=repairs)

        for round_ in range(self.params.max_iterations):
            coeffs, warm, its, status = self._solve(w, durations, constrained, grid, deadline, warm)
            iterations += its
            if coeffs is None:
                if grid is None or mode is not CollisionHandling.CORRIDOR:
                    return failed(GenerationStatus.INFEASIBLE,
                                  f"QP solver {self.params.solver} found no verified solution ({status})")
                # the corridor QP is always feasible (rest at the waypoints), so this is the
                # solver giving up: fall back to repair by midpoints with the exact solve
                # (the result's message says so when it is the one kept: a log at INFO)
                logger.info("%s: corridor QP (%s) failed (%s); falling back to repair",
                            self.spec.name, self.params.solver, status)
                note = f"; corridor QP failed ({status}), repaired by midpoints instead"
                mode = CollisionHandling.REPAIR
                constrained[:] = False
                continue
            if grid is None:
                return _Outcome(GenerationStatus.SUCCESS, note, coeffs, durations, w, iterations, repairs)
            traj = Trajectory.from_local_coefficients(durations, with_yaw(coeffs, 0.0))
            bad = colliding_pieces(traj, grid, step)
            if bad.size == 0:
                return _Outcome(GenerationStatus.SUCCESS, note, coeffs, durations, w, iterations, repairs)
            if mode is CollisionHandling.NONE:
                return failed(GenerationStatus.COLLISION,
                              f"{bad.size} pieces touch inflated obstacles (first: piece {int(bad[0])}); "
                              f"collision handling is off (collision='none')")
            if mode is CollisionHandling.CORRIDOR:
                split = bad[constrained[bad]]  # constrained and still colliding
                constrained[bad] = True
            else:
                split = bad
            if split.size:
                if repairs + split.size > self.params.max_repairs:
                    return failed(GenerationStatus.COLLISION,
                                  f"{bad.size} pieces still collide after inserting {repairs} waypoints "
                                  f"(max_repairs={self.params.max_repairs})")
                w, durations, constrained = _split(w, durations, constrained, split, self.params.accel,
                                                   self.params.max_speed)
                repairs += int(split.size)
                warm = None  # a different system
            logger.debug("%s: round %d: %d colliding pieces, %d split", self.spec.name, round_, bad.size, split.size)
            if time.perf_counter() > deadline:
                return failed(GenerationStatus.COLLISION,
                              f"collision handling exceeded its time limit of {self.params.time_limit:g} s "
                              f"with {bad.size} pieces still colliding")
        return failed(GenerationStatus.COLLISION,
                      f"pieces still collide after {self.params.max_iterations} rounds ({repairs} waypoints inserted)")


@dataclass(frozen=True, eq=False)
class _Outcome:
    """What the solve-verify-repair loop produced (internal)."""

    status: GenerationStatus
    message: str
    coeffs: np.ndarray | None = None
    durations: np.ndarray | None = None
    waypoints: np.ndarray | None = None
    iterations: int = 0
    repairs: int = 0


def fixed_time_coefficients(waypoints: np.ndarray, durations: np.ndarray, order: int = 4,
                            method: str = "exact", solver: str = "osqp") -> np.ndarray:
    """Minimum-derivative spline through ``waypoints`` with fixed ``durations``, rest at the ends.

    Args:
        waypoints: m, shape (n+1, 3) (validated by the caller, e.g. check_waypoints).
        durations: piece durations, s, shape (n,), all > 0.
        order: minimised derivative r (4 snap, 3 jerk); pieces of degree 2r - 1.
        method: ``"exact"`` (banded Cholesky) or ``"qp"`` (the equality-only sparse QP
            through qpsolvers, for comparison).
        solver: qpsolvers backend for ``"qp"``.
    Returns:
        local-time coefficients, ascending powers, shape (n, 2r, 3).
    Raises:
        ParameterError: unknown method. TrajectoryError: the QP solver failed.
    """
    system = build_system(waypoints, durations, order)
    if method == "exact":
        return coefficients(system, knot_values(system, solve_exact(system)))
    if method != "qp":
        raise ParameterError(f"fixed_time_coefficients: method must be 'exact' or 'qp', got {method!r}")
    qp = solve_qp(system, np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0), solver)
    if not qp.found:
        raise TrajectoryError(f"fixed_time_coefficients: QP solver {solver} failed ({qp.status})")
    coeffs = coefficients(system, knot_values(system, qp.free_values))
    miss, at = waypoint_miss(coeffs, durations, waypoints)
    if not miss <= POSITION_TOL_M:
        raise TrajectoryError(f"fixed_time_coefficients: the QP solution misses waypoint {at} by {miss:.3g} m "
                              f"(tolerance {POSITION_TOL_M:g} m)")
    return coeffs


def waypoint_miss(coeffs: np.ndarray, durations: np.ndarray, waypoints: np.ndarray) -> tuple[float, int]:
    """Largest distance, m, between a waypoint and the piece ends meeting there, and its index.

    Args:
        coeffs: local-time coefficients, ascending powers, shape (n, k+1, 3).
        durations: piece durations, s, shape (n,).
        waypoints: m, shape (n+1, 3).
    Returns:
        (distance, waypoint index); NaN distance when a coefficient is not finite.
    """
    c = np.asarray(coeffs, dtype=float)
    t = np.asarray(durations, dtype=float)
    ends = np.einsum("npa,np->na", c, t[:, None] ** np.arange(c.shape[1])[None, :])
    err = np.concatenate([np.linalg.norm(c[:, 0] - waypoints[:-1], axis=1), [0.0]])
    err[1:] = np.maximum(err[1:], np.linalg.norm(ends - waypoints[1:], axis=1))
    if not np.all(np.isfinite(err)):
        return float("nan"), int(np.argmax(~np.isfinite(err)))
    i = int(np.argmax(err))
    return float(err[i]), i


def _split(w: np.ndarray, durations: np.ndarray, constrained: np.ndarray, pieces: np.ndarray,
           accel: float, max_speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Insert the midpoint of each segment in ``pieces``; each half gets the parent's time times
    the heuristic's ratio for half the length (slower near the repair: sqrt(L) timing)."""
    mids = 0.5 * (w[pieces] + w[pieces + 1])
    length = np.linalg.norm(w[pieces + 1] - w[pieces], axis=1)
    ratio = trapezoid_time(0.5 * length, accel, max_speed) / trapezoid_time(length, accel, max_speed)
    child = durations[pieces] * ratio
    new_w = np.insert(w, pieces + 1, mids, axis=0)
    new_t = durations.astype(float).copy()
    new_t[pieces] = child
    new_t = np.insert(new_t, pieces + 1, child)
    new_c = np.insert(constrained, pieces + 1, constrained[pieces])
    return new_w, new_t, new_c


class MinimumSnap(MinimumDerivative):
    """Minimum snap (r = 4): 7th-order pieces, C3 by construction, C6 when unconstrained."""

    order: ClassVar[int] = 4
    spec: ClassVar[PluginSpec] = PluginSpec(
        name="minsnap",
        description="minimum snap (Mellinger-Kumar 2011): 7th-order pieces, exact banded solve or "
                    "sparse QP (qpsolvers), collision repair or corridors, accel-limited timing",
        params=_params(),
        capabilities=frozenset({"deterministic", "continuous-acceleration", "continuous-jerk",
                                "collision-safe", "optimised-times"}),
    )


class MinimumJerk(MinimumDerivative):
    """Minimum jerk (r = 3): 5th-order pieces, C2 by construction, C4 when unconstrained."""

    order: ClassVar[int] = 3
    spec: ClassVar[PluginSpec] = PluginSpec(
        name="minjerk",
        description="minimum jerk: the minimum-snap code with derivative order 3 (5th-order pieces)",
        params=_params(),
        capabilities=frozenset({"deterministic", "continuous-acceleration", "collision-safe",
                                "optimised-times"}),
    )
