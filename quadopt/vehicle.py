"""Vehicle parameters: the Crazyflie 2.0, the plant that is simulated and the model the controller believes.

The nominal parameters live in ``quadopt/data/crazyflie2.toml`` with their sources. A run
may give the *plant* other values than the *model* (``--plant mass_scale=1.13``, the mass
error of the studies' hardware-like plant), which is how the lab report's altitude offset
from a mis-estimated mass is reproduced.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import resources
from typing import cast

import numpy as np

from quadopt.errors import ParameterError, expect_type

__all__ = ["VehicleParams", "MocapParams", "Plant", "crazyflie2", "make_plant", "PLANT_KEYS"]


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Rigid-body and rotor parameters of a quadrotor in X configuration (SI units).

    Attributes:
        name: label.
        mass: kg.
        inertia: principal moments of inertia about body x, y, z, kg m^2, shape (3,).
        arm_length: rotor axis to centre of mass, m.
        thrust_coefficient: rotor thrust per squared speed, N/(rad/s)^2.
        drag_torque_coefficient: rotor reaction torque per squared speed, N m/(rad/s)^2.
        rotor_speed_min: rad/s.
        rotor_speed_max: rad/s.
        motor_time_constant: first-order lag of rotor speed, s.
        drag: linear drag per world axis, N/(m/s), shape (3,).
        gravity: m/s^2.
    """

    name: str
    mass: float
    inertia: tuple[float, float, float]
    arm_length: float
    thrust_coefficient: float
    drag_torque_coefficient: float
    rotor_speed_min: float
    rotor_speed_max: float
    motor_time_constant: float
    drag: tuple[float, float, float]
    gravity: float

    def __post_init__(self) -> None:
        positive = ("mass", "arm_length", "thrust_coefficient", "drag_torque_coefficient",
                    "rotor_speed_max", "motor_time_constant", "gravity")
        for f in positive:
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"vehicle {self.name}: {f} must be positive and finite, got {v!r}")
        if len(self.inertia) != 3 or not all(math.isfinite(v) and v > 0 for v in self.inertia):
            raise ParameterError(f"vehicle {self.name}: inertia must be three positive numbers, got {self.inertia!r}")
        if len(self.drag) != 3 or not all(math.isfinite(v) and v >= 0 for v in self.drag):
            raise ParameterError(f"vehicle {self.name}: drag must be three numbers >= 0, got {self.drag!r}")
        if not (0 <= self.rotor_speed_min < self.rotor_speed_max):
            raise ParameterError(f"vehicle {self.name}: need 0 <= rotor_speed_min < rotor_speed_max, got "
                                 f"{self.rotor_speed_min!r}, {self.rotor_speed_max!r}")

    @property
    def weight(self) -> float:
        """m g, N."""
        return self.mass * self.gravity

    @property
    def max_thrust(self) -> float:
        """Collective thrust with every rotor at top speed, N."""
        return 4.0 * self.thrust_coefficient * self.rotor_speed_max**2

    @property
    def hover_rotor_speed(self) -> float:
        """Rotor speed that holds the weight, rad/s."""
        return math.sqrt(self.weight / (4.0 * self.thrust_coefficient))

    def rotor_positions(self) -> np.ndarray:
        """Rotor positions in the body frame (X configuration, rotor 1 front-left), m, (4, 3)."""
        c = self.arm_length / math.sqrt(2.0)
        return np.array([[c, c, 0.0], [-c, c, 0.0], [-c, -c, 0.0], [c, -c, 0.0]])

    @staticmethod
    def rotor_directions() -> np.ndarray:
        """Sign of each rotor's reaction torque about body z, shape (4,)."""
        return np.array([1.0, -1.0, 1.0, -1.0])

    def allocation_matrix(self) -> np.ndarray:
        """Map from squared rotor speeds to (thrust N, moments N m), shape (4, 4)."""
        r = self.rotor_positions()
        kf, km = self.thrust_coefficient, self.drag_torque_coefficient
        return np.vstack([kf * np.ones(4), kf * r[:, 1], -kf * r[:, 0], km * self.rotor_directions()])


@dataclass(frozen=True, slots=True)
class MocapParams:
    """Motion-capture model feeding the position loop.

    Attributes:
        noise_m: standard deviation of position noise per axis, m.
        velocity_noise_m_s: standard deviation of velocity noise per axis, m/s.
        latency_s: delay from the true state to the controller, s (the simulator rounds it to
            whole physics steps, 1 ms at the default 1 kHz).
    """

    noise_m: float = 0.0
    velocity_noise_m_s: float = 0.0
    latency_s: float = 0.0

    def __post_init__(self) -> None:
        for f in ("noise_m", "velocity_noise_m_s", "latency_s"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v >= 0):
                raise ParameterError(f"mocap: {f} must be a finite number >= 0, got {v!r}")
        if self.latency_s > 1.0:
            raise ParameterError(f"mocap: latency_s must be at most 1 s, got {self.latency_s!r}")


