"""Segment time allocation for minimum-derivative trajectories.

Two allocations:

- :func:`heuristic_durations`: each segment's rest-to-rest time under a trapezoidal speed
  profile with acceleration limit ``accel`` (m/s^2) and speed limit ``max_speed`` (m/s):
  ``2 sqrt(L / a)`` for short segments, ``L / v + v / a`` for long ones.
- :func:`optimise_durations`: Mellinger and Kumar's (2011) allocation, minimising
  ``J(T) = C(T) + rho * sum(T)`` with ``C`` the minimum cost of the r-th derivative for
  durations ``T``; the gradient of ``C`` comes from the envelope theorem at the exact
  (banded) solution, and L-BFGS-B works on ``log T`` inside a bounded box.

Since ``C(k T) = k^(1-2r) C(T)``, the weight ``rho`` only sets the overall time scale; the
ratios between segments are what the optimisation decides. The generators then time-scale
the result so its peak acceleration equals their ``accel`` (and its peak speed stays under
``max_speed``), which is exact because acceleration scales as ``1/k^2`` under stretching by
``k``. Feasibility (thrust, tilt, body rates) is checked and optionally enforced afterwards.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
import scipy.optimize

from quadopt.errors import ParameterError, TrajectoryError
from quadopt.trajectories._spline_kernel import build_system, cost_and_gradient, knot_values, solve_exact

__all__ = ["trapezoid_time", "heuristic_durations", "optimise_durations", "AllocationResult", "segment_cost"]

logger = logging.getLogger(__name__)


def _check_positive(name: str, value: float) -> float:
    v = float(value)
    if not (np.isfinite(v) and v > 0):
        raise ParameterError(f"time allocation: {name} must be a positive finite number, got {value!r}")
    return v


def trapezoid_time(length: np.ndarray, accel: float, max_speed: float) -> np.ndarray:
    """Rest-to-rest time over ``length`` (m) with acceleration ``accel`` (m/s^2) and speed
    ``max_speed`` (m/s): ``2 sqrt(L / a)`` (triangle) or ``L / v + v / a`` (trapezoid), s."""
    a = _check_positive("accel", accel)
    v = _check_positive("max_speed", max_speed)
    length = np.asarray(length, dtype=float)
    return np.where(length <= v * v / a, 2.0 * np.sqrt(length / a), length / v + v / a)


def heuristic_durations(waypoints: np.ndarray, accel: float, max_speed: float) -> np.ndarray:
    """Rest-to-rest trapezoidal-profile time of each segment, s, shape (n,).

    Args:
        waypoints: m, shape (n+1, 3).
        accel: acceleration limit, m/s^2.
        max_speed: speed limit, m/s.
    """
    length = np.linalg.norm(np.diff(np.asarray(waypoints, dtype=float), axis=0), axis=1)
    return trapezoid_time(length, accel, max_speed)


def segment_cost(waypoints: np.ndarray, durations: np.ndarray, order: int) -> tuple[float, np.ndarray]:
    """Minimum of ``sum integral |d^r p/dt^r|^2 dt`` through ``waypoints`` (m, (n+1, 3)) for these
    ``durations`` (s) and derivative ``order`` r, and its gradient.

    Returns:
        cost (m^2 s^(1-2r)) and d cost / d durations (m^2 s^(-2r)), shape (n,).
    """
    system = build_system(waypoints, durations, order)
    z = knot_values(system, solve_exact(system))
    return cost_and_gradient(system, z)


@dataclass(frozen=True, slots=True)
class AllocationResult:
    """Outcome of :func:`optimise_durations`.

    Attributes:
        durations: optimised segment durations, s, shape (n,).
        objective_initial: ``J`` at the initial durations (``C + rho * sum T``).
        objective_final: ``J`` at the optimised durations.
        time_weight: rho used, m^2 s^(-2r).
        iterations: optimiser iterations.
        converged: True if the optimiser met its tolerance.
        message: the optimiser's message.
    """

    durations: np.ndarray
    objective_initial: float
    objective_final: float
    time_weight: float
    iterations: int
    converged: bool
    message: str


def optimise_durations(waypoints: np.ndarray, durations: np.ndarray, order: int,
                       time_weight: float | None = None, max_iterations: int = 200,
                       max_ratio: float = 20.0) -> AllocationResult:
    """Minimise ``C(T) + time_weight * sum(T)`` over segment durations T.

    Args:
        waypoints: m, shape (n+1, 3).
        durations: initial durations, s, shape (n,) (e.g. :func:`heuristic_durations`).
        order: minimised derivative r (4 snap, 3 jerk).
        time_weight: rho, m^2 s^(-2r); default ``(2r-1) C(T0) / sum(T0)``, which makes the
            initial total time stationary under uniform scaling, so only ratios move.
        max_iterations: L-BFGS-B iteration cap (bounded work, never a hang).
        max_ratio: each duration stays within ``[T0 / max_ratio, T0 * max_ratio]``.
    """
    w = np.asarray(waypoints, dtype=float)
    t0 = np.asarray(durations, dtype=float)
    c0, _ = segment_cost(w, t0, order)
    if time_weight is None:
        rho = (2 * order - 1) * c0 / float(t0.sum())
    else:
        rho = float(time_weight)
        if not (np.isfinite(rho) and rho > 0):
            raise ParameterError(f"time allocation: time_weight must be positive, got {time_weight!r}")
    j0 = c0 + rho * float(t0.sum())
    if j0 <= 0 or t0.size == 1:
        # One segment: only the overall scale is free; its optimum is analytic.
        if t0.size == 1 and c0 > 0:
            k = ((2 * order - 1) * c0 / (rho * t0[0])) ** (1.0 / (2 * order))
            t1 = t0 * k
            c1, _ = segment_cost(w, t1, order)
            return AllocationResult(t1, j0, c1 + rho * float(t1.sum()), rho, 0, True, "one segment: analytic")
        return AllocationResult(t0.copy(), j0, j0, rho, 0, True, "nothing to optimise")

    def objective(x: np.ndarray) -> tuple[float, np.ndarray]:
        t = t0 * np.exp(x)
        try:
            c, g = segment_cost(w, t, order)
        except TrajectoryError:  # a candidate whose system is too ill-conditioned to solve: not a step to take
            return math.inf, np.zeros_like(x)
        return (c + rho * t.sum()) / j0, (g + rho) * t / j0

    lim = np.log(max_ratio)
    res = scipy.optimize.minimize(objective, np.zeros(t0.size), jac=True, method="L-BFGS-B",
                                  bounds=[(-lim, lim)] * t0.size,
                                  options={"maxiter": int(max_iterations), "ftol": 1e-10, "gtol": 1e-7})
    t1 = t0 * np.exp(res.x)
    j1 = float(res.fun) * j0
    if not j1 < j0:  # never return worse than the start (nor a candidate that could not be solved)
        t1, j1 = t0.copy(), j0
    logger.debug("time allocation: J %.6g -> %.6g in %d iterations (%s)", j0, j1, res.nit, res.message)
    return AllocationResult(t1, j0, j1, rho, int(res.nit), bool(res.success), str(res.message))
