"""The controller contract, the onboard attitude loop every controller flies on, and shared geometry.

A *controller* is the offboard position loop: at the offboard rate (100 Hz by default) it
reads the motion-capture estimate of the state and the reference, and sends the onboard
loop a :class:`Command`: collective thrust and a desired attitude with body-rate
feed-forward (:attr:`CommandMode.ATTITUDE`, the report's interface), or collective thrust and
body rates only (:attr:`CommandMode.BODY_RATES`). Controllers are plugins of the entry-point
group ``quadopt.controllers`` (the report's SE(3) controller, ``se3``, is the default) and
follow :class:`Controller`; ``quadopt/controllers/README.md`` is the authors' page.

Two execution paths (:mod:`quadopt.sim` runs either):

- **compiled**: :meth:`Controller.compiled` returns a :class:`CompiledController`, a numba
  function with the signature :data:`CONTROLLER_SIGNATURE` and its parameter and state arrays;
  the simulator's compiled kernel calls it at every offboard tick (Crazyflow's step-function
  pattern: the kernel is built from the components it is given);
- **Python**: :meth:`Controller.compiled` returns None and the simulator steps its compiled
  attitude loop and physics to each offboard tick, then calls :meth:`Controller.step` with the
  state estimate (for controllers that call solvers, such as the CasADi MPC).

The onboard loop (the firmware's, on the vehicle's own attitude and rates, 500 Hz)::

    e_R = vee(R_des^T R - R^T R_des) / 2,   e_w = w - w_des
    tau = J (-K_R e_R - K_w e_w) + w x J w          (rates mode: e_R = 0)

The attitude gains multiply the model inertia J, so K_R is in s^-2 and K_w in s^-1 (the
course convention of the report's K_R = 500, K_w = 70, eqs. 8-9): the linearised attitude error
obeys e'' + K_w e' + K_R e = 0 on every axis. The mixer inverts the allocation matrix and
saturates each rotor speed to its limits. The gains live in ``quadopt/data/crazyflie2.toml``.
"""

from __future__ import annotations

import enum
import functools
import math
import tomllib
from collections.abc import Iterable
from dataclasses import dataclass, field
from importlib import resources
from typing import Any, ClassVar, Protocol, cast, runtime_checkable

import numba
import numpy as np
from numba import types

from quadopt.dynamics import FlightState
from quadopt.errors import ParameterError
from quadopt.flatness import FeasibilityLimits
from quadopt.plugin import Params, PluginSpec
from quadopt.vehicle import VehicleParams

__all__ = ["CommandMode", "Command", "AttitudeLoop", "attitude_loop", "ControlSetup", "CompiledController",
           "Controller", "CONTROLLER_SIGNATURE", "MEAS_SIZE", "REF_SIZE", "CMD_SIZE", "MODEL_SIZE", "pack_model",
           "pack_attitude_loop", "attitude_from_force", "attitude_control", "reference_row"]

#: Measurement handed to a compiled controller: position (3), velocity (3), attitude (4, x y z w),
#: body rates (3), from motion capture (delayed and noisy as the plant's mocap says).
MEAS_SIZE = 13
#: Reference row: position (3), velocity (3), acceleration (3), jerk (3), yaw, yaw rate.
REF_SIZE = 14
#: Command row: thrust u1 (N), attitude (4), body rates (3, rad/s), mode (a :class:`CommandMode`).
CMD_SIZE = 9

# Packed model indices (what the controller believes).
M_MASS, M_IXX, M_IYY, M_IZZ, M_G = range(5)
M_AINV = 5  # 16 entries of the inverse allocation matrix, row major
M_WMIN, M_WMAX, M_KF = 21, 22, 23
MODEL_SIZE = 24

