"""The lab report's geometric (SE(3)) controller, shared by every trajectory generator.

Position loop (offboard, eqs. 1-5), run at the position rate on motion-capture data::

    r_des''  = r_T'' - Kd (r' - r_T') - Kp (r - r_T)                  (1)
    F_des    = m r_des'' + [0, 0, m g]                                (2)
    u1       = b3^T F_des                                             (3)
    b3_des   = F_des / |F_des|,  b2_des = b3_des x a_psi / |...|      (4)
    b1_des   = b2_des x b3_des,  a_psi = [cos psi_T, sin psi_T, 0]    (5)

It sends the collective thrust u1, the desired attitude R_des (as a quaternion) and the
desired body rates (yaw rate; optionally a jerk feed-forward) to the onboard attitude loop,
which runs faster (500 Hz) on the vehicle's own attitude and rate estimates::

    e_R = vee(R_des^T R - R^T R_des) / 2,   e_w = w - w_des
    tau = J (-K_R e_R - K_w e_w) + w x J w

The attitude gains multiply the model inertia J, so K_R is in s^-2 and K_w in s^-1 (the
course convention the report's gains KR = 500, Kw = 70 come from): the linearised attitude
error obeys e'' + K_w e' + K_R e = 0 on every axis, whatever the vehicle's inertia.
The mixer inverts the allocation matrix and saturates each rotor speed to its limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from quadopt.errors import ParameterError
from quadopt.vehicle import VehicleParams

__all__ = ["ControllerGains", "Command", "pack_model", "pack_gains", "position_control", "attitude_control"]


#: The report's position gains Kp (eq. 6), 1/s^2.
_REPORT_KP = (5.0, 5.0, 11.0)


def _report_kd() -> tuple[float, float, float]:
    return tuple(2.0 * math.sqrt(k) for k in _REPORT_KP)  # type: ignore[return-value]


@dataclass(frozen=True, slots=True)
class ControllerGains:
    """Gains of the geometric controller; defaults are the report's eqs. 6-9.

    Attributes:
        kp: position gains, 1/s^2, per world axis (eq. 6: diag(5, 5, 11)).
        kd: velocity gains, 1/s, per world axis (eq. 7: 2 sqrt(Kp), critically damped).
        k_r: attitude gains, 1/s^2, per body axis, multiplying the inertia (eq. 8: 500).
        k_w: body-rate gains, 1/s, per body axis, multiplying the inertia (eq. 9: 70).
        body_rate_feedforward: add the flatness body-rate feed-forward from the reference jerk
            (Mellinger & Kumar 2011) to the yaw rate; off in the report.
    """

    kp: tuple[float, float, float] = _REPORT_KP
    kd: tuple[float, float, float] = _report_kd()
    k_r: tuple[float, float, float] = (500.0, 500.0, 500.0)
    k_w: tuple[float, float, float] = (70.0, 70.0, 70.0)
    body_rate_feedforward: bool = False

    def __post_init__(self) -> None:
        for f in ("kp", "kd", "k_r", "k_w"):
            v = getattr(self, f)
            if len(v) != 3 or not all(math.isfinite(x) and x >= 0 for x in v):
                raise ParameterError(f"controller gain {f} must be three finite numbers >= 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class Command:
    """What the position loop sends to the onboard attitude loop.

    Attributes:
        thrust: collective thrust u1, N.
        attitude: desired attitude quaternion (x, y, z, w), body to world.
        body_rates: desired body rates, rad/s (body frame).
    """

    thrust: float
    attitude: np.ndarray
    body_rates: np.ndarray


# Packed model indices (what the controller believes).
M_MASS, M_IXX, M_IYY, M_IZZ, M_G = range(5)
M_AINV = 5  # 16 entries of the inverse allocation matrix, row major
M_WMIN, M_WMAX = 21, 22
MODEL_SIZE = 23
# Packed gain indices.
G_KP, G_KD, G_KR, G_KW, G_FF = 0, 3, 6, 9, 12
GAINS_SIZE = 13


def pack_model(v: VehicleParams) -> np.ndarray:
    """Pack the controller's vehicle model for the compiled kernels, shape (23,)."""
    ainv = np.linalg.inv(v.allocation_matrix())
    return np.concatenate([[v.mass, *v.inertia, v.gravity], ainv.ravel(), [v.rotor_speed_min, v.rotor_speed_max]])


