"""Closed-loop multi-rate flight simulation.

One flight: the reference is sampled once at the position-loop rate; a compiled kernel
then runs, per position tick, the offboard position loop on motion-capture data (true
state delayed by the latency plus Gaussian noise), then per attitude tick the onboard
attitude loop and mixer on the vehicle's own attitude and rates, then the RK4 physics
steps. Rates are integer multiples: physics (default 1 kHz) of attitude (500 Hz) of
position (100 Hz). Each physics step checks collision, exactly: the straight step from the
previous position against the world's un-inflated closed boxes (so a thin or zero-thickness
wall cannot be skipped) and the new position against the bounds; and divergence (NaN, runaway
speed or body rate); either ends the flight with a status. :func:`simulate_batch` runs many
flights in one parallel call.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from quadopt.control import ControllerGains, pack_gains, pack_model
from quadopt.control import _attitude_control, _position_control
from quadopt.dynamics import P_WMAX, P_WMIN, STATE_SIZE, _rk4, hover_state, pack_plant
from quadopt.errors import ParameterError
from quadopt.occupancy import segment_hits_boxes
from quadopt.trajectory import Trajectory
from quadopt.vehicle import Plant, VehicleParams, crazyflie2
from quadopt.world import World

__all__ = ["SimConfig", "FlightStatus", "Flight", "simulate", "simulate_batch"]

logger = logging.getLogger(__name__)

REF_SIZE = 14  # p(3) v(3) a(3) jerk(3) yaw yaw_rate
CMD_SIZE = 17  # u1, q_des(4), w_des(3), R_des(9)

_OK, _COLLISION, _DIVERGED_NAN, _DIVERGED_SPEED, _DIVERGED_RATE, _OUT_OF_BOUNDS = 0, 1, 2, 3, 4, 5


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Rates and divergence limits of the simulator.

    Attributes:
        physics_rate_hz: RK4 integration rate, Hz.
        attitude_rate_hz: onboard attitude-loop rate, Hz (report: about 5x the position loop).
        position_rate_hz: offboard position-loop rate, Hz; also the logging rate.
        max_speed: speed beyond which the flight counts as diverged, m/s.
        max_body_rate: body rate beyond which the flight counts as diverged, rad/s.
        settle_time_s: extra time simulated after the trajectory ends, s.
    """

    physics_rate_hz: float = 1000.0
    attitude_rate_hz: float = 500.0
    position_rate_hz: float = 100.0
    max_speed: float = 20.0
    max_body_rate: float = 100.0
    settle_time_s: float = 2.0

    def __post_init__(self) -> None:
        for f in ("physics_rate_hz", "attitude_rate_hz", "position_rate_hz", "max_speed", "max_body_rate"):
            v = getattr(self, f)
            if not (math.isfinite(v) and v > 0):
                raise ParameterError(f"sim: {f} must be positive and finite, got {v!r}")
        if not (math.isfinite(self.settle_time_s) and self.settle_time_s >= 0):
            raise ParameterError(f"sim: settle_time_s must be >= 0, got {self.settle_time_s!r}")
        for hi, lo in (("physics_rate_hz", "attitude_rate_hz"), ("attitude_rate_hz", "position_rate_hz")):
            r = getattr(self, hi) / getattr(self, lo)
            if r < 1 or abs(r - round(r)) > 1e-9:
                raise ParameterError(f"sim: {hi} must be an integer multiple of {lo}, got "
                                     f"{getattr(self, hi)} and {getattr(self, lo)}")

    @property
    def attitude_substeps(self) -> int:
        """Attitude ticks per position tick."""
        return int(round(self.attitude_rate_hz / self.position_rate_hz))

    @property
    def physics_substeps(self) -> int:
        """Physics steps per attitude tick."""
        return int(round(self.physics_rate_hz / self.attitude_rate_hz))


class FlightStatus(enum.Enum):
    """How a simulated flight ended."""

    COMPLETED = "completed"
    """Ran to the end without collision or divergence."""
    COLLISION = "collision"
    """The vehicle entered an obstacle or left the bounds."""
    DIVERGED = "diverged"
    """The state became NaN, or speed or body rate ran away."""