#: The signature of a compiled controller step, ``step(t, meas, ref, model, params, state, out)``:
#: time (s), the measurement (:data:`MEAS_SIZE`), the reference row (:data:`REF_SIZE`), the
#: packed model (:func:`pack_model`), the controller's parameters and its state (updated in
#: place, carried from tick to tick), and the command to write (:data:`CMD_SIZE`). Compile it
#: with ``numba.njit(CONTROLLER_SIGNATURE, cache=True)``.
CONTROLLER_SIGNATURE = types.void(types.float64, types.float64[::1], types.float64[::1], types.float64[::1],
                                  types.float64[::1], types.float64[::1], types.float64[::1])


class CommandMode(enum.IntEnum):
    """What a command asks of the onboard loop."""

    ATTITUDE = 0
    """Collective thrust, desired attitude and body-rate feed-forward (the report's interface)."""
    BODY_RATES = 1
    """Collective thrust and desired body rates; the onboard loop tracks the rates only."""


@dataclass(frozen=True, slots=True)
class Command:
    """What the offboard loop sends to the onboard loop.

    Attributes:
        thrust: collective thrust u1, N.
        attitude: desired attitude quaternion (x, y, z, w), body to world, shape (4,)
            (ignored in rates mode).
        body_rates: desired body rates, rad/s, body frame, shape (3,).
        mode: attitude or rates mode.
    """

    thrust: float
    attitude: np.ndarray
    body_rates: np.ndarray
    mode: CommandMode = CommandMode.ATTITUDE

    def to_array(self) -> np.ndarray:
        """The command row (:data:`CMD_SIZE`,) the simulator logs and the onboard loop reads."""
        return np.concatenate([[float(self.thrust)], np.asarray(self.attitude, float).reshape(4),
                               np.asarray(self.body_rates, float).reshape(3), [float(self.mode)]])


@dataclass(frozen=True, slots=True)
class AttitudeLoop:
    """Gains of the onboard attitude loop (they multiply the inertia; see the module docstring).

    Attributes:
        k_r: attitude gains K_R per body axis, 1/s^2.
        k_w: body-rate gains K_w per body axis, 1/s.
    """

    k_r: tuple[float, float, float]
    k_w: tuple[float, float, float]

    def __post_init__(self) -> None:
        for f in ("k_r", "k_w"):
            v = getattr(self, f)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ParameterError(f"attitude loop: {f} must be three finite numbers >= 0, got {v!r}")


def _three(values: Iterable[float]) -> tuple[float, float, float]:
    """``tuple(values)``, typed as the per-axis triple it must be (``AttitudeLoop`` checks the length)."""
    return cast("tuple[float, float, float]", tuple(values))


@functools.cache
def attitude_loop() -> AttitudeLoop:
    """The Crazyflie's onboard attitude loop with the report's gains (``quadopt/data/crazyflie2.toml``)."""
    text = resources.files("quadopt.data").joinpath("crazyflie2.toml").read_text(encoding="utf-8")
    o = tomllib.loads(text)["onboard"]
    return AttitudeLoop(k_r=_three(map(float, o["attitude_gain"])), k_w=_three(map(float, o["rate_gain"])))