@dataclass(frozen=True, slots=True)
class Plant:
    """What is simulated.

    Attributes:
        vehicle: the true vehicle's parameters.
        mocap: the motion-capture system feeding the position loop.
    """

    vehicle: VehicleParams
    mocap: MocapParams = MocapParams()


def _three(values: Iterable[float]) -> tuple[float, float, float]:
    """``tuple(values)``, typed as the per-axis triple it must be (``VehicleParams`` checks the length)."""
    return cast("tuple[float, float, float]", tuple(values))


@functools.cache
def crazyflie2() -> VehicleParams:
    """The nominal Crazyflie 2.0 from ``quadopt/data/crazyflie2.toml``."""
    text = resources.files("quadopt.data").joinpath("crazyflie2.toml").read_text(encoding="utf-8")
    v = tomllib.loads(text)["vehicle"]
    return VehicleParams(
        name=v["name"], mass=float(v["mass"]), inertia=_three(map(float, v["inertia"])),
        arm_length=float(v["arm_length"]), thrust_coefficient=float(v["thrust_coefficient"]),
        drag_torque_coefficient=float(v["drag_torque_coefficient"]),
        rotor_speed_min=float(v["rotor_speed_min"]), rotor_speed_max=float(v["rotor_speed_max"]),
        motor_time_constant=float(v["motor_time_constant"]), drag=_three(map(float, v["drag"])),
        gravity=float(v["gravity"]))


#: Keys accepted by ``--plant KEY=VALUE`` and a study's ``[plant]`` table, with their meaning.
PLANT_KEYS: dict[str, str] = {
    "mass_scale": "plant mass / model mass",
    "mass": "plant mass, kg",
    "inertia_scale": "plant inertia / model inertia",
    "thrust_scale": "plant thrust coefficient / model thrust coefficient",
    "drag_torque_scale": "plant rotor drag-torque coefficient / model",
    "motor_time_constant": "plant rotor-speed lag, s",
    "rotor_speed_max": "plant top rotor speed, rad/s",
    "drag": "plant linear drag on every axis, N/(m/s)",
    "drag_xy": "plant linear drag on x and y, N/(m/s)",
    "drag_z": "plant linear drag on z, N/(m/s)",
    "mocap_noise_m": "motion-capture position noise (std per axis), m",
    "mocap_velocity_noise_m_s": "motion-capture velocity noise (std per axis), m/s",
    "mocap_latency_s": "motion-capture latency, s",
}


def make_plant(model: VehicleParams | None = None, /, **overrides: float) -> Plant:
    """The plant: ``model`` with ``overrides`` (keys of :data:`PLANT_KEYS`) applied.

    Raises:
        ParameterError: an unknown key (the message lists the known ones) or a bad value.
    """
    if model is not None:
        expect_type(model, VehicleParams, "make_plant: model")
    model = model or crazyflie2()
    unknown = sorted(set(overrides) - set(PLANT_KEYS))
    if unknown:
        raise ParameterError(f"unknown plant key(s) {unknown}; known: {', '.join(PLANT_KEYS)}")
    o: dict[str, float] = {}
    for k, v in overrides.items():
        try:
            if isinstance(v, bool):
                raise TypeError
            x = float(v)
        except (TypeError, ValueError):
            raise ParameterError(f"plant key {k} must be a number, got {v!r}") from None
        if not math.isfinite(x) or x < 0 or (k.endswith("_scale") and x == 0):
            raise ParameterError(f"plant key {k} must be a finite number "
                                 f"{'> 0' if k.endswith('_scale') else '>= 0'}, got {v!r}")
        o[k] = x
    if "mass" in o and "mass_scale" in o:
        raise ParameterError("plant keys mass and mass_scale are exclusive; give one")
    drag = list(model.drag)
    if "drag" in o:
        drag = [o["drag"]] * 3
    if "drag_xy" in o:
        drag[0] = drag[1] = o["drag_xy"]
    if "drag_z" in o:
        drag[2] = o["drag_z"]
    vehicle = dataclasses.replace(
        model,
        name=f"{model.name}-plant",
        mass=o.get("mass", model.mass * o.get("mass_scale", 1.0)),
        inertia=_three(i * o.get("inertia_scale", 1.0) for i in model.inertia),
        thrust_coefficient=model.thrust_coefficient * o.get("thrust_scale", 1.0),
        drag_torque_coefficient=model.drag_torque_coefficient * o.get("drag_torque_scale", 1.0),
        motor_time_constant=o.get("motor_time_constant", model.motor_time_constant),
        rotor_speed_max=o.get("rotor_speed_max", model.rotor_speed_max),
        drag=_three(drag),
    )
    mocap = MocapParams(noise_m=o.get("mocap_noise_m", 0.0),
                        velocity_noise_m_s=o.get("mocap_velocity_noise_m_s", 0.0),
                        latency_s=o.get("mocap_latency_s", 0.0))
    return Plant(vehicle=vehicle, mocap=mocap)
