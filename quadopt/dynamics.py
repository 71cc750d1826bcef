"""Quadrotor rigid-body and rotor dynamics (SI units, world frame z up, body rates in body frame).

State layout, shape (17,)::

    [0:3]   position p, m (world)
    [3:6]   velocity v, m/s (world)
    [6:10]  attitude quaternion q = (x, y, z, w), body to world, scalar last
    [10:13] body rates w, rad/s (body)
    [13:17] rotor speeds, rad/s

Equations: ``p' = v``; ``m v' = R e3 T - D v - m g e3``; ``q' = q (x) (w, 0) / 2``;
``J w' = tau - w x J w``; first-order rotor lag ``n' = (n_cmd - n) / tau_m`` with the
command saturated to ``[n_min, n_max]``. Thrust ``T = kf sum n_i^2``, moments from the
X-configuration geometry (:meth:`VehicleParams.allocation_matrix`). Integration: fixed-step
RK4 with the rotor command held over the step, quaternion renormalised after each step.
The kernels are compiled with numba and take packed parameter arrays (:func:`pack_plant`),
in strict IEEE arithmetic: no fused multiply-adds or reciprocal divisions (numba's ``fastmath``
would make the step a quarter faster, but the compiler fuses differently depending on how a
kernel was compiled and inlined, and a flight on a delayed, noisy plant turns that 1e-15 into
centimetres: one run would not fly as the same run did in another process).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from quadopt.errors import ParameterError
from quadopt.vehicle import VehicleParams

__all__ = ["STATE_SIZE", "FlightState", "pack_plant", "hover_state", "state_derivative", "rk4_step"]

STATE_SIZE = 17

# Packed plant parameter indices.
P_MASS, P_IXX, P_IYY, P_IZZ, P_KF, P_KM, P_ARM, P_WMIN, P_WMAX, P_TAU, P_DX, P_DY, P_DZ, P_G = range(14)
PLANT_SIZE = 14


@dataclass(frozen=True, slots=True)
class FlightState:
    """The vehicle's state at one instant, the typed form of the (17,) layout above.

    Attributes:
        position: m, world frame, shape (3,).
        velocity: m/s, world frame, shape (3,).
        attitude: quaternion (x, y, z, w), body to world, shape (4,).
        body_rates: rad/s, body frame, shape (3,).
        rotor_speeds: rad/s, shape (4,).
    """

    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray
    body_rates: np.ndarray
    rotor_speeds: np.ndarray

    @classmethod
    def from_vector(cls, x: np.ndarray) -> FlightState:
        """The state of the (17,) vector ``x`` (copies)."""
        x = np.asarray(x, dtype=float)
        if x.shape != (STATE_SIZE,):
            raise ParameterError(f"a flight state vector has shape ({STATE_SIZE},), got {x.shape}")
        return cls(position=x[0:3].copy(), velocity=x[3:6].copy(), attitude=x[6:10].copy(),
                   body_rates=x[10:13].copy(), rotor_speeds=x[13:17].copy())

    @classmethod
    def hover(cls, position: np.ndarray, vehicle: VehicleParams, yaw: float = 0.0) -> FlightState:
        """At rest at ``position`` (m), level, heading ``yaw`` (rad), rotors at ``vehicle``'s hover speed."""
        return cls.from_vector(hover_state(np.asarray(position, dtype=float), vehicle, yaw))

    def to_vector(self) -> np.ndarray:
        """The (17,) vector of this state (the simulator's layout)."""
        parts = (("position", self.position, 3), ("velocity", self.velocity, 3), ("attitude", self.attitude, 4),
                 ("body_rates", self.body_rates, 3), ("rotor_speeds", self.rotor_speeds, 4))
        out = []
        for name, value, n in parts:
            a = np.asarray(value, dtype=float).reshape(-1)
            if a.shape != (n,):
                raise ParameterError(f"flight state: {name} must have {n} values, got shape {np.shape(value)}")
            out.append(a)
        return np.concatenate(out)


def pack_plant(v: VehicleParams) -> np.ndarray:
    """Pack a vehicle's physical parameters for the compiled kernels, shape (14,)."""
    return np.array([v.mass, *v.inertia, v.thrust_coefficient, v.drag_torque_coefficient, v.arm_length,
                     v.rotor_speed_min, v.rotor_speed_max, v.motor_time_constant, *v.drag, v.gravity])


def hover_state(position: np.ndarray, vehicle: VehicleParams, yaw: float = 0.0) -> np.ndarray:
    """State (17,) at rest at ``position`` (m), level, heading ``yaw`` (rad), rotors at the hover
    speed of ``vehicle``."""
    x = np.zeros(STATE_SIZE)
    x[0:3] = position
    x[6:10] = (0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0))
    x[13:17] = vehicle.hover_rotor_speed
    return x


