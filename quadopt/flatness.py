"""Differential flatness of the quadrotor: from flat outputs to thrust, attitude and body rates.

A quadrotor is differentially flat in position and yaw (Mellinger and Kumar 2011): the
acceleration fixes the thrust vector ``f = m (a + g e3)``, hence the collective thrust
``|f|`` and the body z axis ``b3 = f / |f|``; the yaw fixes the rest of the attitude
(``b2 = b3 x x_c / |b3 x x_c|`` with ``x_c = (cos psi, sin psi, 0)``, ``b1 = b2 x b3``, the
report's equations 4-5); jerk gives the body rates and snap the angular acceleration and
torque. Everything here is exact (no finite differences) and vectorised over samples on the
leading axis. SI units, world frame z up, body-to-world rotation ``R = [b1 b2 b3]``,
quaternions in (x, y, z, w) order.

:func:`check_feasibility` samples a trajectory and compares it with the Crazyflie's limits
(:class:`FeasibilityLimits`, defaults and their sources there).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from quadopt.errors import ParameterError, TrajectoryError
from quadopt.formatting import beside
from quadopt.resources import check_memory
from quadopt.trajectory import Trajectory
from quadopt.vehicle import VehicleParams, crazyflie2

__all__ = ["SAMPLES_PER_PIECE", "FlatState", "flat_state", "trajectory_flat_state", "FeasibilityLimits",
           "FeasibilityReport", "check_feasibility", "feasibility_time_scale"]

#: Samples per piece the generators check and enforce the flyable limits at, and the hardware
#: export checks them at (peaks of degree <= 7 pieces within about 1 %): what one says is
#: feasible, the other accepts.
SAMPLES_PER_PIECE = 32

# Below this thrust-vector norm (N per kg, i.e. m/s^2) the attitude is undefined (free fall).
_TINY = 1e-9
# Memory of one sample of the check: the derivatives evaluated and the kinematic terms, bytes.
_BYTES_PER_SAMPLE = 800


@dataclass(frozen=True, slots=True)
class FlatState:
    """Inputs and attitude that realise a flat-output reference, per sample.

    Attributes:
        thrust: collective thrust, N, shape (N,).
        rotation: body-to-world rotation matrices [b1 b2 b3], shape (N, 3, 3).
        quaternion: the same attitude, (x, y, z, w), shape (N, 4).
        tilt: angle between body z and world z, rad, shape (N,).
        body_rates: angular velocity in the body frame (p, q, r), rad/s, shape (N, 3).
        angular_acceleration: its time derivative (body frame), rad/s^2, shape (N, 3).
        torque: body torque ``J alpha + omega x J omega``, N m, shape (N, 3).
    """

    thrust: np.ndarray
    rotation: np.ndarray
    quaternion: np.ndarray
    tilt: np.ndarray
    body_rates: np.ndarray
    angular_acceleration: np.ndarray
    torque: np.ndarray


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _as_samples(acceleration: np.ndarray, jerk: np.ndarray, snap: np.ndarray | None, yaw: np.ndarray,
                yaw_rate: np.ndarray, yaw_acceleration: np.ndarray | None) -> tuple[np.ndarray, ...]:
    """Validated float arrays of the flat outputs (N, 3) x 3 and (N,) x 3."""
    acc = np.atleast_2d(np.asarray(acceleration, dtype=float))
    n = acc.shape[0]
    if acc.shape != (n, 3):
        raise TrajectoryError(f"flatness: acceleration must have shape (N, 3), got {acc.shape}")
    jrk = np.atleast_2d(np.asarray(jerk, dtype=float))
    snp = np.zeros((n, 3)) if snap is None else np.atleast_2d(np.asarray(snap, dtype=float))
    psi = np.atleast_1d(np.asarray(yaw, dtype=float))
    dpsi = np.atleast_1d(np.asarray(yaw_rate, dtype=float))
    ddpsi = np.zeros(n) if yaw_acceleration is None else np.atleast_1d(np.asarray(yaw_acceleration, float))
    for name, arr, shape in (("jerk", jrk, (n, 3)), ("snap", snp, (n, 3)), ("yaw", psi, (n,)),
                             ("yaw_rate", dpsi, (n,)), ("yaw_acceleration", ddpsi, (n,))):
        if arr.shape != shape:
            raise TrajectoryError(f"flatness: {name} must have shape {shape} to match acceleration, "
                                  f"got {arr.shape}")
    return acc, jrk, snp, psi, dpsi, ddpsi


@dataclass(frozen=True, slots=True)
class _Frame:
    """Jerk-level intermediate terms, per sample (internal)."""

    nrm: np.ndarray  # |thrust vector| per unit mass, m/s^2, (N,)
    nrm_safe: np.ndarray
    b1: np.ndarray  # body axes in the world frame, (N, 3)
    b2: np.ndarray
    b3: np.ndarray
    nd: np.ndarray  # d|f|/dt per unit mass, (N,)
    h: np.ndarray  # d b3 / dt, (N, 3)
    xc: np.ndarray  # heading vector and its perpendicular, (N, 3)
    perp: np.ndarray
    xcd: np.ndarray
    mu: np.ndarray  # |b3 x xc|, (N,)
    ud: np.ndarray  # d (b3 x xc) / dt, (N, 3)
    omega: np.ndarray  # body rates, rad/s, (N, 3)


def _kinematics(acc: np.ndarray, jrk: np.ndarray, psi: np.ndarray, dpsi: np.ndarray,
                gravity: float) -> _Frame:
    """Thrust per unit mass, body axes, their rates and the body rates (the jerk-level terms)."""
    f = acc.copy()
    f[:, 2] += gravity
    nrm = np.linalg.norm(f, axis=1)
    nrm_safe = np.maximum(nrm, _TINY)
    b3 = f / nrm_safe[:, None]
    b3[nrm < _TINY] = (0.0, 0.0, 1.0)
    nd = _dot(b3, jrk)
    h = (jrk - b3 * nd[:, None]) / nrm_safe[:, None]  # d b3 / dt
    c, s = np.cos(psi), np.sin(psi)
    zero = np.zeros_like(psi)
    xc = np.stack([c, s, zero], axis=1)
    perp = np.stack([-s, c, zero], axis=1)
    xcd = perp * dpsi[:, None]
    u = np.cross(b3, xc)
    mu = np.maximum(np.linalg.norm(u, axis=1), _TINY)
    b2 = u / mu[:, None]
    b1 = np.cross(b2, b3)
    ud = np.cross(h, xc) + np.cross(b3, xcd)
    omega = np.stack([-_dot(b2, h), _dot(b1, h), -_dot(b1, ud) / mu], axis=1)
    return _Frame(nrm=nrm, nrm_safe=nrm_safe, b1=b1, b2=b2, b3=b3, nd=nd, h=h, xc=xc, perp=perp, xcd=xcd,
                  mu=mu, ud=ud, omega=omega)


def flat_state(acceleration: np.ndarray, jerk: np.ndarray, snap: np.ndarray | None, yaw: np.ndarray,
               yaw_rate: np.ndarray, yaw_acceleration: np.ndarray | None = None,
               vehicle: VehicleParams | None = None) -> FlatState:
    """Thrust, attitude, body rates, angular acceleration and torque from flat outputs.

    Args:
        acceleration: m/s^2, shape (N, 3).
        jerk: m/s^3, shape (N, 3).
        snap: m/s^4, shape (N, 3) (None: zero).
        yaw: rad, shape (N,).
        yaw_rate: rad/s, shape (N,).
        yaw_acceleration: rad/s^2, shape (N,) (None: zero).
        vehicle: mass, inertia and gravity (default :func:`~quadopt.vehicle.crazyflie2`).
    """
    v = vehicle or crazyflie2()
    acc, jrk, snp, psi, dpsi, ddpsi = _as_samples(acceleration, jerk, snap, yaw, yaw_rate, yaw_acceleration)
    k = _kinematics(acc, jrk, psi, dpsi, v.gravity)
    b1, b2, b3, h, mu, ud = k.b1, k.b2, k.b3, k.h, k.mu, k.ud
    # second derivatives (the snap-level terms)
    ndd = _dot(h, jrk) + _dot(b3, snp)
    hd = (snp - 2.0 * h * k.nd[:, None] - b3 * ndd[:, None]) / k.nrm_safe[:, None]  # d^2 b3 / dt^2
    xcdd = k.perp * ddpsi[:, None] - k.xc * (dpsi**2)[:, None]
    udd = np.cross(hd, k.xc) + 2.0 * np.cross(h, k.xcd) + np.cross(b3, xcdd)
    mud = _dot(b2, ud)
    b2d = (ud - b2 * mud[:, None]) / mu[:, None]
    b1d = np.cross(b2d, b3) + np.cross(b2, h)
    pd = -(_dot(b2d, h) + _dot(b2, hd))
    qd = _dot(b1d, h) + _dot(b1, hd)
    rd = -(_dot(b1d, ud) + _dot(b1, udd)) / mu + _dot(b1, ud) * mud / mu**2

    rot = np.stack([b1, b2, b3], axis=2)
    omega = k.omega
    alpha = np.stack([pd, qd, rd], axis=1)
    inertia = np.asarray(v.inertia, dtype=float)
    torque = alpha * inertia + np.cross(omega, omega * inertia)
    quat = Rotation.from_matrix(rot).as_quat()  # scipy: scalar-last (x, y, z, w), our order
    tilt = np.arccos(np.clip(b3[:, 2], -1.0, 1.0))
    return FlatState(thrust=v.mass * k.nrm, rotation=rot, quaternion=quat, tilt=tilt, body_rates=omega,
                     angular_acceleration=alpha, torque=torque)


def trajectory_flat_state(traj: Trajectory, t: np.ndarray, vehicle: VehicleParams | None = None) -> FlatState:
    """:func:`flat_state` of ``traj`` at times ``t`` (s), shape (N,), for ``vehicle`` (default Crazyflie 2.0)."""
    t = np.atleast_1d(np.asarray(t, dtype=float))
    d = [traj(t, nu) for nu in range(5)]
    return flat_state(d[2][:, :3], d[3][:, :3], d[4][:, :3], d[0][:, 3], d[1][:, 3], d[2][:, 3], vehicle)


@dataclass(frozen=True, slots=True)
class FeasibilityLimits:
    """Limits a reference must respect to be flyable by a Crazyflie 2.0.

    Attributes:
        thrust_fraction: largest collective thrust as a fraction of the maximum
            ``4 k_f w_max^2`` (0.575 N for the Crazyflie 2.0, 1.95 times its weight). 0.8
            keeps 20 % of the thrust for attitude control (differential thrust) — our choice.
        max_tilt_rad: largest angle between body z and world z, rad. 45 degrees (our
            choice): under the 50 degrees at which level flight needs 0.8 of the maximum
            thrust, and wider than the Crazyflie firmware's PID position controller
            (``rpLimit`` = 20 degrees in position_controller_pid.c), which the report's
            off-board geometric controller does not use.
        max_body_rate_rad_s: largest roll-pitch rate ``sqrt(p^2 + q^2)``, rad/s. Half the
            gyroscope's 2000 deg/s full scale (the firmware configures the MPU-9250 at
            ``MPU6500_GYRO_FS_2000``): 1000 deg/s = 17.45 rad/s.
        max_yaw_rate_rad_s: largest |r|, rad/s; same source and value.
        max_speed_m_s: largest speed, m/s. Bitcraze publishes no top speed; 10 m/s is our
            assumption: half the simulator's 20 m/s divergence threshold, and the speed at which
            the rotor drag (7.3e-3 N/(m/s) near hover, RotorPy 3.0.0's k_d) reaches a quarter of
            the 0.294 N weight, beyond which the unmodelled aerodynamics would dominate.
    """

    thrust_fraction: float = 0.8
    max_tilt_rad: float = math.radians(45.0)
    max_body_rate_rad_s: float = math.radians(1000.0)
    max_yaw_rate_rad_s: float = math.radians(1000.0)
    max_speed_m_s: float = 10.0

    def __post_init__(self) -> None:
        if not (0 < self.thrust_fraction <= 1):
            raise ParameterError(f"feasibility: thrust_fraction must lie in (0, 1], got {self.thrust_fraction!r}")
        if not (0 < self.max_tilt_rad <= math.pi):
            raise ParameterError(f"feasibility: max_tilt_rad must lie in (0, pi], got {self.max_tilt_rad!r}")
        for name in ("max_body_rate_rad_s", "max_yaw_rate_rad_s", "max_speed_m_s"):
            x = getattr(self, name)
            if not (x > 0):
                raise ParameterError(f"feasibility: {name} must be positive, got {x!r}")


@dataclass(frozen=True, slots=True)
class FeasibilityReport:
    """Peaks of a sampled reference against :class:`FeasibilityLimits`.

    Attributes:
        feasible: no violation.
        violations: one sentence per limit exceeded.
        max_thrust_n: largest collective thrust, N.
        thrust_limit_n: ``thrust_fraction * max_thrust``, N.
        min_thrust_n: smallest collective thrust, N.
        max_tilt_rad: largest tilt, rad.
        max_body_rate_rad_s: largest roll-pitch rate, rad/s.
        max_yaw_rate_rad_s: largest |body yaw rate|, rad/s.
        max_acceleration_m_s2: largest |acceleration|, m/s^2.
        max_speed_m_s: largest speed, m/s.
        max_acceleration_jump_m_s2: largest jump of acceleration at a breakpoint, m/s^2
            (bang-bang switches; the body rate there is an impulse the samples cannot show).
        n_samples: number of samples.
        dt_s: largest sample spacing, s.
    """

    feasible: bool
    violations: tuple[str, ...]
    max_thrust_n: float
    thrust_limit_n: float
    min_thrust_n: float
    max_tilt_rad: float
    max_body_rate_rad_s: float
    max_yaw_rate_rad_s: float
    max_acceleration_m_s2: float
    max_speed_m_s: float
    max_acceleration_jump_m_s2: float
    n_samples: int
    dt_s: float


def _sample_times(traj: Trajectory, dt: float, samples_per_piece: int | None = None) -> np.ndarray:
    """Per piece: both ends (the right one just inside) and at most ``dt`` apart, or
    ``samples_per_piece`` intervals a piece when given, s."""
    t0, dur = traj.breaks[:-1], traj.durations
    if samples_per_piece is not None:
        counts = np.full(dur.size, max(int(samples_per_piece), 2), dtype=np.int64)
    else:
        with np.errstate(over="ignore", invalid="ignore"):
            n = np.ceil(dur / dt)
        check_memory(f"the feasibility check of {float(n.sum()):.3g} samples", float(n.sum()) * _BYTES_PER_SAMPLE,
                     "check fewer or shorter pieces, or sample per piece (samples_per_piece)")
        counts = np.maximum(n.astype(np.int64), 2)
    piece = np.repeat(np.arange(dur.size), counts + 1)
    start = np.repeat(np.cumsum(counts + 1) - (counts + 1), counts + 1)
    s = (np.arange(piece.size) - start) / np.repeat(counts, counts + 1)
    s = np.minimum(s, 1.0 - 1e-12)  # the last sample of a piece stays in it (left limit)
    return t0[piece] + s * dur[piece]


def _acceleration_jump(traj: Trajectory) -> float:
    if traj.n_segments < 2 or traj.degree < 2:
        return 0.0
    c = traj.local_coefficients()[:, :, :3]
    dur = traj.durations
    p = np.arange(c.shape[1])
    w_end = np.where(p >= 2, p * (p - 1) * dur[:, None] ** np.maximum(p - 2, 0), 0.0)  # (n, k+1)
    acc_end = np.einsum("np,npa->na", w_end, c)[:-1]
    acc_start = 2.0 * c[1:, 2, :]
    return float(np.max(np.linalg.norm(acc_end - acc_start, axis=1)))


def _report(vel: np.ndarray, acc: np.ndarray, jrk: np.ndarray, psi: np.ndarray, dpsi: np.ndarray,
            v: VehicleParams, lim: FeasibilityLimits, jump: float, dt: float) -> FeasibilityReport:
    k = _kinematics(acc, jrk, psi, dpsi, v.gravity)
    thrust = v.mass * k.nrm
    tilt = np.arccos(np.clip(k.b3[:, 2], -1.0, 1.0))
    omega = k.omega
    thrust_limit = lim.thrust_fraction * v.max_thrust
    peaks = dict(max_thrust_n=float(thrust.max()), min_thrust_n=float(thrust.min()),
                 max_tilt_rad=float(tilt.max()),
                 max_body_rate_rad_s=float(np.hypot(omega[:, 0], omega[:, 1]).max()),
                 max_yaw_rate_rad_s=float(np.abs(omega[:, 2]).max()),
                 max_acceleration_m_s2=float(np.linalg.norm(acc, axis=1).max()),
                 max_speed_m_s=float(np.linalg.norm(vel, axis=1).max()))
    out = []
    if peaks["max_thrust_n"] > thrust_limit:
        out.append(f"thrust {beside(peaks['max_thrust_n'], thrust_limit, 4)} N exceeds {lim.thrust_fraction:g} of "
                   f"the maximum {v.max_thrust:.4f} N ({thrust_limit:.4f} N)")
    if peaks["max_tilt_rad"] > lim.max_tilt_rad:
        out.append(f"tilt {beside(math.degrees(peaks['max_tilt_rad']), math.degrees(lim.max_tilt_rad), 1)} deg "
                   f"exceeds {math.degrees(lim.max_tilt_rad):.1f} deg")
    if peaks["max_body_rate_rad_s"] > lim.max_body_rate_rad_s:
        out.append(f"roll-pitch rate {beside(peaks['max_body_rate_rad_s'], lim.max_body_rate_rad_s, 2)} rad/s "
                   f"exceeds {lim.max_body_rate_rad_s:.2f} rad/s")
    if peaks["max_yaw_rate_rad_s"] > lim.max_yaw_rate_rad_s:
        out.append(f"yaw rate {beside(peaks['max_yaw_rate_rad_s'], lim.max_yaw_rate_rad_s, 2)} rad/s exceeds "
                   f"{lim.max_yaw_rate_rad_s:.2f} rad/s")
    if peaks["max_speed_m_s"] > lim.max_speed_m_s:
        out.append(f"speed {beside(peaks['max_speed_m_s'], lim.max_speed_m_s, 2)} m/s exceeds "
                   f"{lim.max_speed_m_s:g} m/s")
    return FeasibilityReport(feasible=not out, violations=tuple(out), thrust_limit_n=thrust_limit,
                             max_acceleration_jump_m_s2=jump, n_samples=int(acc.shape[0]), dt_s=dt, **peaks)


def _check_dt(dt: float) -> float:
    dt = float(dt)
    if not (np.isfinite(dt) and dt > 0):
        raise ParameterError(f"feasibility: dt must be a positive number of seconds, got {dt!r}")
    return dt


def _samples(traj: Trajectory, dt: float,
             samples_per_piece: int | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, float]:
    """Velocity, acceleration, jerk (N, 3), yaw and yaw rate (N,) at the check's sample times, and
    the largest spacing (s)."""
    t = _sample_times(traj, _check_dt(dt), samples_per_piece)
    d0, d1, d2, d3 = (traj(t, nu) for nu in range(4))
    return (d1[:, :3], d2[:, :3], d3[:, :3], d0[:, 3], d1[:, 3],
            float(np.max(np.diff(t))) if t.size > 1 else 0.0)


def check_feasibility(traj: Trajectory, vehicle: VehicleParams | None = None,
                      limits: FeasibilityLimits | None = None, dt: float = 0.01,
                      samples_per_piece: int | None = None) -> FeasibilityReport:
    """Compare thrust, tilt, body rates and speed of ``traj`` with ``limits`` for ``vehicle``.

    Args:
        traj: the reference.
        vehicle: mass, gravity and maximum thrust (default Crazyflie 2.0).
        limits: default :class:`FeasibilityLimits`.
        dt: largest sample spacing, s (samples also at both sides of every breakpoint).
        samples_per_piece: instead of ``dt``, this many intervals in every piece (cheaper on
            long trajectories; the generators use 32).
    """
    v = vehicle or crazyflie2()
    lim = limits or FeasibilityLimits()
    vel, acc, jrk, psi, dpsi, spacing = _samples(traj, dt, samples_per_piece)
    return _report(vel, acc, jrk, psi, dpsi, v, lim, _acceleration_jump(traj), spacing)


def feasibility_time_scale(traj: Trajectory, vehicle: VehicleParams | None = None,
                           limits: FeasibilityLimits | None = None, dt: float = 0.01,
                           samples_per_piece: int | None = None, max_factor: float = 100.0,
                           rel_tol: float = 0.005) -> float | None:
    """Smallest stretch factor ``k >= 1`` making ``traj.time_scaled(k)`` feasible, or None.

    Samples once and rescales the derivatives analytically (the nu-th derivative scales as
    ``k^-nu``), then brackets and bisects to ``rel_tol``. Stretching drives the thrust to
    the weight and tilt and rates to zero, so None (``max_factor`` is not enough) means
    limits about as tight as hover itself. ``vehicle``, ``limits``, ``dt`` and
    ``samples_per_piece`` as in :func:`check_feasibility`.
    """
    v = vehicle or crazyflie2()
    lim = limits or FeasibilityLimits()
    vel, acc, jrk, psi, dpsi, spacing = _samples(traj, dt, samples_per_piece)

    def ok(k: float) -> bool:
        return _report(vel / k, acc / k**2, jrk / k**3, psi, dpsi / k, v, lim, 0.0, spacing).feasible

    if ok(1.0):
        return 1.0
    lo, hi = 1.0, 1.25
    while not ok(hi):
        lo, hi = hi, hi * 1.6
        if hi > max_factor:
            return None if not ok(max_factor) else _bisect(ok, lo, max_factor, rel_tol)
    return _bisect(ok, lo, hi, rel_tol)


def _bisect(ok, lo: float, hi: float, rel_tol: float) -> float:
    while hi / lo - 1.0 > rel_tol:
        mid = math.sqrt(lo * hi)
        if ok(mid):
            hi = mid
        else:
            lo = mid
    return hi
