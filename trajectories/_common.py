"""Helpers shared by the generators: input checks, yaw column, failures, feasibility."""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass

import numpy as np

from quadopt.errors import ParameterError, TrajectoryError
from quadopt.flatness import SAMPLES_PER_PIECE, FeasibilityLimits, check_feasibility, feasibility_time_scale
from quadopt.generation import GenerationResult, GenerationStatus
from quadopt.trajectory import Trajectory
from quadopt.vehicle import VehicleParams, crazyflie2

logger = logging.getLogger(__name__)


def check_yaw(yaw: float, owner: str) -> float:
    """A finite yaw angle, rad."""
    try:
        y = float(yaw)
    except (TypeError, ValueError):
        raise TrajectoryError(f"{owner}: yaw must be a number of radians, got {yaw!r}") from None
    if not math.isfinite(y):
        raise TrajectoryError(f"{owner}: yaw must be finite, got {yaw!r}")
    return y


def failed(name: str, t_start: float, status: GenerationStatus, message: str, iterations: int = 0,
           repairs: int = 0) -> GenerationResult:
    """The logged result of generator ``name`` failing with ``status`` and ``message``; ``t_start`` is
    the ``time.perf_counter()`` at which it began (s), ``iterations`` and ``repairs`` its work so far."""
    logger.info("%s: %s", name, message)
    return GenerationResult(status, message, name, None, time.perf_counter() - t_start, iterations=iterations,
                            n_repairs=repairs)


def with_yaw(coeffs: np.ndarray, yaw: float) -> np.ndarray:
    """Append a constant yaw column to position coefficients (n, k+1, 3) -> (n, k+1, 4)."""
    out = np.zeros(coeffs.shape[:2] + (4,))
    out[:, :, :3] = coeffs
    out[:, 0, 3] = yaw
    return out


@dataclass(frozen=True, slots=True)
class Finished:
    """A trajectory after the feasibility stage.

    Attributes:
        trajectory: possibly stretched.
        time_scale: stretch factor applied (1 = none).
        violations: limit violations that remain.
    """

    trajectory: Trajectory
    time_scale: float
    violations: tuple[str, ...]


def finish_feasibility(traj: Trajectory, owner: str, check: bool, enforce: bool,
                       vehicle: VehicleParams | None, limits: FeasibilityLimits | None,
                       samples_per_piece: int = SAMPLES_PER_PIECE) -> Finished:
    """Check flatness limits and, when ``enforce``, stretch time until they hold.

    Samples ``samples_per_piece`` intervals a piece (peaks of degree <= 7 pieces within about
    1 %), which keeps the check proportional to the number of pieces, not the duration.
    """
    if not check and not enforce:
        return Finished(traj, 1.0, ())
    v = vehicle or crazyflie2()
    lim = limits or FeasibilityLimits()
    spp = samples_per_piece
    report = check_feasibility(traj, v, lim, samples_per_piece=spp)
    if report.feasible or not enforce:
        if not report.feasible:
            logger.info("%s: feasibility: %s", owner, "; ".join(report.violations))
        return Finished(traj, 1.0, report.violations)
    k = feasibility_time_scale(traj, v, lim, samples_per_piece=spp)
    if k is None:
        return Finished(traj, 1.0, report.violations + ("stretching time by up to 100x did not remove them",))
    out = traj.time_scaled(k)
    report = check_feasibility(out, v, lim, samples_per_piece=spp)
    logger.info("%s: feasibility: time stretched by %.3f", owner, k)
    return Finished(out, k, report.violations)


def check_vehicle_args(owner: str, vehicle: VehicleParams | None, limits: FeasibilityLimits | None) -> None:
    """Type checks of the constructor-only arguments."""
    if vehicle is not None and not isinstance(vehicle, VehicleParams):
        raise ParameterError(f"{owner}: vehicle must be a VehicleParams, got {type(vehicle).__name__}")
    if limits is not None and not isinstance(limits, FeasibilityLimits):
        raise ParameterError(f"{owner}: limits must be a FeasibilityLimits, got {type(limits).__name__}")
