"""Step-response experiments: the report's Figure 1."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadopt.control import ControllerGains
from quadopt.dynamics import hover_state
from quadopt.errors import ParameterError
from quadopt.linear import attitude_coupled_step, ideal_step
from quadopt.metrics import StepInfo, step_info
from quadopt.sim import Flight, SimConfig, simulate
from quadopt.trajectory import step
from quadopt.vehicle import Plant, VehicleParams, crazyflie2

__all__ = ["StepResponse", "step_response", "AXES"]

AXES = {"x": 0, "y": 1, "z": 2}


@dataclass(frozen=True, eq=False)
class StepResponse:
    """A simulated step and its characteristics.

    Attributes:
        axis: "x", "y" or "z".
        size_m: step size, m.
        flight: the simulated flight (step at t = 0 from hover).
        info: characteristics of the simulated response (NaN when the flight did not complete).
        ideal: characteristics of the ideal second-order response ``s^2 + Kd s + Kp``.
        linear: characteristics of the linearised model with the attitude loop (horizontal
            axes; equals ``ideal`` for z, which has no inner loop).
        ideal_response: the ideal response at ``flight.t``, m.
        linear_response: the linearised response at ``flight.t``, m.
    """

    axis: str
    size_m: float
    flight: Flight
    info: StepInfo
    ideal: StepInfo
    linear: StepInfo
    ideal_response: np.ndarray
    linear_response: np.ndarray


def step_response(axis: str = "y", size: float = 1.0, duration: float = 8.0, plant: Plant | None = None,
                  model: VehicleParams | None = None, gains: ControllerGains | None = None,
                  config: SimConfig | None = None, start: tuple[float, float, float] = (0.0, 0.0, 1.0),
                  seed: int = 0) -> StepResponse:
    """Simulate a step of ``size`` metres along ``axis`` from hover at ``start`` (m), for ``duration`` s.

    ``plant`` (default: the model), ``model`` (default: the Crazyflie 2.0), ``gains`` (default: the
    report's), ``config`` and the motion-capture noise ``seed`` are passed to :func:`~quadopt.sim.simulate`.

    Raises:
        ParameterError: an unknown axis, a zero or non-finite size, or a duration under 2 s.
    """
    if axis not in AXES:
        raise ParameterError(f"axis must be one of x, y, z, got {axis!r}")
    if not (np.isfinite(size) and size != 0):
        raise ParameterError(f"step size must be a non-zero finite number of metres, got {size!r}")
    if not (np.isfinite(duration) and duration >= 2.0):
        raise ParameterError(f"duration must be at least 2 s (the steady-state window is 1 s), got {duration!r}")
    a = AXES[axis]
    model = model or crazyflie2()
    gains = gains or ControllerGains()
    plant = plant or Plant(vehicle=model)
    p0 = np.asarray(start, dtype=float)
    p1 = p0.copy()
    p1[a] += size
    flight = simulate(step(p0, p1, duration), plant=plant, model=model, gains=gains, config=config,
                      duration=duration, x0=hover_state(p0, plant.vehicle), seed=seed)
    y = flight.position[:, a]
    if flight.success:
        info = step_info(flight.t, y, reference=float(p1[a]), initial=float(p0[a]))
    else:  # a crashed or diverged flight has no step characteristics
        nan = float("nan")
        info = StepInfo(nan, nan, nan, nan, nan, nan, nan)
    kp, kd = gains.kp[a], gains.kd[a]
    ideal = p0[a] + size * ideal_step(kp, kd, flight.t)
    if a == 2:
        linear = ideal
    else:  # x is driven by pitch (body axis 1), y by roll (body axis 0)
        b = 1 - a
        linear = p0[a] + size * attitude_coupled_step(kp, kd, gains.k_r[b], gains.k_w[b], flight.t)
    return StepResponse(axis=axis, size_m=float(size), flight=flight, info=info,
                        ideal=step_info(flight.t, ideal, float(p1[a]), float(p0[a])),
                        linear=step_info(flight.t, linear, float(p1[a]), float(p0[a])),
                        ideal_response=ideal, linear_response=linear)