@dataclass(frozen=True, slots=True)
class ControlSetup:
    """What a controller is told before a flight.

    Attributes:
        model: the vehicle the controller believes it flies (not the plant).
        attitude_loop: the onboard loop it commands.
        rate_hz: the offboard rate it runs at, Hz.
        limits: the vehicle's flyable limits (thrust fraction, tilt, body rates).
    """

    model: VehicleParams
    attitude_loop: AttitudeLoop
    rate_hz: float
    limits: FeasibilityLimits = field(default_factory=FeasibilityLimits)

    @property
    def dt(self) -> float:
        """Offboard period, s."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True, eq=False)
class CompiledController:
    """A controller's compiled path.

    Attributes:
        step: a numba function compiled with :data:`CONTROLLER_SIGNATURE`.
        params: its parameter array, float64, shape (P,).
        state0: its initial state, float64, shape (S,) (may be empty); each flight starts from a copy.
        log_names: names of the first ``len(log_names)`` state entries, logged at every tick
            (``Flight.controller_log``), with units in the name (``mass_estimate_kg``).
    """

    step: Any
    params: np.ndarray
    state0: np.ndarray
    log_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name in ("params", "state0"):
            a = getattr(self, name)
            if not (isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == 1 and a.flags.c_contiguous):
                raise ParameterError(f"compiled controller: {name} must be a contiguous 1-D float64 array")
        if len(self.log_names) > self.state0.size:
            raise ParameterError(f"compiled controller: {len(self.log_names)} log names for a state of "
                                 f"{self.state0.size} entries")


@runtime_checkable
class Controller(Protocol):
    """The controller contract.

    A controller class is registered in the entry-point group ``quadopt.controllers``, takes
    its tunable parameters (``spec.params``: gains, limits, options) as keyword arguments,
    validated by ``spec.bind``, and provides the offboard position loop through one of the two
    paths: :meth:`compiled` returns a :class:`CompiledController`, or None and then
    :meth:`start` and :meth:`step` are called from Python at every offboard tick. An
    unrecoverable solver failure is a :class:`quadopt.errors.ControllerError` raised from
    :meth:`step`: the simulator ends the flight with status ``controller_failed``.
    """

    spec: ClassVar[PluginSpec]
    #: Its validated parameters, ``self.spec.bind(params)`` of the constructor's keyword arguments.
    params: Params
    #: Names of the values :meth:`step` returns in its log (Python path), with units.
    log_names: tuple[str, ...]

    @property
    def commands_body_rates(self) -> bool:
        """True when the commands carry body rates worth plotting (not only the yaw rate)."""
        ...

    def compiled(self, setup: ControlSetup) -> CompiledController | None:
        """The compiled path for ``setup``, or None for the Python path."""
        ...

    def start(self, setup: ControlSetup, reference: np.ndarray) -> None:
        """Python path: prepare a flight for ``setup``; ``reference`` is the whole reference, one row
        (:data:`REF_SIZE`) per offboard tick, held at its end after the trajectory ends."""
        ...

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        """Python path: the command at tick ``k`` (time ``t``, s) from the estimate ``state``, and the
        values to log (``len(log_names)``,)."""
        ...


def pack_model(v: VehicleParams) -> np.ndarray:
    """Pack the controller's vehicle model for the compiled kernels, shape (:data:`MODEL_SIZE`,)."""
    ainv = np.linalg.inv(v.allocation_matrix())
    return np.concatenate([[v.mass, *v.inertia, v.gravity], ainv.ravel(),
                           [v.rotor_speed_min, v.rotor_speed_max, v.thrust_coefficient]])


def pack_attitude_loop(a: AttitudeLoop) -> np.ndarray:
    """Pack the onboard gains, [K_R (3), K_w (3)], shape (6,)."""
    return np.array([*a.k_r, *a.k_w], dtype=float)


