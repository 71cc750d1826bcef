"""The report's baseline "bang-bang" trajectory (section 3.2), with the physics made exact.

Each straight segment of length ``L`` and unit direction ``u`` is flown from rest to rest in
``T = sqrt(4 L / a)``: acceleration ``+a u`` for ``T/2``, then ``-a u`` for ``T/2``. So
``p(t) = w_i + u a t^2 / 2`` on the first half and, with ``tau = t - T/2``,
``p = w_i + u (L/2 + (a T/2) tau - a tau^2 / 2)`` on the second (the report's equations
have typos in the switching condition and the second-half formulas). Position and velocity
are continuous, the acceleration jumps at every switch, and the vehicle stops at every
waypoint. The output is the core :class:`~quadopt.trajectory.Trajectory` with two quadratic
pieces per segment. The path is exactly the polyline of the waypoints, so with a grid the
exact segment test is the whole collision check.
"""

from __future__ import annotations

import logging
import time
from typing import Any, ClassVar

import numpy as np

from quadopt.flatness import FeasibilityLimits
from quadopt.generation import REPORT_ACCEL_M_S2, GenerationResult, GenerationStatus, TimeAllocation, check_waypoints
from quadopt.occupancy import OccupancyGrid
from quadopt.plugin import ParamSpec, PluginSpec
from quadopt.trajectories._common import check_vehicle_args, check_yaw, failed, finish_feasibility
from quadopt.trajectories.collision import polyline_collision_message, warm_up
from quadopt.trajectory import Trajectory
from quadopt.vehicle import VehicleParams

__all__ = ["BangBang", "bangbang_coefficients"]

logger = logging.getLogger(__name__)


def bangbang_coefficients(waypoints: np.ndarray, accel: float, yaw: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Piece durations (s, shape (2n,)) and local coefficients (shape (2n, 3, 4)) of bang-bang.

    Args:
        waypoints: validated waypoints, m, shape (n+1, 3).
        accel: nominal acceleration a, m/s^2.
        yaw: constant yaw, rad.
    """
    w = np.asarray(waypoints, dtype=float)
    seg = np.diff(w, axis=0)
    length = np.linalg.norm(seg, axis=1)
    u = seg / length[:, None]
    half = 0.5 * np.sqrt(4.0 * length / accel)
    n = length.size
    c = np.zeros((2 * n, 3, 4))
    c[0::2, 0, :3] = w[:-1]
    c[0::2, 2, :3] = 0.5 * accel * u
    c[1::2, 0, :3] = w[:-1] + 0.5 * length[:, None] * u
    c[1::2, 1, :3] = accel * half[:, None] * u
    c[1::2, 2, :3] = -0.5 * accel * u
    c[:, 0, 3] = yaw
    return np.repeat(half, 2), c


class BangBang:
    """Constant +a then -a along each segment, rest at every waypoint (the report's baseline).

    Args:
        vehicle, limits: feasibility model and limits (constructor-only, not plugin parameters).
        **params: the parameters of ``spec`` (``quadopt trajectories`` lists them): ``accel``,
            the nominal acceleration a in m/s^2; ``times``: both allocations give bang-bang's own
            timing ``sqrt(4 L / a)``, which already is the time-optimal rest-to-rest motion of each
            segment under ``|a| <= accel`` (so a study can sweep ``times`` over every generator);
            ``check_feasibility``
            and ``enforce_feasibility`` (stretch time until the limits hold: the effective
            acceleration becomes ``a / k^2``).
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="bangbang",
        description="the report's baseline: +a then -a along each straight segment, rest at every waypoint",
        params=(
            ParamSpec("accel", REPORT_ACCEL_M_S2, 1e-3, 1e3,
                      description="nominal acceleration a, m/s^2 (segment time sqrt(4 L / a))"),
            ParamSpec("times", TimeAllocation.HEURISTIC, choices=tuple(TimeAllocation),
                      description="both give sqrt(4 L / a), already the time-optimal rest-to-rest timing "
                                  "of each segment under the acceleration"),
            ParamSpec("check_feasibility", True,
                      description="report thrust, tilt and body-rate violations (quadopt.flatness)"),
            ParamSpec("enforce_feasibility", False, description="stretch time until the feasibility limits hold"),
        ),
        capabilities=frozenset({"deterministic", "collision-safe", "rest-at-waypoints"}),
    )

    def __init__(self, *, vehicle: VehicleParams | None = None, limits: FeasibilityLimits | None = None,
                 **params: Any):
        self.params = self.spec.bind(params)
        check_vehicle_args("bangbang", vehicle, limits)
        self.vehicle = vehicle
        self.limits = limits

    def generate(self, waypoints: np.ndarray, grid: OccupancyGrid | None = None,
                 yaw: float = 0.0) -> GenerationResult:
        """Bang-bang through ``waypoints`` (n, 3), m, at constant ``yaw`` (rad).

        With ``grid``, the waypoints' polyline (which is the path) is tested exactly; a
        colliding segment gives status COLLISION. Raises TrajectoryError on malformed input.
        """
        if grid is not None:
            warm_up(grid)
        t0 = time.perf_counter()
        p = self.params
        w = check_waypoints(waypoints)
        yaw = check_yaw(yaw, "bangbang")
        bad = None if grid is None else polyline_collision_message(grid, w)
        if bad is not None:  # bang-bang flies the polyline itself
            return failed("bangbang", t0, GenerationStatus.COLLISION, bad)
        durations, coeffs = bangbang_coefficients(w, p.accel, yaw)
        traj = Trajectory.from_local_coefficients(durations, coeffs, waypoints=w, name="bangbang")
        done = finish_feasibility(traj, "bangbang", p.check_feasibility, p.enforce_feasibility,
                                  self.vehicle, self.limits)
        msg = (f"{w.shape[0] - 1} segments, {done.trajectory.duration:.3f} s at "
               f"{p.accel / done.time_scale**2:.3f} m/s^2"
               + ("" if grid is None else ", collision-free (exact)")
               + (f"; feasibility: {'; '.join(done.violations)}" if done.violations else ""))
        return GenerationResult(GenerationStatus.SUCCESS, msg, "bangbang", done.trajectory, time.perf_counter() - t0,
                                feasibility_violations=done.violations, time_scale=done.time_scale)