@numba.njit(cache=True, nogil=True, inline="always", error_model="numpy")
def _derivative(w, s, ncmd, prm, o):  # pragma: no cover - compiled
    """Row ``o`` of ``w`` = f(row ``s`` of ``w``, ncmd) for the packed plant ``prm``; ``w`` is (rows, 17).

    (Rows of one 2-D array rather than 1-D views: a view costs reference counting in the hot loop.)
    """
    m = prm[P_MASS]
    kf = prm[P_KF]
    km = prm[P_KM]
    c = prm[P_ARM] * 0.7071067811865476
    qx, qy, qz, qw = w[s, 6], w[s, 7], w[s, 8], w[s, 9]
    wx, wy, wz = w[s, 10], w[s, 11], w[s, 12]
    s0 = w[s, 13] * w[s, 13]
    s1 = w[s, 14] * w[s, 14]
    s2 = w[s, 15] * w[s, 15]
    s3 = w[s, 16] * w[s, 16]
    # rotors at (c, c), (-c, c), (-c, -c), (c, -c); reaction torque signs +, -, +, -
    thrust = kf * (s0 + s1 + s2 + s3)
    tx = kf * c * (s0 + s1 - s2 - s3)
    ty = -kf * c * (s0 - s1 - s2 + s3)
    tz = km * (s0 - s1 + s2 - s3)
    # body z axis in the world frame: third column of R(q)
    r02 = 2.0 * (qx * qz + qw * qy)
    r12 = 2.0 * (qy * qz - qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    w[o, 0] = w[s, 3]
    w[o, 1] = w[s, 4]
    w[o, 2] = w[s, 5]
    w[o, 3] = (r02 * thrust - prm[P_DX] * w[s, 3]) / m
    w[o, 4] = (r12 * thrust - prm[P_DY] * w[s, 4]) / m
    w[o, 5] = (r22 * thrust - prm[P_DZ] * w[s, 5]) / m - prm[P_G]
    # q' = 0.5 q (x) (w, 0), scalar last
    w[o, 6] = 0.5 * (qw * wx + qy * wz - qz * wy)
    w[o, 7] = 0.5 * (qw * wy + qz * wx - qx * wz)
    w[o, 8] = 0.5 * (qw * wz + qx * wy - qy * wx)
    w[o, 9] = -0.5 * (qx * wx + qy * wy + qz * wz)
    ixx, iyy, izz = prm[P_IXX], prm[P_IYY], prm[P_IZZ]
    w[o, 10] = (tx - (wy * izz * wz - wz * iyy * wy)) / ixx
    w[o, 11] = (ty - (wz * ixx * wx - wx * izz * wz)) / iyy
    w[o, 12] = (tz - (wx * iyy * wy - wy * ixx * wx)) / izz
    tau = prm[P_TAU]
    for i in range(4):
        w[o, 13 + i] = (ncmd[i] - w[s, 13 + i]) / tau


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _rk4(x, ncmd, prm, dt, work):  # pragma: no cover - compiled
    """Advance ``x`` (17,) in place by ``dt`` with RK4; ``work`` is scratch of shape (5, 17)
    (rows: the four slopes, then the stage state)."""
    for i in range(STATE_SIZE):
        work[4, i] = x[i]
    _derivative(work, 4, ncmd, prm, 0)
    for i in range(STATE_SIZE):
        work[4, i] = x[i] + 0.5 * dt * work[0, i]
    _derivative(work, 4, ncmd, prm, 1)
    for i in range(STATE_SIZE):
        work[4, i] = x[i] + 0.5 * dt * work[1, i]
    _derivative(work, 4, ncmd, prm, 2)
    for i in range(STATE_SIZE):
        work[4, i] = x[i] + dt * work[2, i]
    _derivative(work, 4, ncmd, prm, 3)
    for i in range(STATE_SIZE):
        x[i] += dt / 6.0 * (work[0, i] + 2.0 * work[1, i] + 2.0 * work[2, i] + work[3, i])
    qn = np.sqrt(x[6] * x[6] + x[7] * x[7] + x[8] * x[8] + x[9] * x[9])
    for i in range(6, 10):
        x[i] /= qn


def state_derivative(x: np.ndarray, rotor_speed_cmd: np.ndarray, vehicle: VehicleParams) -> np.ndarray:
    """Time derivative of the state ``x`` (17,) of ``vehicle`` under ``rotor_speed_cmd`` (4,), rad/s
    (not saturated), shape (17,)."""
    w = np.empty((2, STATE_SIZE))
    w[0] = np.asarray(x, dtype=float)
    _derivative(w, 0, np.ascontiguousarray(rotor_speed_cmd, dtype=float), pack_plant(vehicle), 1)
    return w[1].copy()


def rk4_step(x: np.ndarray, rotor_speed_cmd: np.ndarray, vehicle: VehicleParams, dt: float) -> np.ndarray:
    """The state (17,) of ``vehicle`` after one RK4 step of ``dt`` seconds from ``x`` (17,) under
    ``rotor_speed_cmd`` (4,), rad/s, saturated to the rotor limits."""
    out = np.array(x, dtype=float)
    cmd = np.clip(np.asarray(rotor_speed_cmd, dtype=float), vehicle.rotor_speed_min, vehicle.rotor_speed_max)
    _rk4(out, cmd, pack_plant(vehicle), float(dt), np.empty((5, STATE_SIZE)))
    return out
