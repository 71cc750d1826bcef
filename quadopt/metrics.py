"""Flight metrics: step-response characteristics, tracking errors and a mission's metrics.

Functions take arrays ``(t, y)`` (or result objects) and thresholds as arguments and return
frozen dataclasses; a metric that is undefined (no crossing, a zero mean, no flight) is NaN,
as in python-control's ``step_info``. Crossing times are linearly interpolated between samples.
:class:`MissionMetrics` is the one place a mission's metrics are computed
(:func:`mission_metrics`); ``quadopt fly --json``, :func:`quadopt.fly` and the studies read it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

import numpy as np

from quadopt.errors import ParameterError, as_floats, expect_number, expect_type

if TYPE_CHECKING:
    from quadopt.generation import GenerationResult
    from quadopt.planning import PlanResult
    from quadopt.sim import Flight
    from quadopt.trajectory import Trajectory
    from quadopt.world import World

__all__ = ["StepInfo", "step_info", "first_crossing", "TrackingErrors", "tracking_errors", "MissionMetrics",
           "mission_metrics", "trajectory_peaks", "flight_clearance",
           "METRIC_KEYS"]


@dataclass(frozen=True, slots=True)
class StepInfo:
    """Characteristics of a step response.

    Attributes:
        rise_time_s: time from 10 % to 90 % of the way from the initial to the final value, s.
        settling_time_s: time after the step when the response last enters and stays within
            the settling band around the final value, s.
        overshoot_pct: peak beyond the final value, in % of the step size (0 if none).
        peak_time_s: time of the peak, s after the step.
        final_value: mean response over the steady-state window.
        steady_state_error_m: reference minus final value (signed).
        steady_state_error_pct: ``steady_state_error_m`` in % of the step size.
    """

    rise_time_s: float
    settling_time_s: float
    overshoot_pct: float
    peak_time_s: float
    final_value: float
    steady_state_error_m: float
    steady_state_error_pct: float


def first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float:
    """Interpolated first time (s) the normalised response ``s`` (rising towards 1) reaches ``level``, NaN if never."""
    above = np.flatnonzero(s >= level)
    if above.size == 0:
        return float("nan")
    i = int(above[0])
    if i == 0:
        return float(t[0])
    return float(t[i - 1] + (level - s[i - 1]) * (t[i] - t[i - 1]) / (s[i] - s[i - 1]))


def step_info(t: np.ndarray, y: np.ndarray, reference: float, initial: float | None = None,
              t_step: float | None = None, settling_band: float = 0.02,
              rise_limits: tuple[float, float] = (0.1, 0.9), steady_window_s: float = 1.0) -> StepInfo:
    """Step-response characteristics of ``y(t)`` for a step to ``reference``.

    As python-control's ``step_info``, rise and settling are measured against the final
    value (the mean over the last ``steady_window_s`` seconds), so a steady offset does not
    distort them; overshoot and steady-state error are in % of the commanded step size.

    Args:
        t: sample times, s, (N,).
        y: response along the step axis, (N,).
        reference: commanded final value.
        initial: value before the step (default: ``y[0]``).
        t_step: time of the step, s (default: ``t[0]``).
        settling_band: half-width of the settling band, fraction of the step size.
        rise_limits: fractions of the step between which the rise time is measured.
        steady_window_s: length of the final window that defines the final value, s.
    """
    t = as_floats(t, "step_info: t")
    y = as_floats(y, "step_info: y")
    expect_number(reference, "step_info: reference")
    if t.ndim != 1 or t.shape != y.shape or t.size < 2:
        raise ParameterError(f"step_info: t and y must be 1-D of equal length >= 2, got {t.shape} and {y.shape}")
    t_step = float(t[0]) if t_step is None else float(t_step)
    after = t >= t_step
    t, y = t[after] - t_step, y[after]
    y0 = float(y[0]) if initial is None else float(initial)
    size = float(reference) - y0
    if size == 0 or t.size < 2:
        nan = float("nan")
        return StepInfo(nan, nan, nan, nan, nan, nan, nan)
    window = t >= t[-1] - steady_window_s
    final = float(y[window].mean())
    s = (y - y0) / (final - y0) if final != y0 else np.full_like(y, np.nan)
    rise = first_crossing(t, s, rise_limits[1]) - first_crossing(t, s, rise_limits[0])
    outside = np.flatnonzero(np.abs(y - final) > settling_band * abs(size))
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == t.size - 1:
        settling = float("nan")
    else:
        settling = float(t[outside[-1] + 1])
    signed = (y - y0) / size
    k = int(np.argmax(signed))
    overshoot = max(0.0, (float(signed[k]) - (final - y0) / size) * 100.0)
    err = float(reference) - final
    return StepInfo(rise_time_s=float(rise), settling_time_s=settling, overshoot_pct=overshoot,
                    peak_time_s=float(t[k]), final_value=final, steady_state_error_m=err,
                    steady_state_error_pct=100.0 * err / abs(size))


@dataclass(frozen=True, slots=True)
class TrackingErrors:
    """Tracking errors of a flight against a reference (or of one flight against another).

    Attributes:
        position_rmse_m: root-mean-square 3-D position error, m.
        max_position_error_m: largest 3-D position error, m.
        mae_m: per-axis mean absolute position error, m, (3,).
        mae_pct: per-axis mean absolute position error in % of the mean absolute reference
            value on that axis (the report's Table 1), (3,).
        velocity_rmse_m_s: root-mean-square 3-D velocity error, m/s.
        velocity_mae_m_s: per-axis mean absolute velocity error, m/s, (3,).
        velocity_mae_pct: per-axis mean absolute velocity error in % of the mean absolute
            reference speed on that axis, (3,).
    """

    position_rmse_m: float
    max_position_error_m: float
    mae_m: np.ndarray
    mae_pct: np.ndarray
    velocity_rmse_m_s: float
    velocity_mae_m_s: np.ndarray
    velocity_mae_pct: np.ndarray


def _pct(err: np.ndarray, ref: np.ndarray) -> np.ndarray:
    scale = np.abs(ref).mean(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(scale > 0, 100.0 * err / scale, np.nan)


def tracking_errors(position: np.ndarray, ref_position: np.ndarray, velocity: np.ndarray | None = None,
                    ref_velocity: np.ndarray | None = None) -> TrackingErrors:
    """Tracking errors of ``position`` (N, 3), m, against ``ref_position`` (N, 3), m, and of
    ``velocity`` (N, 3), m/s, against ``ref_velocity`` (N, 3), m/s, when both are given.

    Samples should be uniform in time (the simulator logs at the position-loop rate).
    """
    p = as_floats(position, "tracking_errors: position")
    r = as_floats(ref_position, "tracking_errors: ref_position")
    if p.shape != r.shape or p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ParameterError(f"tracking_errors: positions must both have shape (N, 3), got {p.shape} and {r.shape}")
    e = p - r
    norm = np.linalg.norm(e, axis=1)
    mae = np.abs(e).mean(axis=0)
    nan3 = np.full(3, np.nan)
    if velocity is not None and ref_velocity is not None:
        v = as_floats(velocity, "tracking_errors: velocity")
        rv = as_floats(ref_velocity, "tracking_errors: ref_velocity")
        if v.shape != p.shape or rv.shape != p.shape:
            raise ParameterError(f"tracking_errors: velocities must have shape {p.shape}, got {v.shape} and {rv.shape}")
        ev = v - rv
        v_rmse = float(np.sqrt((ev**2).sum(axis=1).mean()))
        v_mae = np.abs(ev).mean(axis=0)
        v_pct = _pct(v_mae, rv)
    else:
        v_rmse, v_mae, v_pct = float("nan"), nan3, nan3
    return TrackingErrors(position_rmse_m=float(np.sqrt((norm**2).mean())), max_position_error_m=float(norm.max()),
                          mae_m=mae, mae_pct=_pct(mae, r), velocity_rmse_m_s=v_rmse, velocity_mae_m_s=v_mae,
                          velocity_mae_pct=v_pct)


_NAN = float("nan")
#: The words ending the warning of a flight that came inside its planning margin
#: (:attr:`quadopt.pipeline.FlyResult.warnings`; study reports list those runs by them).
INSIDE_MARGIN = "safety margin"
_AXES = ("x", "y", "z")


@dataclass(frozen=True, slots=True)
class MissionMetrics:
    """The metrics of one mission (plan, trajectory, flight), computed once by :func:`mission_metrics`.

    The JSON keys of ``quadopt fly --json`` and of study records are these field names
    (:data:`METRIC_KEYS`); per-axis arrays become ``{"x", "y", "z"}`` objects. NaN where undefined
    (no flight, no trajectory). The tracking errors are over the whole logged flight after any
    pre-roll: the trajectory, then the hover of :attr:`~quadopt.sim.SimConfig.settle_time_s` at its
    end (up to the collision or divergence of a flight that failed).

    Attributes:
        reached_goal: the flight completed and ended within the goal tolerance.
        collided: the flight hit an obstacle or left the bounds.
        goal_error_m: distance from the final position to the goal, m.
        flight_time_s: duration of the trajectory, s.
        min_clearance_m: smallest signed distance from the flown path (its logged positions and, for
            a collision, the impact point) to an un-inflated obstacle or bound, m; at most 0 for a
            collision (:func:`flight_clearance`).
        position_rmse_m: root-mean-square 3-D position error against the reference, m.
        max_position_error_m: largest 3-D position error, m.
        max_horizontal_error_m: largest x-y position error, m.
        max_vertical_error_m: largest |z| error, m.
        mean_z_error_m: mean signed z error (flown minus reference), m; negative when the vehicle sags.
        mae_m: per-axis mean absolute position error, m, (3,).
        mae_pct: per-axis mean absolute position error in % of the mean absolute reference (Table 1), (3,).
        velocity_mae_pct: per-axis mean absolute velocity error in % of the mean absolute reference speed, (3,).
        peak_acceleration_m_s2: largest |acceleration| of the trajectory, m/s^2.
        peak_speed_m_s: largest speed of the trajectory, m/s.
        path_length_m: length of the planner's dense path, m.
        pruned_length_m: length of the waypoint polyline, m.
        flown_length_m: length of the flown path, m.
        n_waypoints: waypoints after pruning.
        n_segments: trajectory pieces.
        planning_time_s: planner time, s.
        expansions: nodes the planner expanded (grid search), or None.
        trajectory_time_s: generation time, s.
        n_repairs: waypoints the generator inserted to repair collisions.
        time_scale: factor by which the generator stretched time to meet the limits (1: none).
        sim_wall_time_s: wall time of the simulation, s.
        controller_solve_time_median_s: median wall time of a controller call, s (Python-path
            controllers such as ``mpc``; NaN for compiled ones).
        controller_solve_time_p99_s: its 99th percentile, s.
    """

    reached_goal: bool = False
    collided: bool = False
    goal_error_m: float = _NAN
    flight_time_s: float = _NAN
    min_clearance_m: float = _NAN
    position_rmse_m: float = _NAN
    max_position_error_m: float = _NAN
    max_horizontal_error_m: float = _NAN
    max_vertical_error_m: float = _NAN
    mean_z_error_m: float = _NAN
    mae_m: np.ndarray = field(default_factory=lambda: np.full(3, _NAN))
    mae_pct: np.ndarray = field(default_factory=lambda: np.full(3, _NAN))
    velocity_mae_pct: np.ndarray = field(default_factory=lambda: np.full(3, _NAN))
    peak_acceleration_m_s2: float = _NAN
    peak_speed_m_s: float = _NAN
    path_length_m: float = _NAN
    pruned_length_m: float = _NAN
    flown_length_m: float = _NAN
    n_waypoints: int = 0
    n_segments: int = 0
    planning_time_s: float = _NAN
    expansions: int | None = None
    trajectory_time_s: float = _NAN
    n_repairs: int = 0
    time_scale: float = _NAN
    sim_wall_time_s: float = _NAN
    controller_solve_time_median_s: float = _NAN
    controller_solve_time_p99_s: float = _NAN

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able mapping (per-axis arrays as ``{"x", "y", "z"}``; NaN stays NaN)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = dict(zip(_AXES, (float(x) for x in v))) if isinstance(v, np.ndarray) else v
        return out


#: Every metric's JSON key, in order: the public interface of ``quadopt fly --json`` and study records.
METRIC_KEYS: tuple[str, ...] = tuple(f.name for f in fields(MissionMetrics))


def trajectory_peaks(traj: Trajectory) -> tuple[float, float]:
    """Peak speed (m/s) and peak acceleration (m/s^2) of ``traj`` (:meth:`Trajectory.peak_norm`)."""
    return traj.peak_norm(1), traj.peak_norm(2)


def flight_clearance(flight: Flight, world: World) -> float:
    """Smallest signed distance from ``flight``'s path to ``world``'s un-inflated obstacles and bounds, m:
    over its logged positions and, for a collision, its impact point (at most 0: the point is on the
    surface the colliding step met, or inside when the step began inside); NaN without a position."""
    c = float(world.clearance(flight.position).min()) if flight.position.size else math.nan
    if flight.impact_position is not None:
        c = min(float(world.clearance(flight.impact_position)), 0.0, *([c] if math.isfinite(c) else []))
    return c + 0.0  # not -0.0


def mission_metrics(plan: PlanResult, generation: GenerationResult | None, flight: Flight | None,
                    world: World, goal: np.ndarray, goal_tolerance_m: float,
                    peaks: tuple[float, float] | None = None) -> MissionMetrics:
    """The metrics of a mission from its stages' results.

    Args:
        plan: the planner's result, pruned.
        generation: the generator's result (None when planning failed).
        flight: the simulated flight (None when there was no trajectory).
        world: the world flown (clearance is measured to its un-inflated boxes and bounds).
        goal: the goal, m, (3,).
        goal_tolerance_m: the flight reaches the goal when it completes within this distance, m.
        peaks: :func:`trajectory_peaks` of the generation's trajectory when already known
            (missions flying one trajectory share them); computed when None.
    """
    from quadopt.generation import GenerationResult
    from quadopt.planning import PlanResult
    from quadopt.sim import Flight, FlightStatus
    from quadopt.world import World

    expect_type(plan, PlanResult, "mission_metrics: plan")
    expect_type(generation, (GenerationResult, type(None)), "mission_metrics: generation")
    expect_type(flight, (Flight, type(None)), "mission_metrics: flight")
    expect_type(world, World, "mission_metrics: world")
    expect_number(goal_tolerance_m, "mission_metrics: goal_tolerance_m")
    if not (math.isfinite(goal_tolerance_m) and goal_tolerance_m > 0):
        raise ParameterError(f"mission_metrics: goal_tolerance_m must be a positive distance (m), got "
                             f"{goal_tolerance_m!r}")
    waypoints = plan.waypoints if plan.waypoints is not None else np.zeros((0, 3))
    base: dict[str, Any] = dict(path_length_m=plan.path_length_m, pruned_length_m=plan.pruned_length_m,
                                n_waypoints=int(waypoints.shape[0]), planning_time_s=plan.planning_time_s,
                                expansions=plan.expansions)
    traj = generation.trajectory if generation is not None else None
    if generation is not None:
        base.update(trajectory_time_s=generation.generation_time_s, n_repairs=generation.n_repairs,
                    time_scale=generation.time_scale)
    if traj is not None:
        speed, acceleration = peaks if peaks is not None else trajectory_peaks(traj)
        base.update(flight_time_s=traj.duration, peak_acceleration_m_s2=acceleration, peak_speed_m_s=speed,
                    n_segments=traj.n_segments)
    if flight is None:
        return MissionMetrics(**base)
    if flight.t.size == 0:  # it ended before the mission began (a collision in the pre-roll hover)
        return MissionMetrics(**base, collided=flight.status is FlightStatus.COLLISION,
                              min_clearance_m=flight_clearance(flight, world))
    tr = tracking_errors(flight.position, flight.ref_position, flight.velocity, flight.ref_velocity)
    e = flight.position - flight.ref_position
    goal_error = float(np.linalg.norm(flight.position[-1] - np.asarray(goal, dtype=float)))
    steps = flight.controller_step_time_s
    med = p99 = _NAN
    if steps is not None and steps.size:
        med, p99 = float(np.median(steps)), float(np.percentile(steps, 99))
    return MissionMetrics(
        **base, reached_goal=bool(flight.success and goal_error <= goal_tolerance_m),
        collided=flight.status is FlightStatus.COLLISION, goal_error_m=goal_error,
        min_clearance_m=flight_clearance(flight, world),
        position_rmse_m=tr.position_rmse_m, max_position_error_m=tr.max_position_error_m,
        max_horizontal_error_m=float(np.linalg.norm(e[:, :2], axis=1).max()),
        max_vertical_error_m=float(np.abs(e[:, 2]).max()), mean_z_error_m=float(e[:, 2].mean()),
        mae_m=tr.mae_m, mae_pct=tr.mae_pct, velocity_mae_pct=tr.velocity_mae_pct,
        flown_length_m=float(np.linalg.norm(np.diff(flight.position, axis=0), axis=1).sum()),
        sim_wall_time_s=flight.sim_wall_time_s, controller_solve_time_median_s=med,
        controller_solve_time_p99_s=p99)