@dataclass(frozen=True, eq=False)
class Flight:
    """A simulated flight, logged at the position-loop rate.

    Attributes:
        t: time, s, (N,).
        position: m, (N, 3).        velocity: m/s, (N, 3).
        attitude: quaternion (x, y, z, w), (N, 4).
        body_rates: rad/s, (N, 3).   rotor_speeds: rad/s, (N, 4).
        ref_position: m, (N, 3).     ref_velocity: m/s, (N, 3).
        ref_acceleration: m/s^2, (N, 3).  ref_yaw: rad, (N,).
        thrust_cmd: collective thrust command u1, N, (N,).
        attitude_cmd: desired attitude quaternion (x, y, z, w), (N, 4).
        body_rate_cmd: desired body rates, rad/s, (N, 3).
        measured_position: motion-capture position fed to the controller, m, (N, 3).
        status: how the flight ended.
        message: a sentence on it.
        end_time_s: time the flight ended, s, on the clock of ``t``: the collision or divergence
            time, else one position-loop period after the last sample.
        sim_wall_time_s: wall time of the kernel, s.
        physics_steps: RK4 steps taken.
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    attitude: np.ndarray
    body_rates: np.ndarray
    rotor_speeds: np.ndarray
    ref_position: np.ndarray
    ref_velocity: np.ndarray
    ref_acceleration: np.ndarray
    ref_yaw: np.ndarray
    thrust_cmd: np.ndarray
    attitude_cmd: np.ndarray
    body_rate_cmd: np.ndarray
    measured_position: np.ndarray
    status: FlightStatus
    message: str
    end_time_s: float
    sim_wall_time_s: float
    physics_steps: int

    @property
    def success(self) -> bool:
        """True when the flight completed without collision or divergence."""
        return self.status is FlightStatus.COMPLETED

    def state(self, i: int = -1) -> np.ndarray:
        """The full state (17,) logged at tick ``i`` (layout of :mod:`quadopt.dynamics`)."""
        return np.concatenate([self.position[i], self.velocity[i], self.attitude[i], self.body_rates[i],
                               self.rotor_speeds[i]])

    @property
    def position_error(self) -> np.ndarray:
        """Reference minus actual position, m, (N, 3)."""
        return self.ref_position - self.position


@numba.njit(cache=True, nogil=True)
def _in_collision(px, py, pz, p, blo, bhi, wlo, whi):  # pragma: no cover - compiled
    """The step from (px, py, pz) to ``p``: outside the bounds, or touching a closed block (however thin)."""
    for a in range(3):
        if p[a] < wlo[a] or p[a] > whi[a]:
            return _OUT_OF_BOUNDS
    if segment_hits_boxes(px, py, pz, p[0], p[1], p[2], blo, bhi):
        return _COLLISION
    return _OK


@numba.njit(cache=True, nogil=True)
def _fly(ref, x0, plant, model, gains, noise, latency_steps, n_att, n_phys, dt,
         blo, bhi, wlo, whi, check_world, vmax, wmax, log_x, log_cmd, log_meas):  # pragma: no cover
    """Run one flight; returns (status code, ticks logged, physics steps, end time)."""
    n_ticks = ref.shape[0]
    x = x0.copy()
    work = np.empty((5, STATE_SIZE))
    hist = np.empty((latency_steps + 1, 10))  # ring buffer of p, v, q
    for i in range(latency_steps + 1):
        hist[i, 0:10] = x[0:10]
    head = 0
    cmd = np.empty(CMD_SIZE)
    ncmd = np.empty(4)
    pm = np.empty(3)
    vm = np.empty(3)
    qm = np.empty(4)
    steps = 0
    status = _OK
    ticks = 0
    for k in range(n_ticks):
        # motion capture: the state latency_steps physics steps ago, plus noise
        tail = (head + 1) % (latency_steps + 1) if latency_steps > 0 else head
        for a in range(3):
            pm[a] = hist[tail, a] + noise[k, a]
            vm[a] = hist[tail, 3 + a] + noise[k, 3 + a]
        for a in range(4):
            qm[a] = hist[tail, 6 + a]
        _position_control(pm, vm, qm, ref[k], model, gains, cmd)
        log_x[k, :] = x
        log_cmd[k, :] = cmd[0:8]
        log_meas[k, :] = pm
        ticks = k + 1
        for _ in range(n_att):
            _attitude_control(x[6:10], x[10:13], cmd, model, gains, ncmd)
            for i in range(4):
                ncmd[i] = min(max(ncmd[i], plant[P_WMIN]), plant[P_WMAX])
            for _ in range(n_phys):
                px, py, pz = x[0], x[1], x[2]
                _rk4(x, ncmd, plant, dt, work)
                steps += 1
                head = (head + 1) % (latency_steps + 1)
                hist[head, 0:10] = x[0:10]
                sp = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
                wr = x[10] * x[10] + x[11] * x[11] + x[12] * x[12]
                if not (sp == sp and wr == wr):
                    status = _DIVERGED_NAN
                elif sp > vmax * vmax:
                    status = _DIVERGED_SPEED
                elif wr > wmax * wmax:
                    status = _DIVERGED_RATE
                elif check_world:
                    status = _in_collision(px, py, pz, x, blo, bhi, wlo, whi)
                if status != _OK:
                    return status, ticks, steps, steps * dt
    return status, ticks, steps, steps * dt


@numba.njit(cache=True, parallel=True)
def _fly_batch(refs, n_ticks, x0s, plants, models, gains, noises, latencies, n_att, n_phys, dt,
               blo, bhi, wlo, whi, check_world, vmax, wmax, log_x, log_cmd, log_meas, out):  # pragma: no cover
    for f in numba.prange(refs.shape[0]):
        n = n_ticks[f]
        s, ticks, steps, tend = _fly(refs[f, :n], x0s[f], plants[f], models[f], gains[f], noises[f, :n],
                                     latencies[f], n_att, n_phys, dt, blo, bhi, wlo, whi, check_world, vmax,
                                     wmax, log_x[f, :n], log_cmd[f, :n], log_meas[f, :n])
        out[f, 0] = s
        out[f, 1] = ticks
        out[f, 2] = steps
        out[f, 3] = tend


def _reference_table(traj: Trajectory, t: np.ndarray) -> np.ndarray:
    s = traj.sample(t)
    return np.ascontiguousarray(np.column_stack([s.position, s.velocity, s.acceleration, s.jerk,
                                                 s.yaw, s.yaw_rate]))


@dataclass(frozen=True)
class _Prepared:
    t: np.ndarray
    ref: np.ndarray
    x0: np.ndarray
    plant: np.ndarray
    model: np.ndarray
    gains: np.ndarray
    noise: np.ndarray
    latency_steps: int


def _prepare(traj: Trajectory, plant: Plant, model: VehicleParams, gains: ControllerGains, config: SimConfig,
             duration: float | None, x0: np.ndarray | None, seed: int) -> _Prepared:
    if duration is None:
        duration = traj.t_end + config.settle_time_s
    if not (math.isfinite(duration) and duration > 0):
        raise ParameterError(f"sim: duration must be positive and finite, got {duration!r}")
    dt_pos = 1.0 / config.position_rate_hz
    n = int(math.floor(duration * config.position_rate_hz + 1e-9)) + 1
    t = traj.t_start + dt_pos * np.arange(n)
    ref = _reference_table(traj, t)
    if x0 is None:
        x0 = hover_state(ref[0, 0:3], plant.vehicle, yaw=float(ref[0, 12]))
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (STATE_SIZE,) or not np.all(np.isfinite(x0)):
        raise ParameterError(f"sim: x0 must be {STATE_SIZE} finite numbers, got shape {x0.shape}")
    rng = np.random.default_rng(seed)
    noise = np.zeros((n, 6))
    mc = plant.mocap
    if mc.noise_m > 0:
        noise[:, 0:3] = rng.normal(0.0, mc.noise_m, (n, 3))
    if mc.velocity_noise_m_s > 0:
        noise[:, 3:6] = rng.normal(0.0, mc.velocity_noise_m_s, (n, 3))
    latency_steps = int(round(mc.latency_s * config.physics_rate_hz))
    return _Prepared(t=t, ref=ref, x0=x0, plant=pack_plant(plant.vehicle), model=pack_model(model),
                     gains=pack_gains(gains), noise=noise, latency_steps=latency_steps)


def _world_arrays(world: World | None):
    if world is None:
        inf = np.full(3, np.inf)
        return np.zeros((0, 3)), np.zeros((0, 3)), -inf, inf, False
    return (np.ascontiguousarray(world.blocks_lower, dtype=float),
            np.ascontiguousarray(world.blocks_upper, dtype=float),
            world.bounds_lower.astype(float), world.bounds_upper.astype(float), True)


_MESSAGES = {
    _OK: "flight completed",
    _COLLISION: "vehicle entered an obstacle",
    _OUT_OF_BOUNDS: "vehicle left the world bounds",
    _DIVERGED_NAN: "state became NaN",
    _DIVERGED_SPEED: "speed ran away",
    _DIVERGED_RATE: "body rate ran away",
}


def _flight(p: _Prepared, ticks: int, code: int, steps: int, t_end: float, wall: float,
            log_x: np.ndarray, log_cmd: np.ndarray, log_meas: np.ndarray, config: SimConfig) -> Flight:
    status = (FlightStatus.COMPLETED if code == _OK else
              FlightStatus.COLLISION if code in (_COLLISION, _OUT_OF_BOUNDS) else FlightStatus.DIVERGED)
    msg = _MESSAGES[code]
    if code != _OK:
        pos = log_x[ticks - 1, 0:3]
        msg = f"{msg} at t = {p.t[0] + t_end:.3f} s near {np.round(pos, 3).tolist()}"
        if code in (_DIVERGED_SPEED, _DIVERGED_RATE):
            msg += f" (limits {config.max_speed} m/s, {config.max_body_rate} rad/s)"
    n = ticks
    return Flight(
        t=p.t[:n], position=log_x[:n, 0:3], velocity=log_x[:n, 3:6], attitude=log_x[:n, 6:10],
        body_rates=log_x[:n, 10:13], rotor_speeds=log_x[:n, 13:17], ref_position=p.ref[:n, 0:3],
        ref_velocity=p.ref[:n, 3:6], ref_acceleration=p.ref[:n, 6:9], ref_yaw=p.ref[:n, 12],
        thrust_cmd=log_cmd[:n, 0], attitude_cmd=log_cmd[:n, 1:5], body_rate_cmd=log_cmd[:n, 5:8],
        measured_position=log_meas[:n], status=status, message=msg, end_time_s=float(p.t[0] + t_end),
        sim_wall_time_s=wall, physics_steps=int(steps))


def simulate(traj: Trajectory, plant: Plant | None = None, model: VehicleParams | None = None,
             gains: ControllerGains | None = None, config: SimConfig | None = None, world: World | None = None,
             duration: float | None = None, x0: np.ndarray | None = None, seed: int = 0) -> Flight:
    """Fly ``traj`` in closed loop.

    Args:
        traj: the reference.
        plant: what is simulated (default: the nominal Crazyflie 2.0, perfect motion capture).
        model: what the controller believes (default: the nominal Crazyflie 2.0).
        gains: controller gains (default: the report's).
        config: rates and limits.
        world: if given, collisions with its un-inflated boxes and bounds end the flight.
        duration: simulated time, s (default: the trajectory's end plus ``config.settle_time_s``).
        x0: initial state (17,) (default: hovering at the reference's start).
        seed: seed of the motion-capture noise.
    Returns:
        The :class:`Flight`; collision and divergence are statuses, not exceptions.
    """
    return simulate_batch([traj], plants=[plant] if plant is not None else None, model=model, gains=gains,
                          config=config, world=world, duration=duration,
                          x0s=None if x0 is None else [x0], seeds=[seed], parallel=False)[0]


def simulate_batch(trajs: Sequence[Trajectory], plants: Sequence[Plant] | None = None,
                   model: VehicleParams | None = None, gains: ControllerGains | None = None,
                   config: SimConfig | None = None, world: World | None = None, duration: float | None = None,
                   x0s: Sequence[np.ndarray] | None = None, seeds: Sequence[int] | None = None,
                   parallel: bool = True) -> list[Flight]:
    """Fly many references in one compiled call (in parallel over flights when ``parallel``).

    Arguments as :func:`simulate`, one per flight in ``trajs`` (references), ``plants`` (default:
    the model, perfect motion capture), ``x0s`` (initial states, default hovering) and ``seeds``
    (default 0, 1, ...); ``model``, ``gains``, ``config``, ``world`` and ``duration`` are shared.
    ``parallel``: run the flights on numba's threads.

    Raises:
        ParameterError: lists of different lengths, a negative seed, or a bad duration or x0.
    """
    config = config or SimConfig()
    model = model or crazyflie2()
    gains = gains or ControllerGains()
    nf = len(trajs)
    if nf == 0:
        return []
    plants = list(plants) if plants is not None else [Plant(vehicle=model)] * nf
    seeds = list(seeds) if seeds is not None else list(range(nf))
    if len(plants) != nf or len(seeds) != nf or (x0s is not None and len(x0s) != nf):
        raise ParameterError("sim: plants, seeds and x0s must have one entry per trajectory")
    bad = [s for s in seeds if isinstance(s, bool) or not isinstance(s, (int, np.integer)) or s < 0]
    if bad:
        raise ParameterError(f"sim: seeds must be integers >= 0, got {bad[0]!r}")
    preps = [_prepare(tr, pl, model, gains, config, duration, None if x0s is None else x0s[i], seeds[i])
             for i, (tr, pl) in enumerate(zip(trajs, plants))]
    n_max = max(p.t.size for p in preps)
    refs = np.zeros((nf, n_max, REF_SIZE))
    noises = np.zeros((nf, n_max, 6))
    for i, p in enumerate(preps):
        refs[i, :p.t.size] = p.ref
        noises[i, :p.t.size] = p.noise
    n_ticks = np.array([p.t.size for p in preps], dtype=np.int64)
    x0a = np.array([p.x0 for p in preps])
    plant_a = np.array([p.plant for p in preps])
    model_a = np.array([p.model for p in preps])
    gains_a = np.array([p.gains for p in preps])
    lat = np.array([p.latency_steps for p in preps], dtype=np.int64)
    blo, bhi, wlo, whi, check = _world_arrays(world)
    log_x = np.zeros((nf, n_max, STATE_SIZE))
    log_cmd = np.zeros((nf, n_max, 8))
    log_meas = np.zeros((nf, n_max, 3))
    out = np.zeros((nf, 4))
    dt = 1.0 / config.physics_rate_hz
    args = (config.attitude_substeps, config.physics_substeps, dt, blo, bhi, wlo, whi, check,
            config.max_speed, config.max_body_rate)
    t0 = time.perf_counter()
    if parallel and nf > 1:
        _fly_batch(refs, n_ticks, x0a, plant_a, model_a, gains_a, noises, lat, *args, log_x, log_cmd, log_meas, out)
    else:
        for i in range(nf):
            n = n_ticks[i]
            out[i] = _fly(refs[i, :n], x0a[i], plant_a[i], model_a[i], gains_a[i], noises[i, :n], lat[i], *args,
                          log_x[i, :n], log_cmd[i, :n], log_meas[i, :n])
    wall = (time.perf_counter() - t0) / nf
    return [_flight(p, int(out[i, 1]), int(out[i, 0]), int(out[i, 2]), float(out[i, 3]), wall,
                    log_x[i], log_cmd[i], log_meas[i], config) for i, p in enumerate(preps)]

