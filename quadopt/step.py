"""Step-response experiments: the report's Figure 1."""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from quadopt.control import AttitudeLoop, Controller, attitude_loop
from quadopt.dynamics import FlightState
from quadopt.errors import ParameterError, expect_number
from quadopt.linear import attitude_coupled_step, ideal_step
from quadopt.metrics import StepInfo, step_info
from quadopt.sim import Flight, FlightStatus, SimConfig, default_controller, simulate
from quadopt.trajectory import step
from quadopt.vehicle import Plant, VehicleParams, crazyflie2

__all__ = ["StepStatus", "StepResponse", "step_response", "AXES", "SETTLED_FRACTION"]

AXES = {"x": 0, "y": 1, "z": 2}
#: A response settles only if its final value covers at least this fraction of the step: a
#: vehicle that never moves (its final value is where it started) has not "settled at once".
SETTLED_FRACTION = 0.5


class StepStatus(enum.Enum):
    """How a step experiment ended."""

    SETTLED = "settled"
    """The flight completed and the response settled into the band around its final value."""
    NOT_SETTLED = "not_settled"
    """The flight completed but the response did not settle (still moving, oscillating, or it
    covered less than :data:`SETTLED_FRACTION` of the step)."""
    COLLISION = "collision"
    """The flight left the bounds."""
    DIVERGED = "diverged"
    """The flight's state ran away."""
    CONTROLLER_FAILED = "controller_failed"
    """The controller could not produce a command."""


@dataclass(frozen=True, eq=False)
class StepResponse:
    """A simulated step and its characteristics.

    Attributes:
        axis: "x", "y" or "z".
        size_m: step size, m.
        status: how it ended; the characteristics are NaN unless settled.
        message: a sentence on it.
        flight: the simulated flight (step at t = 0 from hover).
        info: characteristics of the simulated response (NaN unless settled).
        ideal: characteristics of the ideal second-order response ``s^2 + Kd s + Kp`` (the
            controller's gains when it declares ``kp_xy``/``kp_z``/``damping`` as ``se3`` does, else NaN).
        linear: characteristics of the linearised model with the attitude loop (horizontal
            axes; equals ``ideal`` for z, which has no inner loop).
        ideal_response: the ideal response at ``flight.t``, m (NaN without gains).
        linear_response: the linearised response at ``flight.t``, m.
        settling_band: half-width of the settling band, fraction of the step.
    """

    axis: str
    size_m: float
    status: StepStatus
    message: str
    flight: Flight
    info: StepInfo
    ideal: StepInfo
    linear: StepInfo
    ideal_response: np.ndarray
    linear_response: np.ndarray
    settling_band: float = 0.02

    @property
    def success(self) -> bool:
        """True when the response settled."""
        return self.status is StepStatus.SETTLED


_NAN_INFO = StepInfo(*(float("nan"),) * 7)
_FLIGHT_STATUS = {FlightStatus.COLLISION: StepStatus.COLLISION, FlightStatus.DIVERGED: StepStatus.DIVERGED,
                  FlightStatus.CONTROLLER_FAILED: StepStatus.CONTROLLER_FAILED}


def _gains(controller: Controller, a: int) -> tuple[float, float] | None:
    """(Kp, Kd) of axis ``a`` when the controller has se3's gains, else None."""
    if not all(controller.spec.has_param(k) for k in ("kp_xy", "kp_z", "damping")):
        return None
    from quadopt.controllers.se3 import se3_gains

    kp, kd = se3_gains(controller.params)
    return float(kp[a]), float(kd[a])


