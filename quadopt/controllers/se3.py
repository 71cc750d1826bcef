"""``se3``: the lab report's geometric (SE(3)) controller, the shared default (eqs. 1-9).

Position loop (offboard, on motion-capture data)::

    r_des''  = r_T'' - Kd (r' - r_T') - Kp (r - r_T)                  (1)
    F_des    = m r_des'' + [0, 0, m g]                                (2)
    u1       = b3^T F_des                                             (3)
    b3_des   = F_des / |F_des|,  b2_des = b3_des x a_psi / |...|      (4)
    b1_des   = b2_des x b3_des,  a_psi = [cos psi_T, sin psi_T, 0]    (5)

It sends u1, R_des (as a quaternion) and the desired body rates to the onboard attitude loop
(:mod:`quadopt.control`): the yaw rate about the desired body z, plus, with
``feedforward=true``, the roll and pitch rates that the reference jerk asks for (Mellinger and
Kumar 2011; off in the report). Gains: ``Kp = diag(kp_xy, kp_xy, kp_z)`` (eq. 6: 5, 5, 11 s^-2)
and ``Kd = 2 damping sqrt(Kp)`` (eq. 7: critically damped, ``damping = 1``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numba
import numpy as np

from quadopt.control import (
    CMD_SIZE,
    CONTROLLER_SIGNATURE,
    M_G,
    M_MASS,
    Command,
    CommandMode,
    CompiledController,
    ControlSetup,
    attitude_from_force,
    pack_model,
)
from quadopt.dynamics import FlightState
from quadopt.plugin import ParamSpec, PluginSpec

__all__ = ["SE3", "SE3_PARAMS", "se3_gains"]

#: The report's gains (eqs. 6-7) as se3's parameters: the one place they are written.
SE3_PARAMS = (
    ParamSpec("kp_xy", 5.0, low=0.0, high=1e4, description="position gain on x and y, 1/s^2 (report: 5)"),
    ParamSpec("kp_z", 11.0, low=0.0, high=1e4, description="position gain on z, 1/s^2 (report: 11)"),
    ParamSpec("damping", 1.0, low=0.0, high=100.0,
              description="damping ratio of each axis: Kd = 2 damping sqrt(Kp), 1/s (report: 1, critical)"),
    ParamSpec("feedforward", False,
              description="add the body-rate feed-forward from the reference jerk (Mellinger-Kumar; "
                          "off in the report)"),
)

# Packed parameter indices of se3 (and of controllers built on it).
P_KP, P_KD, P_FF = 0, 3, 6
SE3_PARAMS_SIZE = 7


def se3_gains(params: Any) -> tuple[np.ndarray, np.ndarray]:
    """Kp (1/s^2) and Kd (1/s) per world axis, shape (3,) each, from bound se3 ``params``."""
    kp = np.array([params.kp_xy, params.kp_xy, params.kp_z], dtype=float)
    return kp, 2.0 * params.damping * np.sqrt(kp)


def pack_se3(params: Any) -> np.ndarray:
    """se3's parameter array [Kp (3), Kd (3), feed-forward flag] from bound se3 ``params``."""
    kp, kd = se3_gains(params)
    return np.concatenate([kp, kd, [1.0 if params.feedforward else 0.0]])


