"""The trajectory-generator contract shared by every generator plugin.

A generator is any class registered under the entry-point group ``quadopt.trajectories``
that follows :class:`TrajectoryGenerator`: it turns waypoints into the one
:class:`~quadopt.trajectory.Trajectory` type and returns a :class:`GenerationResult`.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import ClassVar, Protocol, runtime_checkable

import numpy as np

from quadopt.errors import TrajectoryError, as_floats
from quadopt.occupancy import OccupancyGrid
from quadopt.plugin import Params, PluginSpec
from quadopt.resources import check_memory
from quadopt.trajectory import Trajectory

__all__ = ["REPORT_ACCEL_M_S2", "FALLBACK_WARNING", "TimeAllocation", "GenerationStatus", "GenerationResult",
           "TrajectoryGenerator", "check_waypoints", "MIN_SEGMENT_RATIO"]

#: Memory a generator may need per waypoint (its system, QP rows, verification samples), bytes.
BYTES_PER_WAYPOINT = 20_000

#: The report's nominal acceleration (section 3.2), m/s^2: every generator's default ``accel``.
REPORT_ACCEL_M_S2 = 1.5


class TimeAllocation(enum.StrEnum):
    """How a generator allocates time to the segments (its ``times`` parameter)."""

    HEURISTIC = "heuristic"
    """Each segment's rest-to-rest time under the acceleration (and speed) limit."""
    OPTIMISED = "optimised"
    """Segment times optimised for the generator's cost (Mellinger-Kumar for minimum snap)."""


class GenerationStatus(enum.Enum):
    """Outcome of trajectory generation."""

    SUCCESS = "success"
    """A trajectory through every waypoint, collision-free where a grid was given."""
    INFEASIBLE = "infeasible"
    """The optimisation has no solution (or the solver failed) under the constraints asked for."""
    COLLISION = "collision"
    """No collision-free trajectory was found within the repair budget."""


#: The words of the warning of a flight whose generator returned its fallback (``FlyResult.warnings``).
FALLBACK_WARNING = "returned its fallback"


@dataclass(frozen=True, eq=False)
class GenerationResult:
    """What a generator returns.

    Attributes:
        status: success, infeasible or collision.
        message: a sentence on the outcome.
        generator: registered generator name.
        trajectory: the trajectory (None when generation failed).
        generation_time_s: wall time of generation, s, excluding imports and compilation.
        iterations: solver iterations (QP iterations, time-allocation steps), summed.
        n_repairs: waypoints inserted to repair collisions.
        feasibility_violations: human-readable flatness-limit violations that remain.
        time_scale: factor by which the timing was stretched to meet limits (1 = none).
        fallback: why the generator's own method gave no trajectory and it returned its
            fallback instead (timeopt: the minimum-snap initial guess); empty when it did not.
    """

    status: GenerationStatus
    message: str
    generator: str
    trajectory: Trajectory | None
    generation_time_s: float
    iterations: int = 0
    n_repairs: int = 0
    feasibility_violations: tuple[str, ...] = field(default_factory=tuple)
    time_scale: float = 1.0
    fallback: str = ""

    @property
    def success(self) -> bool:
        """True when a trajectory was produced."""
        return self.status is GenerationStatus.SUCCESS


#: Shortest segment between consecutive waypoints, as a share of the longest. Closer waypoints are
#: refused: the pieces' times then differ by a factor of 1000 or more and a spline's system is
#: singular in floating point (minimum jerk through a 1e-12 share gave a 90 s trajectory 60 m off;
#: minimum snap broke from 1e-7); 2e-6 still solves (its duration within 5 % of a 1 cm hop's, tested).
MIN_SEGMENT_RATIO = 1e-6


def check_waypoints(waypoints: np.ndarray) -> np.ndarray:
    """Validate waypoints: finite, shape (n, 3) with n >= 2, consecutive points distinct and no
    segment shorter than :data:`MIN_SEGMENT_RATIO` of the longest.

    Raises:
        TrajectoryError: naming the rule and the offending index.
    """
    try:
        w = as_floats(waypoints, "waypoints", TrajectoryError)
    except TrajectoryError:
        raise TrajectoryError(f"waypoints must be an (n, 3) array of numbers, m, got {type(waypoints).__name__} "
                              f"{waypoints!r:.60}") from None
    if w.ndim != 2 or w.shape[1] != 3:
        raise TrajectoryError(f"waypoints must have shape (n, 3), got {w.shape}")
    if w.shape[0] < 2:
        raise TrajectoryError(f"need at least 2 waypoints, got {w.shape[0]}")
    bad = ~np.all(np.isfinite(w), axis=1)
    if bad.any():
        raise TrajectoryError(f"waypoint {int(np.argmax(bad))} is not finite: {w[np.argmax(bad)].tolist()}")
    with np.errstate(over="ignore", invalid="ignore"):
        step = np.linalg.norm(np.diff(w, axis=0), axis=1)
    if not np.all(np.isfinite(step)):
        i = int(np.argmax(~np.isfinite(step)))
        raise TrajectoryError(f"waypoints {i} and {i + 1} are too far apart for floating point: "
                              f"{w[i].tolist()} -> {w[i + 1].tolist()}")
    if np.any(step == 0):
        i = int(np.argmax(step == 0))
        raise TrajectoryError(f"waypoints {i} and {i + 1} coincide at {w[i].tolist()}")
    if np.any(short := step < MIN_SEGMENT_RATIO * step.max()):
        i = int(np.argmax(short))
        raise TrajectoryError(f"waypoints {i} and {i + 1} are {step[i]:.3g} m apart, less than {MIN_SEGMENT_RATIO:g} "
                              f"of the longest segment ({step.max():.3g} m): no trajectory through both resolves "
                              "them in floating point; merge them")
    check_memory(f"a trajectory through {w.shape[0]} waypoints", w.shape[0] * BYTES_PER_WAYPOINT,
                 "plan with fewer waypoints (prune, or a coarser path)")
    return w


@runtime_checkable
class TrajectoryGenerator(Protocol):
    """The generator contract.

    A generator class is registered in the entry-point group ``quadopt.trajectories``,
    takes its tunable parameters (declared in ``spec.params``; every generator accepts
    ``accel``, its nominal or limiting acceleration in m/s^2, and ``times``, a
    :class:`TimeAllocation`) as keyword arguments, validated by ``spec.bind``, and answers
    :meth:`generate`. Expected failures (infeasible QP, unrepairable collision) are
    statuses, not exceptions; bad input raises :class:`~quadopt.errors.TrajectoryError`.
    """

    spec: ClassVar[PluginSpec]
    #: Its validated parameters, ``self.spec.bind(params)`` of the constructor's keyword arguments.
    params: Params

    def generate(self, waypoints: np.ndarray, grid: OccupancyGrid | None = None,
                 yaw: float = 0.0) -> GenerationResult:
        """A trajectory through ``waypoints`` (n, 3), m, at constant ``yaw`` (rad).

        With ``grid``, the trajectory must stay outside its inflated obstacles.
        """
        ...