def reference_row(position: np.ndarray, velocity: np.ndarray | None = None, acceleration: np.ndarray | None = None,
                  jerk: np.ndarray | None = None, yaw: float = 0.0, yaw_rate: float = 0.0) -> np.ndarray:
    """One reference row (:data:`REF_SIZE`,) from ``position`` (m), ``velocity`` (m/s), ``acceleration``
    (m/s^2), ``jerk`` (m/s^3), ``yaw`` (rad) and ``yaw_rate`` (rad/s); missing derivatives are zero."""
    z = np.zeros(3)
    parts = [np.asarray(x if x is not None else z, dtype=float).reshape(3)
             for x in (position, velocity, acceleration, jerk)]
    return np.concatenate(parts + [np.array([yaw, yaw_rate], dtype=float)])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def attitude_from_force(fx, fy, fz, yaw, out):  # pragma: no cover - compiled
    """Eqs. 4-5: the attitude whose body z is along the force (N) and whose heading is ``yaw`` (rad).

    Writes the quaternion (x, y, z, w) into ``out[0:4]`` (w >= 0) and the rotation matrix
    [b1 b2 b3] row-major into ``out[4:13]``; returns |F|. A force below 1e-9 N counts as up.
    """
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    if nf > 1e-9:
        zx, zy, zz = fx / nf, fy / nf, fz / nf
    else:
        zx, zy, zz = 0.0, 0.0, 1.0
    ax, ay = math.cos(yaw), math.sin(yaw)
    # b2 = b3 x a_psi  (a_psi has no z component)
    cx = -zz * ay
    cy = zz * ax
    cz = zx * ay - zy * ax
    nc = math.sqrt(cx * cx + cy * cy + cz * cz)
    if nc < 1e-9:  # thrust horizontal along the heading: keep the body y axis horizontal
        cx, cy, cz, nc = -ay, ax, 0.0, 1.0
    yx, yy, yz = cx / nc, cy / nc, cz / nc
    # b1 = b2 x b3
    xx = yy * zz - yz * zy
    xy = yz * zx - yx * zz
    xz = yx * zy - yy * zx
    r00, r01, r02 = xx, yx, zx
    r10, r11, r12 = xy, yy, zy
    r20, r21, r22 = xz, yz, zz
    _matrix_to_quat(r00, r01, r02, r10, r11, r12, r20, r21, r22, out)
    out[4] = r00
    out[5] = r01
    out[6] = r02
    out[7] = r10
    out[8] = r11
    out[9] = r12
    out[10] = r20
    out[11] = r21
    out[12] = r22
    return nf


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _matrix_to_quat(r00, r01, r02, r10, r11, r12, r20, r21, r22, out):  # pragma: no cover - compiled
    """Quaternion (x, y, z, w), w >= 0, of a rotation matrix, into ``out[0:4]``."""
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        ow = 0.25 * s
        ox = (r21 - r12) / s
        oy = (r02 - r20) / s
        oz = (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = math.sqrt(1.0 + r00 - r11 - r22) * 2.0
        ow = (r21 - r12) / s
        ox = 0.25 * s
        oy = (r01 + r10) / s
        oz = (r02 + r20) / s
    elif r11 > r22:
        s = math.sqrt(1.0 + r11 - r00 - r22) * 2.0
        ow = (r02 - r20) / s
        ox = (r01 + r10) / s
        oy = 0.25 * s
        oz = (r12 + r21) / s
    else:
        s = math.sqrt(1.0 + r22 - r00 - r11) * 2.0
        ow = (r10 - r01) / s
        ox = (r02 + r20) / s
        oy = (r12 + r21) / s
        oz = 0.25 * s
    if ow < 0.0:
        ox, oy, oz, ow = -ox, -oy, -oz, -ow
    out[0] = ox
    out[1] = oy
    out[2] = oz
    out[3] = ow


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _command_matrix(cmd, rdes):  # pragma: no cover - compiled
    """Rotation matrix (row-major, into ``rdes`` (9,)) of the command's quaternion, normalised."""
    qx, qy, qz, qw = cmd[1], cmd[2], cmd[3], cmd[4]
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if n < 1e-12 or n != n:
        qx, qy, qz, qw, n = 0.0, 0.0, 0.0, 1.0, 1.0
    qx, qy, qz, qw = qx / n, qy / n, qz / n, qw / n
    rdes[0] = 1.0 - 2.0 * (qy * qy + qz * qz)
    rdes[1] = 2.0 * (qx * qy - qw * qz)
    rdes[2] = 2.0 * (qx * qz + qw * qy)
    rdes[3] = 2.0 * (qx * qy + qw * qz)
    rdes[4] = 1.0 - 2.0 * (qx * qx + qz * qz)
    rdes[5] = 2.0 * (qy * qz - qw * qx)
    rdes[6] = 2.0 * (qx * qz - qw * qy)
    rdes[7] = 2.0 * (qy * qz + qw * qx)
    rdes[8] = 1.0 - 2.0 * (qx * qx + qy * qy)


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _attitude_control(x, cmd, rdes, model, onboard, ncmd):  # pragma: no cover - compiled
    """Onboard loop on the vehicle's state ``x`` (its attitude ``x[6:10]`` and body rates
    ``x[10:13]``): moments from the attitude error (none in rates mode), then the mixer; writes
    rotor speeds ``ncmd`` (4,). ``rdes`` is the command's rotation matrix (row-major)."""
    w0, w1, w2 = x[10], x[11], x[12]
    ewx = w0 - cmd[5]
    ewy = w1 - cmd[6]
    ewz = w2 - cmd[7]
    erx = ery = erz = 0.0
    if cmd[8] < 0.5:  # attitude mode
        qx, qy, qz, qw = x[6], x[7], x[8], x[9]
        a00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        a01 = 2.0 * (qx * qy - qw * qz)
        a02 = 2.0 * (qx * qz + qw * qy)
        a10 = 2.0 * (qx * qy + qw * qz)
        a11 = 1.0 - 2.0 * (qx * qx + qz * qz)
        a12 = 2.0 * (qy * qz - qw * qx)
        a20 = 2.0 * (qx * qz - qw * qy)
        a21 = 2.0 * (qy * qz + qw * qx)
        a22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        d00, d01, d02 = rdes[0], rdes[1], rdes[2]
        d10, d11, d12 = rdes[3], rdes[4], rdes[5]
        d20, d21, d22 = rdes[6], rdes[7], rdes[8]
        # M = R_des^T R ; e_R = 0.5 * (M21 - M12, M02 - M20, M10 - M01)
        m01 = d00 * a01 + d10 * a11 + d20 * a21
        m02 = d00 * a02 + d10 * a12 + d20 * a22
        m10 = d01 * a00 + d11 * a10 + d21 * a20
        m12 = d01 * a02 + d11 * a12 + d21 * a22
        m20 = d02 * a00 + d12 * a10 + d22 * a20
        m21 = d02 * a01 + d12 * a11 + d22 * a21
        erx = 0.5 * (m21 - m12)
        ery = 0.5 * (m02 - m20)
        erz = 0.5 * (m10 - m01)
    ixx, iyy, izz = model[M_IXX], model[M_IYY], model[M_IZZ]
    tx = ixx * (-onboard[0] * erx - onboard[3] * ewx) + (w1 * izz * w2 - w2 * iyy * w1)
    ty = iyy * (-onboard[1] * ery - onboard[4] * ewy) + (w2 * ixx * w0 - w0 * izz * w2)
    tz = izz * (-onboard[2] * erz - onboard[5] * ewz) + (w0 * iyy * w1 - w1 * ixx * w0)
    u0 = cmd[0]
    wmin2 = model[M_WMIN] * model[M_WMIN]
    wmax2 = model[M_WMAX] * model[M_WMAX]
    for i in range(4):  # squared speeds = A^-1 (u1, tau), saturated
        r = M_AINV + 4 * i
        s = model[r] * u0 + model[r + 1] * tx + model[r + 2] * ty + model[r + 3] * tz
        s = min(max(s, wmin2), wmax2)
        ncmd[i] = math.sqrt(s)


def attitude_control(attitude: np.ndarray, body_rates: np.ndarray, command: Command, model: VehicleParams,
                     loop: AttitudeLoop | None = None) -> np.ndarray:
    """One step of the onboard attitude loop and mixer.

    Args:
        attitude: the vehicle's attitude quaternion (x, y, z, w), (4,).
        body_rates: the vehicle's body rates, rad/s, (3,).
        command: what the offboard loop sent.
        model: the controller's vehicle model (inertia, allocation, rotor limits).
        loop: onboard gains (default: the report's, :func:`attitude_loop`).
    Returns:
        rotor-speed commands, rad/s, (4,), saturated to the model's limits.
    """
    cmd = command.to_array()
    rdes = np.empty(9)
    _command_matrix(cmd, rdes)
    n = np.empty(4)
    x = np.zeros(13)
    x[6:10] = np.asarray(attitude, float).reshape(4)
    x[10:13] = np.asarray(body_rates, float).reshape(3)
    _attitude_control(x, cmd, rdes, pack_model(model), pack_attitude_loop(loop or attitude_loop()), n)
    return n