@numba.njit(cache=True, nogil=True, error_model="numpy")
def geometric_command(meas, ref, model, params, mass, out):  # pragma: no cover - compiled
    """Eqs. 1-5 (+ optional jerk feed-forward) with the mass ``mass`` (kg); writes the command
    ``out`` (:data:`~quadopt.control.CMD_SIZE`). The building block of ``se3`` and ``se3-adaptive``."""
    g = model[M_G]
    fx = mass * (ref[6] - params[P_KD] * (meas[3] - ref[3]) - params[P_KP] * (meas[0] - ref[0]))
    fy = mass * (ref[7] - params[P_KD + 1] * (meas[4] - ref[4]) - params[P_KP + 1] * (meas[1] - ref[1]))
    fz = mass * (ref[8] - params[P_KD + 2] * (meas[5] - ref[5]) - params[P_KP + 2] * (meas[2] - ref[2])) + mass * g
    qx, qy, qz, qw = meas[6], meas[7], meas[8], meas[9]
    b3x = 2.0 * (qx * qz + qw * qy)
    b3y = 2.0 * (qy * qz - qw * qx)
    b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
    u1 = b3x * fx + b3y * fy + b3z * fz
    att = np.empty(13)
    nf = attitude_from_force(fx, fy, fz, ref[12], att)
    zx, zy, zz = att[6], att[9], att[12]  # b3_des (third column)
    wxd = 0.0
    wyd = 0.0
    wzd = ref[13] * zz
    if params[P_FF] > 0.5 and u1 > 1e-9:
        jx, jy, jz = mass * ref[9] / nf, mass * ref[10] / nf, mass * ref[11] / nf
        d = jx * zx + jy * zy + jz * zz
        hx, hy, hz = jx - d * zx, jy - d * zy, jz - d * zz
        wxd = -(hx * att[5] + hy * att[8] + hz * att[11])  # -h . b2_des
        wyd = hx * att[4] + hy * att[7] + hz * att[10]  # h . b1_des
    out[0] = u1
    out[1] = att[0]
    out[2] = att[1]
    out[3] = att[2]
    out[4] = att[3]
    out[5] = wxd
    out[6] = wyd
    out[7] = wzd
    out[8] = 0.0  # CommandMode.ATTITUDE


@numba.njit(CONTROLLER_SIGNATURE, cache=True, nogil=True, error_model="numpy")
def se3_step(t, meas, ref, model, params, state, out):  # pragma: no cover - compiled
    """The compiled path of ``se3`` (:data:`~quadopt.control.CONTROLLER_SIGNATURE`)."""
    geometric_command(meas, ref, model, params, model[M_MASS], out)


class SE3:
    """The report's geometric controller; the default of every flight.

    Args:
        **params: the parameters of ``spec`` (``quadopt controllers`` lists them): ``kp_xy``,
            ``kp_z`` (1/s^2), ``damping`` (Kd = 2 damping sqrt(Kp)), ``feedforward``.
    """

    spec: ClassVar[PluginSpec] = PluginSpec(
        name="se3",
        description="the report's geometric SE(3) controller (eqs. 1-9): thrust and attitude to the onboard loop",
        params=SE3_PARAMS,
        capabilities=frozenset({"compiled", "report"}),
    )
    log_names: tuple[str, ...] = ()

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)
        self._packed = pack_se3(self.params)
        self._model: Any = None

    @property
    def commands_body_rates(self) -> bool:
        """True with the jerk feed-forward (roll and pitch rates); otherwise only the yaw rate."""
        return bool(self.params.feedforward)

    def compiled(self, setup: ControlSetup) -> CompiledController:
        """The compiled path: :func:`se3_step` and the packed gains (``setup`` is not needed)."""
        return CompiledController(step=se3_step, params=self._packed.copy(), state0=np.zeros(0))

    def start(self, setup: ControlSetup, reference: np.ndarray) -> None:
        """Python path (the same law, for tests and as an example): remember ``setup``'s model and
        the ``reference`` rows."""
        self._model = pack_model(setup.model)
        self._reference = np.ascontiguousarray(reference, dtype=float)

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        """Python path: the command at tick ``k`` from ``state``."""
        meas = np.concatenate([state.position, state.velocity, state.attitude, state.body_rates])
        out = np.empty(CMD_SIZE)
        se3_step(float(t), np.ascontiguousarray(meas, dtype=float), self._reference[k], self._model, self._packed,
                 np.zeros(0), out)
        return Command(thrust=float(out[0]), attitude=out[1:5].copy(), body_rates=out[5:8].copy(),
                       mode=CommandMode(int(out[8]))), np.zeros(0)
