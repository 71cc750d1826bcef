"""Time-optimal trajectories with CasADi and IPOPT: as fast as thrust, tilt and body rates allow.

:class:`TimeOptimal` (plugin ``timeopt``) minimises the flight time through the waypoints:

1. Initial guess and fallback: minimum snap (:class:`~quadopt.trajectories.min_snap_qp.MinimumSnap`,
   optimised times, corridor collision handling, verified collision-free) at the acceleration
   where it just meets the flatness limits (an unbounded ``accel`` time-scaled back until
   :mod:`quadopt.flatness` is satisfied), or at ``accel`` when that is given. Its knots (the
   waypoints, plus any minimum snap inserted) are the knots here, and a result that is not faster
   than it is replaced by it, so timeopt is never slower than minimum snap.
2. The NLP (:mod:`quadopt.trajectories._timeopt_nlp`): degree-7 pieces in Hermite form with free
   durations, free velocity, acceleration and jerk at every interior knot and free positions at
   knots inside a segment; waypoints exact, rest (zero velocity, acceleration and jerk) at both
   ends, so the curve is continuous up to jerk by construction and exports to the Crazyflie
   (degree <= 7). Minimise ``T + smoothing * T_ms * J / J_ms`` (``J`` the integral of |snap|^2;
   ``T_ms``, ``J_ms`` minimum snap's; a regulariser that makes the optimum unique and the flight
   trackable) subject to: the Bezier control points of every piece inside the safe convex corridor
   of its segment (:func:`~quadopt.trajectories.corridor.safe_corridors` with minimum snap's leash
   and buffer; convex hull: the whole piece), and at ``samples_per_piece`` samples of every piece
   thrust at most ``thrust_fraction`` of the maximum, thrust inside the tilt cone (and upright,
   ``f_z >= 0.2 g``), roll-pitch rate ``|f x j| / |f|^2`` within ``min(rate, yaw rate x
   cos(tilt))`` (which bounds the body yaw rate at constant yaw too), ``|a| <= accel`` if given;
   sampled limits tightened by ``margin``. Two stages: one piece a segment (small: tens of IPOPT
   iterations), then the first and last segments cut into ``end_pieces`` (a single rest-to-rest
   piece has no freedom to ramp) and inner ones into ``pieces_per_segment``, re-solved from the
   first stage's solution cut exactly. Corridor half-spaces form an active set (those the start
   comes near, plus any the solution leaves, re-solved).
3. Verification: the exact collision check of minimum snap
   (:func:`~quadopt.trajectories.collision.colliding_pieces`) and :func:`~quadopt.flatness.check_feasibility`
   every millisecond; a violation left between the NLP's samples is removed by the smallest time
   stretch (:func:`~quadopt.flatness.feasibility_time_scale`, reported as ``time_scale``). A failed
   solve or verification returns the minimum-snap guess with the reason in the message
   (``fallback=True``) or the status INFEASIBLE (``fallback=False``); hover beyond the thrust
   limit and limits the stretched guess cannot meet are INFEASIBLE, a straight segment through an
   obstacle (no corridor) is COLLISION.

IPOPT runs under the wall-time budget ``time_limit`` (an iteration callback stops it); the NLPs are
built once per size and cached, and ``generation_time_s`` excludes that one-time build (the
message gives it). Everything is deterministic: fixed initialisation, no randomness, IPOPT with
MUMPS (within the time limit).

:func:`point_mass_lower_bound` is the yardstick: the minimum time of a point mass through the
same waypoints and corridors with its acceleration in the same convex set.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from quadopt.errors import TrajectoryError
from quadopt.flatness import FeasibilityLimits, check_feasibility, feasibility_time_scale
from quadopt.generation import GenerationResult, GenerationStatus, TimeAllocation, check_waypoints
from quadopt.occupancy import OccupancyGrid
from quadopt.plugin import ParamSpec, PluginSpec
from quadopt.resources import check_memory
from quadopt.trajectories import _timeopt_nlp as nlp
from quadopt.trajectories._common import check_vehicle_args, check_yaw, failed, with_yaw
from quadopt.trajectories.collision import colliding_pieces, polyline_collision_message, warm_up
from quadopt.trajectories.corridor import safe_corridors
from quadopt.trajectories.min_snap_qp import CollisionHandling, MinimumSnap
from quadopt.trajectory import Trajectory
from quadopt.vehicle import VehicleParams, crazyflie2

__all__ = ["TimeOptimal", "LowerBound", "point_mass_lower_bound", "waypoint_times", "nlp_limits",
           "segment_corridors"]

logger = logging.getLogger(__name__)

#: Smallest vertical thrust component the NLP allows, in units of g (keeps the vehicle upright
#: and the attitude defined; not a flatness limit, so the point-mass bound does not impose it).
MIN_THRUST_G = 0.2
#: Largest tilt the NLP's cone uses, rad (a cone needs tilt < 90 deg; limits above are capped).
MAX_CONE_TILT_RAD = math.radians(85.0)
#: The NLP keeps the control points this far inside every corridor plane, m (IPOPT's tolerance
#: would otherwise let them sit a hair outside, and the leash box can lie on the free bounds).
CORRIDOR_EPS_M = 1e-4
#: Corridor half-spaces the NLP gets: those the start's control points come within this of, m,
#: starting from minimum snap and refining a time-optimal solution (the rest are checked on the
#: solution and added if it leaves them).
ACTIVE_SLACK_M = (0.5, 0.15)
#: Rounds of adding corridor half-spaces before a stage gives up.
MAX_ROUNDS = 4
#: IPOPT iterations of the refined stage: it starts from a feasible, nearly optimal point (the
#: first stage's solution cut exactly) and gains about 1 % late in its iterations, if at all.
REFINE_ITERATIONS = 150
#: Sample spacing of the feasibility verification, s (and both sides of every breakpoint).
VERIFY_DT_S = 1e-3
#: Memory of the NLP per constraint sample (a piece's samples_per_piece), bytes: measured peaks of
#: 1.22 GB through 300 waypoints and 3.57 GB through 1000 (8 samples a piece, about 0.2 GB of it the
#: process), about 4.2e5 per sample, rounded up.
NLP_BYTES_PER_SAMPLE = 450_000
#: IPOPT statuses whose iterate is taken as a solution (then verified).
_SOLVED = {"Solve_Succeeded", "Solved_To_Acceptable_Level"}
#: Statuses where IPOPT stopped early; the iterate is used if it verifies.
_STOPPED = {"User_Requested_Stop", "Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded",
            "Maximum_WallTime_Exceeded"}
_NO_ACCEL_BOUND = 1e3  # minimum snap's accel when timeopt has none: the flatness stretch decides


def nlp_limits(vehicle: VehicleParams, limits: FeasibilityLimits, accel: float | None,
               margin: float = 0.0) -> nlp.Limits:
    """The NLPs' limits: the flatness limits of ``limits`` for ``vehicle`` and the optional
    ``accel`` bound (m/s^2), each tightened by the fraction ``margin``."""
    k = 1.0 - margin
    return nlp.Limits(thrust_accel=k * limits.thrust_fraction * vehicle.max_thrust / vehicle.mass,
                      tan_tilt=math.tan(min(k * limits.max_tilt_rad, MAX_CONE_TILT_RAD)),
                      body_rate=k * limits.max_body_rate_rad_s, yaw_rate=k * limits.max_yaw_rate_rad_s,
                      accel=math.inf if accel is None else k * accel,
                      min_thrust_accel=MIN_THRUST_G * vehicle.gravity, gravity=vehicle.gravity)


def segment_corridors(grid: OccupancyGrid, waypoints: np.ndarray, pad_to: int = 4,
                      inset: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Minimum snap's safe corridor of every segment, padded to a common number of rows.

    Args:
        grid: inflated obstacles and free bounds.
        waypoints: m, shape (n+1, 3), joined by collision-free segments.
        pad_to: the row count is rounded up to a multiple of this (fewer NLP sizes to build).
        inset: each half-space is moved inwards by this much, m, or by half the segment's own
            clearance from it when that is smaller (the segment stays strictly inside).
    Returns:
        normals (n, R, 3) and offsets (n, R), m; padding rows are ``0 . x <= 1``.
    """
    w = np.asarray(waypoints, dtype=float)
    length = np.linalg.norm(np.diff(w, axis=0), axis=1)
    res = float(np.max(grid.resolution))
    cor = safe_corridors(grid, w[:-1], w[1:], leash=np.maximum(0.5 * length, 2.0 * res),
                         buffer=0.25 * float(np.min(grid.resolution)))
    n = length.size
    counts = np.bincount(cor.owner, minlength=n)
    rows = int(-(-counts.max() // pad_to) * pad_to)
    normals = np.zeros((n, rows, 3))
    offsets = np.ones((n, rows))
    order = np.argsort(cor.owner, kind="stable")
    slot = np.arange(order.size) - np.repeat(np.cumsum(counts) - counts, counts)
    normals[cor.owner[order], slot] = cor.normals[order]
    offsets[cor.owner[order], slot] = cor.offsets[order]
    if inset > 0:
        slack = offsets - np.maximum(np.einsum("nrc,nc->nr", normals, w[:-1]), np.einsum("nrc,nc->nr", normals, w[1:]))
        offsets = offsets - np.minimum(inset, 0.5 * np.maximum(slack, 0.0))
    return normals, offsets


def _control_points(traj: Trajectory) -> np.ndarray:
    """Bezier control points of every piece (degree 7, position), m, shape (P, 8, 3)."""
    c = traj.local_coefficients()[:, :, :3]
    deg = c.shape[1] - 1
    to_bezier = np.array([[math.comb(j, i) / math.comb(deg, i) if i <= j else 0.0 for i in range(deg + 1)]
                          for j in range(deg + 1)])
    cs = c * traj.durations[:, None, None] ** np.arange(deg + 1)[None, :, None]  # in normalised time
    return np.einsum("ji,pia->pja", to_bezier, cs)


def _segment_of_pieces(traj: Trajectory) -> np.ndarray:
    """Segment (between consecutive waypoints) of every piece of ``traj``, shape (P,)."""
    tw = waypoint_times(traj)
    mid = 0.5 * (traj.breaks[:-1] + traj.breaks[1:])
    return np.searchsorted(tw, mid) - 1


def _corridor_slack(traj: Trajectory, normals: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Smallest slack ``c - n . b`` over the control points ``b`` of each segment's pieces, for
    every half-space of the segment, m, shape (n, R)."""
    cp = _control_points(traj)
    seg = _segment_of_pieces(traj)
    val = offsets[seg][:, :, None] - np.einsum("prc,pjc->prj", normals[seg], cp)  # (P, R, 8)
    out = np.full(offsets.shape, np.inf)
    np.minimum.at(out, seg, val.min(axis=2))
    return out


def _snap_integral(traj: Trajectory) -> float:
    """Integral of |d^4 p / dt^4|^2 over the trajectory (position), m^2/s^7."""
    c = traj.local_coefficients()[:, :, :3]
    deg = c.shape[1] - 1
    if deg < 4:
        return 0.0
    k = np.arange(4, deg + 1)
    fall = np.array([math.prod(range(j - 3, j + 1)) for j in k], dtype=float)
    s = c[:, 4:, :] * fall[None, :, None]  # snap coefficients of t^(k-4)
    e = (k - 4)[:, None] + (k - 4)[None, :] + 1  # exponent of the integral of t^a t^b
    dur = traj.durations[:, None, None]
    gram = dur ** e[None] / e[None]  # (P, K, K)
    return float(np.einsum("pka,pkl,pla->", s, gram, s))


def _select_rows(normals: np.ndarray, offsets: np.ndarray, active: np.ndarray,
                 pad_to: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The ``active`` half-spaces of every segment, padded (``0 . x <= 1``) to a common count, a
    multiple of ``pad_to``, at least ``pad_to``."""
    counts = active.sum(axis=1)
    rows = max(int(-(-counts.max() // pad_to) * pad_to), pad_to)
    out_n = np.zeros((normals.shape[0], rows, 3))
    out_c = np.ones((normals.shape[0], rows))
    for i in range(normals.shape[0]):
        k = np.flatnonzero(active[i])
        out_n[i, :k.size] = normals[i, k]
        out_c[i, :k.size] = offsets[i, k]
    return out_n, out_c


def waypoint_times(traj: Trajectory) -> np.ndarray:
    """Times at which ``traj`` passes its ``waypoints`` (the breakpoints that coincide with them),
    s, shape (w,). Raises TrajectoryError when a waypoint is not at a breakpoint."""
    if traj.waypoints is None:
        raise TrajectoryError("waypoint_times: the trajectory does not record its waypoints")
    at_breaks = traj(traj.breaks)[:, :3]
    out = []
    j = 0
    for w in traj.waypoints:
        d = np.linalg.norm(at_breaks[j:] - w, axis=1)
        k = int(np.argmax(d < 1e-9)) if np.any(d < 1e-9) else -1
        if k < 0:
            raise TrajectoryError(f"waypoint_times: waypoint {w.tolist()} is not at a breakpoint after t = "
                                  f"{traj.breaks[j]:.3f} s")
        j += k
        out.append(traj.breaks[j])
    return np.asarray(out)


def _params() -> tuple[ParamSpec, ...]:
    return (
        ParamSpec("accel", None, 1e-3, 1e3,
                  description="optional extra bound on |acceleration|, m/s^2 (default: none, only the "
                              "flatness limits); the lower bound respects it too"),
        ParamSpec("times", TimeAllocation.OPTIMISED, choices=(TimeAllocation.OPTIMISED,),
                  description="only 'optimised': segment and piece durations are the NLP's variables"),
        ParamSpec("collision", CollisionHandling.CORRIDOR,
                  choices=(CollisionHandling.CORRIDOR, CollisionHandling.NONE),
                  description="with a grid: corridor (every piece inside its segment's safe corridor) or "
                              "none (unconstrained, verified only: a collision is status COLLISION)"),
        ParamSpec("pieces_per_segment", 1, 1, 16,
                  description="degree-7 pieces each inner segment is cut into in the refined stage (more: "
                              "closer to time-optimal, slower to solve)"),
        ParamSpec("end_pieces", 3, 1, 16,
                  description="pieces of the first and the last segment in the refined stage (a single "
                              "rest-to-rest piece has no freedom left; 1: no refined stage)"),
        ParamSpec("samples_per_piece", 8, 2, 64,
                  description="samples a piece at which thrust, tilt, body rates and accel are imposed"),
        ParamSpec("margin", 0.02, 0.0, 0.5,
                  description="fraction by which the sampled limits are tightened in the NLP"),
        ParamSpec("smoothing", 1e-2, 0.0, 1.0,
                  description="weight of the snap regulariser: the objective is T + smoothing * T_ms * "
                              "J / J_ms, J the integral of |snap|^2, T_ms and J_ms minimum snap's "
                              "(larger: smoother, easier to track, slower; about 1e-6 is near minimum "
                              "time, and below 1e-7 the degenerate problem often defeats IPOPT)"),
        ParamSpec("min_piece_time", 0.02, 1e-3, 10.0, description="shortest piece, s"),
        ParamSpec("time_limit", 10.0, 1e-2, 1e5,
                  description="wall-time budget of the generation, s (the solver stops at it and the "
                              "best verified result is returned)"),
        ParamSpec("max_iterations", 1000, 1, 100_000, description="IPOPT iteration limit"),
        ParamSpec("check_feasibility", True,
                  description="verify thrust, tilt and body rates on a dense sample and stretch time "
                              "minimally to remove a violation left between the NLP's samples"),
        ParamSpec("fallback", True,
                  description="on a failed solve or verification return the minimum-snap guess "
                              "(with the reason); False: status INFEASIBLE"),
    )


def _piece_counts(n_segments: int, pieces_per_segment: int, end_pieces: int) -> np.ndarray:
    """Pieces of each segment in the refined NLP: ``end_pieces`` in the first and last segments
    (where the rest conditions leave one piece no freedom to ramp), ``pieces_per_segment``
    elsewhere, never fewer than ``pieces_per_segment``."""
    counts = np.full(n_segments, pieces_per_segment, dtype=np.int64)
    counts[[0, -1]] = max(end_pieces, pieces_per_segment)
    return counts


@dataclass(frozen=True, slots=True)
class _Guess:
    """A start of the NLP, in its variables (internal)."""

    knots: np.ndarray  # waypoints of the NLP, m, (n+1, 3)
    theta: np.ndarray  # piece durations / tau, (P,)
    derivs: np.ndarray  # scaled interior knot derivatives, (P-1, 9)
    sub: np.ndarray  # positions of the knots inside segments, m, (P - n, 3)
    tau: float  # s
    length: float  # m
    snap: float  # integral of |snap|^2 over the guess, m^2/s^7


def _split_guess(traj: Trajectory, counts: np.ndarray) -> _Guess:
    """The NLP's variables at ``traj``, with ``counts[i]`` pieces in segment i: a segment of
    ``traj`` in one piece is cut into ``counts[i]`` equal pieces, one already in ``counts[i]``
    pieces keeps its knots."""
    w = traj.waypoints
    counts = np.asarray(counts, dtype=np.int64)
    tw = waypoint_times(traj)
    seg = _segment_of_pieces(traj)
    have = np.bincount(seg, minlength=counts.size)
    t_knots = []
    for i in range(counts.size):
        if have[i] == counts[i]:
            t_knots.append(traj.breaks[:-1][seg == i])
        elif have[i] == 1:
            t_knots.append(tw[i] + (tw[i + 1] - tw[i]) * np.arange(counts[i]) / counts[i])
        else:
            raise TrajectoryError(f"timeopt: cannot cut segment {i} of {have[i]} pieces into {counts[i]}")
    t_knots = np.append(np.concatenate(t_knots), traj.t_end)
    piece = np.repeat(np.arange(counts.size), counts)
    d = np.stack([traj(t_knots, nu)[:, :3] for nu in range(4)], axis=1)  # (P+1, 4, 3)
    theta_phys = np.diff(t_knots)
    tau = float(np.median(theta_phys))
    length = max(float(np.median(np.linalg.norm(np.diff(w, axis=0), axis=1) / counts)), 1e-3)
    scale = (tau ** np.arange(1, 4) / length)[None, :, None]
    xi = d[:, 1:, :] * scale  # (P+1, 3, 3)
    sub_mask = np.ones(piece.size + 1, dtype=bool)
    sub_mask[np.concatenate([[0], np.cumsum(counts)])] = False
    # the snap integral of the guess (the regulariser's reference), from its normalised boundary values
    powers = (theta_phys / tau)[:, None, None] ** np.arange(1, 4)[None, :, None]
    q = np.concatenate([d[:-1, :1] / length, xi[:-1] * powers, d[1:, :1] / length, xi[1:] * powers], axis=1)
    msnap = nlp.snap_cost_matrix()
    snap = length**2 / tau**7 * float(np.sum(np.einsum("npa,pq,nqa->n", q, msnap, q) / (theta_phys / tau) ** 7))
    return _Guess(knots=w, theta=theta_phys / tau, derivs=xi[1:-1].reshape(-1, 9), sub=d[sub_mask, 0, :],
                  tau=tau, length=length, snap=snap)


@dataclass(frozen=True, eq=False)
class _Stage:
    """One solve of the NLP (internal).

    Attributes:
        trajectory: verified (and stretched), None when the stage failed.
        raw: the NLP's solution before verification (None when there is none).
        time_scale: stretch applied.
        note: what happened.
        iterations: IPOPT iterations.
        build_time_s: wall time of building the NLP (0 when cached), s.
        collided: the verification found a collision.
    """

    trajectory: Trajectory | None
    raw: Trajectory | None
    time_scale: float
    note: str
    iterations: int
    build_time_s: float
    collided: bool = False


class TimeOptimal:
    """Minimum-time trajectory through the waypoints under the Crazyflie's flatness limits.

    Args:
        vehicle: model of the flatness limits (default Crazyflie 2.0); not a plugin parameter.
        limits: feasibility limits (default :class:`~quadopt.flatness.FeasibilityLimits`).
        **params: the parameters of ``spec`` (``quadopt trajectories`` lists them, with ranges):
            accel, times, collision, pieces_per_segment, end_pieces, samples_per_piece, margin,
            smoothing, min_piece_time, time_limit, max_iterations, check_feasibility, fallback.
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="timeopt",
        description="time-optimal degree-7 spline (CasADi + IPOPT): minimum time under thrust, tilt and "
                    "body-rate limits inside minimum snap's safe corridors, initialised from minimum snap",
        params=_params(),
        capabilities=frozenset({"deterministic", "continuous-acceleration", "continuous-jerk", "collision-safe",
                                "optimised-times", "time-optimal", "feasible"}),
    )

    def __init__(self, *, vehicle: VehicleParams | None = None, limits: FeasibilityLimits | None = None,
                 **params: Any):
        self.params = self.spec.bind(params)
        check_vehicle_args(self.spec.name, vehicle, limits)
        self.vehicle = vehicle
        self.limits = limits

    # ------------------------------------------------------------------ public
    def generate(self, waypoints: np.ndarray, grid: OccupancyGrid | None = None,
                 yaw: float = 0.0) -> GenerationResult:
        """The fastest trajectory found through ``waypoints`` (n, 3), m, at constant ``yaw`` (rad).

        With ``grid`` it stays outside the inflated obstacles (verified). Limits that cannot be
        met, colliding straight segments and solver failures are statuses with the reason.
        Raises TrajectoryError on malformed waypoints or yaw.
        """
        if grid is not None:
            warm_up(grid)
        t_start = time.perf_counter()
        p = self.params
        name = self.spec.name
        w = check_waypoints(waypoints)
        yaw = check_yaw(yaw, name)
        # estimated on the waypoints given: a repair of the guess (an inserted waypoint) adds a little
        n_pieces = int(_piece_counts(w.shape[0] - 1, int(p.pieces_per_segment), int(p.end_pieces)).sum())
        check_memory(f"timeopt's NLP (about {n_pieces} pieces x {int(p.samples_per_piece)} samples)",
                     n_pieces * int(p.samples_per_piece) * NLP_BYTES_PER_SAMPLE,
                     "use minsnap, fewer waypoints, or fewer samples_per_piece")
        deadline = t_start + p.time_limit
        vehicle = self.vehicle or crazyflie2()
        limits = self.limits or FeasibilityLimits()

        def fail(status: GenerationStatus, message: str, iterations: int = 0, repairs: int = 0) -> GenerationResult:
            return failed(name, t_start, status, message, iterations, repairs)

        bad = None if grid is None else polyline_collision_message(grid, w)
        if bad is not None:
            return fail(GenerationStatus.COLLISION, f"{bad}: such a segment has no safe corridor")
        if vehicle.weight >= limits.thrust_fraction * vehicle.max_thrust:
            return fail(GenerationStatus.INFEASIBLE,
                        f"limits too tight: hover needs {vehicle.weight:.4f} N, more than the thrust limit "
                        f"{limits.thrust_fraction:g} x {vehicle.max_thrust:.4f} N")
        # 1. the minimum-snap guess, feasible and verified collision-free (the fallback)
        ms = MinimumSnap(vehicle=vehicle, limits=limits, accel=_NO_ACCEL_BOUND if p.accel is None else p.accel,
                         times="optimised", max_speed=1e3, enforce_feasibility=True, collision="corridor",
                         time_limit=max(deadline - time.perf_counter(), 1e-3)).generate(w, grid=grid, yaw=yaw)
        if not ms.success:
            return fail(ms.status, f"minimum-snap initial guess failed: {ms.message}", ms.iterations, ms.n_repairs)
        if ms.feasibility_violations:
            return fail(GenerationStatus.INFEASIBLE,
                        "limits too tight: even the stretched minimum-snap guess violates them ("
                        + "; ".join(ms.feasibility_violations) + ")", ms.iterations, ms.n_repairs)
        guess_traj = ms.trajectory
        iterations = ms.iterations
        build_s = 0.0
        # 2. the NLP, in stages: one piece a segment (small, converges in tens of iterations),
        # then the pieces split exactly (end_pieces in the first and last segments, where the
        # rest conditions leave one piece no freedom; pieces_per_segment elsewhere) and re-solved
        n = guess_traj.waypoints.shape[0] - 1
        counts = _piece_counts(n, int(p.pieces_per_segment), int(p.end_pieces))

        stages = [np.ones(n, dtype=np.int64)] + ([counts] if np.any(counts > 1) else [])
        best: _Stage | None = None
        notes = []
        start = guess_traj
        ref_guess = _split_guess(guess_traj, np.ones(n, dtype=np.int64))
        reference = (guess_traj.duration, max(ref_guess.snap, 1e-300))
        for cnt in stages:
            if time.perf_counter() > deadline:
                notes.append("no time left for the refined stage")
                break
            stage = self._stage(start, cnt, grid, yaw, vehicle, limits, deadline,
                                ACTIVE_SLACK_M[0 if start is guess_traj else 1], reference)
            iterations += stage.iterations
            build_s += stage.build_time_s
            notes.append(stage.note)
            if stage.collided and p.collision is CollisionHandling.NONE:
                return fail(GenerationStatus.COLLISION, f"{stage.note}; collision handling is off (collision='none')",
                            iterations, ms.n_repairs)
            if stage.raw is None:
                break
            start = stage.raw  # the next stage starts from the unstretched solution
            if stage.trajectory is not None and (best is None or self._objective(stage.trajectory, reference)
                                                 < self._objective(best.trajectory, reference)):
                best = stage
        elapsed = time.perf_counter() - t_start - build_s
        solver_note = "; ".join(notes)
        if best is None or best.trajectory.duration >= guess_traj.duration:
            reason = (f"the optimiser did not beat minimum snap ({best.trajectory.duration:.3f} s against "
                      f"{guess_traj.duration:.3f} s)" if best is not None else "no stage gave a verified trajectory")
            if not p.fallback:
                return fail(GenerationStatus.INFEASIBLE, f"{reason} ({solver_note})", iterations, ms.n_repairs)
            msg = f"{reason} ({solver_note}); returning the minimum-snap initial guess: {ms.message}"
            logger.info("%s: %s", name, msg)
            return GenerationResult(GenerationStatus.SUCCESS, msg, name, guess_traj, elapsed, iterations=iterations,
                                    n_repairs=ms.n_repairs, feasibility_violations=ms.feasibility_violations,
                                    time_scale=ms.time_scale,
                                    fallback=f"{reason}: the minimum-snap initial guess is returned")
        traj = best.trajectory
        n = guess_traj.waypoints.shape[0] - 1
        msg = (f"{traj.n_segments} pieces through {n + 1} waypoints"
               + (f" (+{ms.n_repairs} inserted)" if ms.n_repairs else "")
               + f", {traj.duration:.3f} s, {100 * (1 - traj.duration / guess_traj.duration):.1f} % sooner than "
                 f"minimum snap ({guess_traj.duration:.3f} s)"
               + ("" if grid is None else ", collision-free (verified)")
               + (f", stretched by {best.time_scale:.4f} to meet the limits between samples"
                  if best.time_scale > 1.0 else "")
               + f"; {solver_note}" + (f"; NLP built in {build_s:.2f} s (once per size)" if build_s > 0 else ""))
        logger.info("%s: %s", name, msg)
        return GenerationResult(GenerationStatus.SUCCESS, msg, name, traj, elapsed, iterations=iterations,
                                n_repairs=ms.n_repairs, time_scale=best.time_scale)

    def _stage(self, start: Trajectory, counts: np.ndarray, grid: OccupancyGrid | None, yaw: float,
               vehicle: VehicleParams, limits: FeasibilityLimits, deadline: float, near: float,
               reference: tuple[float, float]) -> _Stage:
        """Solve the NLP with ``counts[i]`` pieces in segment i from ``start`` and verify.

        Corridor rows are an active set: the NLP gets the half-spaces the start comes within
        ``near`` (m) of; a solution that leaves a half-space it did not get is re-solved
        with that one added (at most ``MAX_ROUNDS`` rounds), so the result satisfies all of them.
        ``reference`` is the minimum-snap guess's duration (s) and snap integral (m^2/s^7): the
        objective is ``T + smoothing * T_ref * J / J_ref``, the same in every stage.
        """
        p = self.params
        n = start.waypoints.shape[0] - 1
        corridor = grid is not None and p.collision is CollisionHandling.CORRIDOR
        if corridor:
            normals, offsets = segment_corridors(grid, start.waypoints, inset=CORRIDOR_EPS_M)
            real = np.linalg.norm(normals, axis=2) > 0
            active = real & (_corridor_slack(start, normals, offsets) < near)
        iterations = 0
        build_s = 0.0
        notes = []
        for round_ in range(MAX_ROUNDS):
            guess = _split_guess(start, counts)
            if corridor:
                sel_n, sel_c = _select_rows(normals, offsets, active)
            else:
                sel_n, sel_c = np.zeros((n, 0, 3)), np.zeros((n, 0))
            t_build = time.perf_counter()
            hits = nlp.spline_nlp.cache_info().hits
            refine = bool(np.any(counts > 1))
            iters = min(int(p.max_iterations), REFINE_ITERATIONS) if refine else int(p.max_iterations)
            problem = nlp.spline_nlp(tuple(int(c) for c in counts), sel_n.shape[1], int(p.samples_per_piece),
                                     p.accel is not None, iters, warm=refine)
            build_s += 0.0 if nlp.spline_nlp.cache_info().hits > hits else time.perf_counter() - t_build
            lim = nlp_limits(vehicle, limits, p.accel, p.margin)
            # T / tau + smoothing (T_ref / tau) J / J_ref in the NLP's units (J = L^2 tau^-7 * its sum)
            scale = guess.tau**8 * reference[1]
            if not (math.isfinite(scale) and scale > 0):  # a path of nanometres: tau^8 underflows
                return _Stage(None, None, 1.0, f"the path is too short for the NLP's scaling (time scale "
                              f"{guess.tau:.3g} s)", iterations, build_s)
            reg = p.smoothing * reference[0] * guess.length**2 / scale
            params = problem.params(guess.knots, np.repeat(sel_n, counts, axis=0), np.repeat(sel_c, counts, axis=0),
                                    guess.tau, guess.length, lim, reg)
            x0 = problem.pack(guess.theta, guess.derivs, guess.sub)
            lbx = np.full(problem.n_x, -np.inf)
            ubx = np.full(problem.n_x, np.inf)
            k = problem.n_pieces
            lbx[:k] = p.min_piece_time / guess.tau
            ubx[:k] = max(float(guess.theta.max()) * 10.0, 2.0 * p.min_piece_time / guess.tau)
            x0[:k] = np.clip(x0[:k], lbx[:k], ubx[:k])
            out = problem.solve(x0, params, lbx, ubx, deadline)
            iterations += out.iterations
            notes.append(f"IPOPT {out.status} after {out.iterations} iterations in {out.solve_time_s:.2f} s"
                         + (f" ({sel_n.shape[1]} of {normals.shape[1]} corridor rows)" if corridor else ""))
            if out.status not in _SOLVED | _STOPPED or not np.all(np.isfinite(out.x)):
                return self._failed(problem, notes, "no solution", iterations, build_s)
            if out.status in _STOPPED and out.max_violation > 1e-4:
                return self._failed(problem, notes, f"stopped at an infeasible point (violation "
                                                    f"{out.max_violation:.2g})", iterations, build_s)
            raw = self._trajectory(problem, guess, out.x, yaw)
            if not corridor:
                break
            slack = _corridor_slack(raw, normals, offsets)
            left = real & ~active & (slack < -1e-9)
            if not left.any():
                break
            active |= real & (slack < near)
            start = raw
            if round_ == MAX_ROUNDS - 1 or time.perf_counter() > deadline:
                return self._failed(problem, notes, f"{int(left.sum())} corridor half-spaces still left after "
                                                    f"{MAX_ROUNDS} rounds", iterations, build_s, raw)
        # 3. verification
        if grid is not None:
            hit = colliding_pieces(raw, grid)
            if hit.size:
                return self._failed(problem, notes, f"verification found {hit.size} colliding pieces (first: piece "
                                                    f"{int(hit[0])})", iterations, build_s, raw, collided=True)
        scale = 1.0
        if p.check_feasibility:
            scale, violations = self._stretch(raw, vehicle, limits)
            if violations:
                return self._failed(problem, notes, "verification: " + "; ".join(violations), iterations, build_s, raw)
        traj = raw.time_scaled(scale) if scale > 1.0 else raw
        note = f"{problem.n_pieces} pieces: " + ", then ".join(notes) + f": {traj.duration:.3f} s"
        return _Stage(traj, raw, scale, note, iterations, build_s)

    def _objective(self, traj: Trajectory, reference: tuple[float, float]) -> float:
        """The NLP's objective ``T + smoothing T_ref J / J_ref``, s, of a (verified) trajectory."""
        return traj.duration + self.params.smoothing * reference[0] * _snap_integral(traj) / reference[1]

    @staticmethod
    def _failed(problem: nlp.SplineNLP, notes: list[str], reason: str, iterations: int, build_s: float,
                raw: Trajectory | None = None, collided: bool = False) -> _Stage:
        return _Stage(None, raw, 1.0, f"{problem.n_pieces} pieces: " + ", then ".join(notes) + f", {reason}",
                      iterations, build_s, collided)

    # ------------------------------------------------------------------ internals
    def _trajectory(self, problem: nlp.SplineNLP, guess: _Guess, x: np.ndarray, yaw: float) -> Trajectory:
        """The Trajectory of the NLP's variables ``x``."""
        theta, xi, sub = problem.unpack(x)
        p_count = problem.n_pieces
        pos = np.empty((p_count + 1, 3))
        mask = np.ones(p_count + 1, dtype=bool)
        mask[problem.waypoint_knots] = False
        pos[problem.waypoint_knots] = guess.knots
        pos[mask] = sub
        derivs = np.zeros((p_count + 1, 3, 3))
        scale = (guess.length / guess.tau ** np.arange(1, 4))[None, :, None]
        derivs[1:-1] = xi.reshape(-1, 3, 3) * scale
        durations = theta * guess.tau
        coeffs = nlp.spline_coefficients(pos, derivs, durations)
        return Trajectory.from_local_coefficients(durations, with_yaw(coeffs, yaw), waypoints=guess.knots,
                                                  name=self.spec.name)

    def _stretch(self, traj: Trajectory, vehicle: VehicleParams,
                 limits: FeasibilityLimits) -> tuple[float, tuple[str, ...]]:
        """Smallest stretch meeting the flatness limits and ``accel`` on the dense sample, and the
        violations that remain (none unless stretching fails)."""
        k = 1.0
        report = check_feasibility(traj, vehicle, limits, dt=VERIFY_DT_S)
        if not report.feasible:
            kf = feasibility_time_scale(traj, vehicle, limits, dt=VERIFY_DT_S)
            if kf is None:
                return 1.0, report.violations
            k = kf
        if self.params.accel is not None:
            peak = traj.peak_norm(2)
            if peak > self.params.accel:
                k = max(k, math.sqrt(peak / self.params.accel) * (1.0 + 1e-9))
        return k, ()


# ---------------------------------------------------------------------------- lower bound
@dataclass(frozen=True, eq=False)
class LowerBound:
    """The point-mass minimum time of :func:`point_mass_lower_bound`.

    Attributes:
        success: IPOPT converged (to a local optimum; the value is a bound only then).
        status: IPOPT's return status.
        message: a sentence on the outcome.
        duration_s: minimum time, s (NaN when the solve failed).
        segment_durations_s: time of each segment, s, shape (n,).
        nodes_per_segment: N.
        positions: node positions, m, shape (n N + 1, 3).
        velocities: node velocities, m/s, shape (n N + 1, 3).
        accelerations: interval accelerations, m/s^2, shape (n N, 3).
        iterations: IPOPT iterations (all starts).
        solve_time_s: wall time, s.
        starts: durations reached from each initialisation, s.
    """

    success: bool
    status: str
    message: str
    duration_s: float
    segment_durations_s: np.ndarray
    nodes_per_segment: int
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray
    iterations: int
    solve_time_s: float
    starts: tuple[float, ...] = field(default_factory=tuple)


def _max_along(u: np.ndarray, lim: nlp.Limits) -> float:
    """Largest alpha with ``alpha u`` in the acceleration set (u a unit vector), m/s^2."""
    lo, hi = 0.0, min(lim.accel, 4.0 * lim.thrust_accel)

    def ok(a: float) -> bool:
        f = a * u + np.array([0.0, 0.0, lim.gravity])
        return (f @ f <= lim.thrust_accel**2 and f[0] ** 2 + f[1] ** 2 <= lim.tan_tilt**2 * f[2] ** 2
                and f[2] >= 0 and a <= lim.accel)

    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


def point_mass_lower_bound(waypoints: np.ndarray, grid: OccupancyGrid | None = None, *,
                           vehicle: VehicleParams | None = None, limits: FeasibilityLimits | None = None,
                           accel: float | None = None, nodes_per_segment: int = 16, time_limit: float = 10.0,
                           initial: Trajectory | None = None, max_iterations: int = 3000) -> LowerBound:
    """Minimum time of a point mass through ``waypoints`` in order, inside the same corridors, with
    its acceleration in the set every feasible quadrotor trajectory's acceleration lies in.

    The acceleration set is convex: ``{a : |a + g e3| <= thrust_fraction T_max / m, tilt of
    a + g e3 <= max_tilt, |a| <= accel (if given)}`` (thrust and tilt of :mod:`quadopt.flatness`;
    body rates do not constrain a point mass). Piecewise-constant accelerations on
    ``nodes_per_segment`` intervals a segment (one interval length per segment), exact
    double-integrator steps, rest at both ends, the nodes of segment ``i`` in its safe corridor
    (:func:`segment_corridors`; nodes only: a relaxation between them). It is a relaxation of the
    time-optimal spline problem (no jerk continuity, no body-rate limit, corridors at nodes only),
    hence a lower bound on its time up to the discretisation (``O(1/N)``) and up to IPOPT finding
    the global optimum of this non-convex problem: it is solved from two starts (rest-to-rest
    bang-bang along each segment at its largest feasible acceleration, and ``initial`` sampled
    at the same nodes, if given) and the smaller time is kept.

    Args:
        waypoints: m, shape (n+1, 3).
        grid: corridors from this grid (None: none).
        vehicle: default Crazyflie 2.0.
        limits: default :class:`~quadopt.flatness.FeasibilityLimits`.
        accel: optional bound on |acceleration|, m/s^2.
        nodes_per_segment: N, intervals a segment.
        time_limit: wall-time budget of each solve, s.
        initial: a trajectory through the same waypoints (``initial.waypoints`` equal to them, each
            at a breakpoint, as :class:`TimeOptimal` returns), a second start.
        max_iterations: IPOPT iteration limit of each solve.
    Raises:
        TrajectoryError: malformed waypoints, or ``initial`` not through them.
    """
    w = check_waypoints(waypoints)
    v = vehicle or crazyflie2()
    lim_f = limits or FeasibilityLimits()
    nn = int(nodes_per_segment)
    if nn < 2:
        raise TrajectoryError(f"point_mass_lower_bound: nodes_per_segment must be >= 2, got {nodes_per_segment!r}")
    lim = nlp_limits(v, lim_f, accel)
    n = w.shape[0] - 1
    if grid is not None:
        normals, offsets = segment_corridors(grid, w)
    else:
        normals, offsets = np.zeros((n, 0, 3)), np.zeros((n, 0))
    problem = nlp.point_mass_nlp(n, nn, normals.shape[1], int(max_iterations))
    seg = np.diff(w, axis=0)
    length = np.linalg.norm(seg, axis=1)
    u = seg / length[:, None]
    alpha = np.array([_max_along(ui, lim) for ui in u])
    t_seg = np.sqrt(4.0 * length / np.maximum(alpha, 1e-9))
    vscale = float(np.max(alpha * t_seg / 2.0))
    params = problem.params(w, normals, offsets, lim, max(vscale, 1e-3))
    lbx = np.full(problem.n_x, -np.inf)
    ubx = np.full(problem.n_x, np.inf)
    lbx[:n] = 1e-4 * t_seg / nn
    ubx[:n] = 10.0 * t_seg / nn

    starts = [_bang_bang_start(problem, w, u, alpha, t_seg)]
    if initial is not None:
        starts.append(_trajectory_start(problem, w, initial))
    t0 = time.perf_counter()
    best = None
    durations = []
    iterations = 0
    for x0 in starts:
        out = problem.solve(np.clip(x0, lbx, ubx), params, lbx, ubx, time.perf_counter() + time_limit)
        iterations += out.iterations
        ok = out.status in _SOLVED and out.max_violation < 1e-5
        total = float(nn * out.x[:n].sum()) if ok else math.nan
        durations.append(total)
        if ok and (best is None or total < best[0]):
            best = (total, out)
    elapsed = time.perf_counter() - t0
    if best is None:
        return LowerBound(False, out.status, f"point-mass NLP failed from every start ({out.status})", math.nan,
                          np.full(n, math.nan), nn, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)), iterations,
                          elapsed, tuple(durations))
    total, out = best
    dt, pint, vint, acc = problem.unpack(out.x)
    pos = np.concatenate([np.concatenate([w[i:i + 1], pint[i]]) for i in range(n)] + [w[-1:]])
    vel = np.concatenate([np.zeros((1, 3)), vint, np.zeros((1, 3))])
    msg = (f"point mass through {n + 1} waypoints: {total:.3f} s ({nn} intervals a segment, IPOPT {out.status}; "
           f"starts: {', '.join(f'{d:.3f}' for d in durations)} s)")
    return LowerBound(True, out.status, msg, total, nn * dt, nn, pos, vel, acc, iterations, elapsed, tuple(durations))


def _bang_bang_start(problem: nlp.PointMassNLP, w: np.ndarray, u: np.ndarray, alpha: np.ndarray,
                     t_seg: np.ndarray) -> np.ndarray:
    """Rest-to-rest bang-bang along every segment at its largest feasible acceleration, at the nodes."""
    n, nn = problem.n_segments, problem.nodes
    length = np.linalg.norm(np.diff(w, axis=0), axis=1)
    s = np.arange(nn + 1) / nn  # normalised time
    frac = np.where(s <= 0.5, 2 * s**2, 1 - 2 * (1 - s) ** 2)  # fraction of the length
    speed = np.where(s <= 0.5, 4 * s, 4 * (1 - s)) * (length / t_seg)[:, None]  # (n, N+1)
    pos = w[:-1, None, :] + frac[None, :, None] * (length[:, None, None] * u[:, None, :])
    vel = speed[:, :, None] * u[:, None, :]
    half = (np.arange(nn) + 0.5) / nn <= 0.5
    acc = np.where(half[None, :, None], 1.0, -1.0) * (alpha[:, None, None] * u[:, None, :])
    vel_nodes = np.concatenate([vel[i, 1:] if i < n - 1 else vel[i, 1:-1] for i in range(n)])
    return problem.pack(t_seg / nn, pos[:, 1:-1], vel_nodes, acc.reshape(-1, 3))


def _trajectory_start(problem: nlp.PointMassNLP, w: np.ndarray, traj: Trajectory) -> np.ndarray:
    """``traj`` sampled at uniform times within each of its segments (positions, velocities, mean
    accelerations)."""
    if traj.waypoints is None or traj.waypoints.shape != w.shape or np.abs(traj.waypoints - w).max() > 1e-9:
        raise TrajectoryError("point_mass_lower_bound: initial must pass the same waypoints (initial.waypoints)")
    tw = waypoint_times(traj)
    n, nn = problem.n_segments, problem.nodes
    t = (tw[:-1, None] + np.diff(tw)[:, None] * (np.arange(nn + 1) / nn)[None, :])  # (n, N+1)
    pos = traj(t.ravel())[:, :3].reshape(n, nn + 1, 3)
    vel = traj(t.ravel(), 1)[:, :3].reshape(n, nn + 1, 3)
    dt = np.diff(tw) / nn
    acc = np.diff(vel, axis=1) / dt[:, None, None]
    vel_nodes = np.concatenate([vel[i, 1:] if i < n - 1 else vel[i, 1:-1] for i in range(n)])
    return problem.pack(dt, pos[:, 1:-1], vel_nodes, acc.reshape(-1, 3))