def pack_gains(g: ControllerGains) -> np.ndarray:
    """Pack the gains for the compiled kernels, shape (13,)."""
    return np.array([*g.kp, *g.kd, *g.k_r, *g.k_w, 1.0 if g.body_rate_feedforward else 0.0])


@numba.njit(cache=True, nogil=True)
def _position_control(p, v, q, ref, model, gains, out):  # pragma: no cover - compiled
    """Eqs. 1-5. ``ref`` = [p(3), v(3), a(3), j(3), yaw, yaw_rate]; writes ``out`` (17,):
    [u1, q_des(4), w_des(3), R_des row-major(9)]."""
    m = model[M_MASS]
    g = model[M_G]
    fx = m * (ref[6] - gains[G_KD] * (v[0] - ref[3]) - gains[G_KP] * (p[0] - ref[0]))
    fy = m * (ref[7] - gains[G_KD + 1] * (v[1] - ref[4]) - gains[G_KP + 1] * (p[1] - ref[1]))
    fz = m * (ref[8] - gains[G_KD + 2] * (v[2] - ref[5]) - gains[G_KP + 2] * (p[2] - ref[2])) + m * g
    qx, qy, qz, qw = q[0], q[1], q[2], q[3]
    b3x = 2.0 * (qx * qz + qw * qy)
    b3y = 2.0 * (qy * qz - qw * qx)
    b3z = 1.0 - 2.0 * (qx * qx + qy * qy)
    u1 = b3x * fx + b3y * fy + b3z * fz
    nf = math.sqrt(fx * fx + fy * fy + fz * fz)
    if nf > 1e-9:
        zx, zy, zz = fx / nf, fy / nf, fz / nf
    else:
        zx, zy, zz = 0.0, 0.0, 1.0
    ax, ay = math.cos(ref[12]), math.sin(ref[12])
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
    # rotation matrix with columns b1, b2, b3 -> quaternion (x, y, z, w)
    r00, r01, r02 = xx, yx, zx
    r10, r11, r12 = xy, yy, zy
    r20, r21, r22 = xz, yz, zz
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
    # desired body rates: yaw rate, plus optional jerk feed-forward (Mellinger & Kumar 2011)
    wxd = 0.0
    wyd = 0.0
    wzd = ref[13] * zz
    if gains[G_FF] > 0.5 and u1 > 1e-9:
        jx, jy, jz = m * ref[9] / nf, m * ref[10] / nf, m * ref[11] / nf
        d = jx * zx + jy * zy + jz * zz
        hx, hy, hz = jx - d * zx, jy - d * zy, jz - d * zz
        wxd = -(hx * yx + hy * yy + hz * yz)
        wyd = hx * xx + hy * xy + hz * xz
    out[0] = u1
    out[1] = ox
    out[2] = oy
    out[3] = oz
    out[4] = ow
    out[5] = wxd
    out[6] = wyd
    out[7] = wzd
    out[8] = r00
    out[9] = r01
    out[10] = r02
    out[11] = r10
    out[12] = r11
    out[13] = r12
    out[14] = r20
    out[15] = r21
    out[16] = r22