def step_response(axis: str = "y", size: float = 1.0, duration: float = 8.0, plant: Plant | None = None,
                  model: VehicleParams | None = None, controller: Controller | None = None,
                  config: SimConfig | None = None, start: tuple[float, float, float] = (0.0, 0.0, 1.0),
                  seed: int = 0, loop: AttitudeLoop | None = None, settling_band: float = 0.02) -> StepResponse:
    """Simulate a step of ``size`` metres along ``axis`` from hover at ``start`` (m), for ``duration`` s.

    ``plant`` (default: the model), ``model`` (default: the Crazyflie 2.0), ``controller`` (default:
    the report's ``se3``), ``config``, ``loop`` (onboard gains) and the motion-capture noise
    ``seed`` are passed to :func:`~quadopt.sim.simulate`. ``settling_band`` is the half-width of
    the settling band as a fraction of the step.

    Raises:
        ParameterError: an unknown axis, a zero or non-finite size, or a duration under 2 s.
    """
    if not isinstance(axis, str) or axis not in AXES:
        raise ParameterError(f"axis must be one of x, y, z, got {axis!r}")
    for name, value in (("size", size), ("duration", duration), ("settling_band", settling_band)):
        expect_number(value, f"step: {name}")
    if not (np.isfinite(size) and size != 0):
        raise ParameterError(f"step size must be a non-zero finite number of metres, got {size!r}")
    if not (np.isfinite(duration) and duration >= 2.0):
        raise ParameterError(f"duration must be at least 2 s (the steady-state window is 1 s), got {duration!r}")
    if not (0 < settling_band < 1):
        raise ParameterError(f"settling_band must lie in (0, 1), got {settling_band!r}")
    a = AXES[axis]
    model = model or crazyflie2()
    controller = controller if controller is not None else default_controller()
    loop = loop or attitude_loop()
    plant = plant or Plant(vehicle=model)
    p0 = np.asarray(start, dtype=float)
    p1 = p0.copy()
    p1[a] += size
    flight = simulate(step(p0, p1, duration), plant=plant, model=model, controller=controller, config=config,
                      duration=duration, x0=FlightState.hover(p0, plant.vehicle), seed=seed, loop=loop)
    status, info, message = _characterise(flight, a, float(p0[a]), float(p1[a]), settling_band)
    nan = np.full(flight.t.shape, np.nan)
    gains = _gains(controller, a)
    if gains is None:
        ideal = linear = nan
    else:
        kp, kd = gains
        ideal = p0[a] + size * ideal_step(kp, kd, flight.t)
        if a == 2:
            linear = ideal
        else:  # x is driven by pitch (body axis 1), y by roll (body axis 0)
            b = 1 - a
            linear = p0[a] + size * attitude_coupled_step(kp, kd, loop.k_r[b], loop.k_w[b], flight.t)

    def info_of(y: np.ndarray) -> StepInfo:
        if y.size < 2 or not np.all(np.isfinite(y)):
            return _NAN_INFO
        return step_info(flight.t, y, float(p1[a]), float(p0[a]), settling_band=settling_band)

    return StepResponse(axis=axis, size_m=float(size), status=status, message=message, flight=flight, info=info,
                        ideal=info_of(ideal), linear=info_of(linear), ideal_response=ideal, linear_response=linear,
                        settling_band=settling_band)


def _characterise(flight: Flight, a: int, y0: float, ref: float, band: float) -> tuple[StepStatus, StepInfo, str]:
    """The status, characteristics and message of a step flight along axis ``a``."""
    if not flight.success:
        return _FLIGHT_STATUS[flight.status], _NAN_INFO, flight.message
    y = flight.position[:, a]
    info = step_info(flight.t, y, reference=ref, initial=y0, settling_band=band)
    size = ref - y0
    covered = (info.final_value - y0) / size
    if not np.isfinite(info.settling_time_s) or not covered >= SETTLED_FRACTION:
        why = (f"its final value covers {100 * covered:.0f} % of the step (at least "
               f"{100 * SETTLED_FRACTION:.0f} % needed)" if not covered >= SETTLED_FRACTION else
               f"it is still outside the ±{100 * band:g} % band at the end")
        return StepStatus.NOT_SETTLED, _NAN_INFO, f"the response did not settle: {why}"
    return StepStatus.SETTLED, info, f"settled in {info.settling_time_s:.3f} s"