@numba.njit(cache=True, nogil=True)
def _attitude_control(q, w, cmd, model, gains, ncmd):  # pragma: no cover - compiled
    """Onboard loop: moments from the attitude error, then the mixer; writes rotor speeds ``ncmd`` (4,)."""
    qx, qy, qz, qw = q[0], q[1], q[2], q[3]
    # R (body to world) from q
    a00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    a01 = 2.0 * (qx * qy - qw * qz)
    a02 = 2.0 * (qx * qz + qw * qy)
    a10 = 2.0 * (qx * qy + qw * qz)
    a11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    a12 = 2.0 * (qy * qz - qw * qx)
    a20 = 2.0 * (qx * qz - qw * qy)
    a21 = 2.0 * (qy * qz + qw * qx)
    a22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    d00, d01, d02 = cmd[8], cmd[9], cmd[10]
    d10, d11, d12 = cmd[11], cmd[12], cmd[13]
    d20, d21, d22 = cmd[14], cmd[15], cmd[16]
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
    ewx = w[0] - cmd[5]
    ewy = w[1] - cmd[6]
    ewz = w[2] - cmd[7]
    ixx, iyy, izz = model[M_IXX], model[M_IYY], model[M_IZZ]
    tx = ixx * (-gains[G_KR] * erx - gains[G_KW] * ewx) + (w[1] * izz * w[2] - w[2] * iyy * w[1])
    ty = iyy * (-gains[G_KR + 1] * ery - gains[G_KW + 1] * ewy) + (w[2] * ixx * w[0] - w[0] * izz * w[2])
    tz = izz * (-gains[G_KR + 2] * erz - gains[G_KW + 2] * ewz) + (w[0] * iyy * w[1] - w[1] * ixx * w[0])
    u = (cmd[0], tx, ty, tz)
    wmin2 = model[M_WMIN] * model[M_WMIN]
    wmax2 = model[M_WMAX] * model[M_WMAX]
    for i in range(4):
        s = 0.0
        for j in range(4):
            s += model[M_AINV + 4 * i + j] * u[j]
        s = min(max(s, wmin2), wmax2)
        ncmd[i] = math.sqrt(s)


def position_control(position: np.ndarray, velocity: np.ndarray, attitude: np.ndarray, reference: np.ndarray,
                     model: VehicleParams, gains: ControllerGains | None = None) -> Command:
    """One step of the position loop (eqs. 1-5).

    Args:
        position: measured position, m, (3,).
        velocity: measured velocity, m/s, (3,).
        attitude: measured attitude quaternion (x, y, z, w), (4,).
        reference: [p (3), v (3), a (3), jerk (3), yaw, yaw_rate], SI, (14,).
        model: the controller's vehicle model.
        gains: controller gains (default: the report's).
    """
    out = np.empty(17)
    _position_control(np.asarray(position, float), np.asarray(velocity, float), np.asarray(attitude, float),
                      np.asarray(reference, float), pack_model(model), pack_gains(gains or ControllerGains()), out)
    return Command(thrust=float(out[0]), attitude=out[1:5].copy(), body_rates=out[5:8].copy())


def attitude_control(attitude: np.ndarray, body_rates: np.ndarray, command: Command, model: VehicleParams,
                     gains: ControllerGains | None = None) -> np.ndarray:
    """One step of the onboard attitude loop and mixer.

    Args:
        attitude: the vehicle's attitude quaternion (x, y, z, w), (4,).
        body_rates: the vehicle's body rates, rad/s, (3,).
        command: what the position loop sent.
        model: the controller's vehicle model (inertia, allocation, rotor limits).
        gains: controller gains (default: the report's).
    Returns:
        rotor-speed commands, rad/s, (4,), saturated to the model's limits.
    """
    from scipy.spatial.transform import Rotation

    rd = Rotation.from_quat(command.attitude).as_matrix()  # scipy: (x, y, z, w), as ours
    cmd = np.concatenate([[command.thrust], command.attitude, command.body_rates, rd.ravel()])
    n = np.empty(4)
    _attitude_control(np.asarray(attitude, float), np.asarray(body_rates, float), cmd, pack_model(model),
                      pack_gains(gains or ControllerGains()), n)
    return n
