"""Closed-loop multi-rate flight simulation, built from the components it is given.

One flight: the reference is sampled once at the offboard (position-loop) rate; then, per
offboard tick, the controller (a plugin, :class:`quadopt.control.Controller`; the report's
``se3`` by default) reads motion capture (the true state delayed by the latency, plus Gaussian
noise on position and velocity) and commands the onboard loop; per attitude tick the onboard
attitude loop and mixer run on the vehicle's own attitude and rates; then the RK4 physics
steps. Rates are integer multiples: physics (default 1 kHz) of attitude (500 Hz) of offboard
(100 Hz).

The controller runs on one of two paths. A compiled controller's step function (signature
:data:`quadopt.control.CONTROLLER_SIGNATURE`) is handed to the compiled flight kernel, which
calls it through a typed function pointer: the kernel is compiled (and cached on disk) once,
whatever the controller. A Python controller is called from a Python loop over the offboard
ticks, between calls of the same compiled measurement and physics code, so both paths fly the
same vehicle. Each physics step checks collision exactly (the straight step from the previous
position against the world's un-inflated closed boxes, so a zero-thickness wall cannot be
skipped; the new position against the bounds) and divergence (NaN, runaway speed or body
rate); either ends the flight with a status, as does a controller that fails.
:func:`simulate_batch` runs many flights of one compiled controller in one parallel call.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from numba import types

from quadopt.control import (
    CMD_SIZE,
    CONTROLLER_SIGNATURE,
    MEAS_SIZE,
    REF_SIZE,
    AttitudeLoop,
    CompiledController,
    Controller,
    ControlSetup,
    _attitude_control,
    _command_matrix,
    attitude_loop,
    pack_attitude_loop,
    pack_model,
)
from quadopt.dynamics import P_WMAX, P_WMIN, STATE_SIZE, FlightState, _rk4, hover_state, pack_plant
from quadopt.errors import ControllerError, ParameterError, expect_number, expect_type
from quadopt.flatness import FeasibilityLimits
from quadopt.occupancy import box_index, box_near_indexed, segment_hits_indexed
from quadopt.resources import check_memory
from quadopt.trajectory import Trajectory
from quadopt.vehicle import Plant, VehicleParams, crazyflie2
from quadopt.world import World

__all__ = ["SimConfig", "FlightStatus", "Flight", "simulate", "simulate_batch", "default_controller"]

logger = logging.getLogger(__name__)

_OK, _COLLISION, _DIVERGED_NAN, _DIVERGED_SPEED, _DIVERGED_RATE, _OUT_OF_BOUNDS, _CONTROLLER = 0, 1, 2, 3, 4, 5, 6
_HIST = 13  # ring-buffer row: position, velocity, attitude, body rates
#: Memory per logged tick of a flight, bytes: the state, command, measurement and controller logs,
#: the reference with the derivatives it is sampled from, the noise, and the batch's copies of them.
BYTES_PER_TICK = 1400


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Rates and divergence limits of the simulator.

    Attributes:
        physics_rate_hz: RK4 integration rate, Hz.
        attitude_rate_hz: onboard attitude-loop rate, Hz (report: about 5x the position loop).
        position_rate_hz: offboard controller rate, Hz; also the logging rate.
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
        for f in ("physics_rate_hz", "attitude_rate_hz", "position_rate_hz", "max_speed", "max_body_rate",
                  "settle_time_s"):
            expect_number(getattr(self, f), f"sim: {f}")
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
    CONTROLLER_FAILED = "controller_failed"
    """The controller could not produce a command (its solver failed, or the command was not finite)."""


@dataclass(frozen=True, eq=False)
class Flight:
    """A simulated flight, logged at the offboard rate.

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
            time, else one offboard period after the last sample.
        sim_wall_time_s: wall time of the kernel, s.
        physics_steps: RK4 steps taken.
        controller: the controller's registered name.
        commands_body_rates: the controller commands body rates (not only the yaw rate).
        controller_log: values the controller logs at each tick, (N, L).
        controller_log_names: their names, with units, (L,).
        controller_step_time_s: wall time of each controller call, s, (N,) (Python path; None
            on the compiled path, where the call is inside the kernel).
        impact_position: on a collision, where the first physics step touching an obstacle or
            leaving the bounds meets its surface, m, (3,) (between the samples of ``position``,
            which stop at the last offboard tick before it); None otherwise.

    Flights of one batch that fly the same trajectory share their ``ref_*`` arrays.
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
    controller: str = "se3"
    commands_body_rates: bool = False
    controller_log: np.ndarray | None = None
    controller_log_names: tuple[str, ...] = ()
    controller_step_time_s: np.ndarray | None = None
    impact_position: np.ndarray | None = None

    @property
    def success(self) -> bool:
        """True when the flight completed without collision or divergence."""
        return self.status is FlightStatus.COMPLETED

    def state(self, i: int = -1) -> FlightState:
        """The vehicle's state logged at tick ``i``."""
        return FlightState(position=self.position[i].copy(), velocity=self.velocity[i].copy(),
                           attitude=self.attitude[i].copy(), body_rates=self.body_rates[i].copy(),
                           rotor_speeds=self.rotor_speeds[i].copy())

    def controller_series(self, name: str) -> np.ndarray:
        """The logged controller value ``name`` (one of :attr:`controller_log_names`), (N,)."""
        if self.controller_log is None or name not in self.controller_log_names:
            raise ParameterError(f"flight: the controller {self.controller!r} logs no {name!r}; it logs "
                                 f"{list(self.controller_log_names) or 'nothing'}")
        return self.controller_log[:, self.controller_log_names.index(name)]

    def since(self, t0: float) -> Flight:
        """This flight from its first sample at or after ``t0`` (s) on (e.g. the mission after a
        pre-roll hover); status, message and end time stay the flight's."""
        i = int(np.searchsorted(self.t, t0 - 1e-9))
        arrays = {f.name: getattr(self, f.name)[i:] for f in dataclasses.fields(self) if f.name != "impact_position"
                  and isinstance(getattr(self, f.name), np.ndarray) and getattr(self, f.name).shape[:1] == self.t.shape}
        return dataclasses.replace(self, **arrays)

    @property
    def position_error(self) -> np.ndarray:
        """Reference minus actual position, m, (N, 3)."""
        return self.ref_position - self.position


# ---------------------------------------------------------------- compiled pieces

#: The broad phase of the collision check pads the box a period's path spans by this, m (far
#: above the rounding of the slab test, far below any obstacle).
_BROAD_PAD_M = 1e-9


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _in_collision(px, py, pz, p, blo, bhi, bcells, bgeom, wlo, whi):  # pragma: no cover - compiled
    """The step from (px, py, pz) to ``p``: outside the bounds, or touching a closed block (however
    thin); the blocks near the step come from the index ``bcells``, ``bgeom``."""
    for a in range(3):
        if p[a] < wlo[a] or p[a] > whi[a]:
            return _OUT_OF_BOUNDS
    if segment_hits_indexed(px, py, pz, p[0], p[1], p[2], blo, bhi, bcells, bgeom):
        return _COLLISION
    return _OK


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _first_collision(path, n, blo, bhi, bcells, bgeom, wlo, whi, span):  # pragma: no cover - compiled
    """The first of the steps ``path[i - 1] -> path[i]``, i = 1 .. n, that :func:`_in_collision`
    finds: (i, status), or (0, ``_OK``). A broad phase first: when every point is inside the bounds
    and no block meets the box the points span (padded), no step can collide. ``span`` is (2, 3) scratch."""
    for a in range(3):
        span[0, a] = path[0, a]
        span[1, a] = path[0, a]
    inside = True
    for i in range(1, n + 1):
        for a in range(3):
            v = path[i, a]
            span[0, a] = min(span[0, a], v)
            span[1, a] = max(span[1, a], v)
            if v < wlo[a] or v > whi[a]:
                inside = False
    if inside:
        for a in range(3):
            span[0, a] -= _BROAD_PAD_M
            span[1, a] += _BROAD_PAD_M
        if not box_near_indexed(span[0], span[1], blo, bhi, bcells, bgeom):
            return 0, _OK
    for i in range(1, n + 1):
        status = _in_collision(path[i - 1, 0], path[i - 1, 1], path[i - 1, 2], path[i], blo, bhi, bcells, bgeom,
                               wlo, whi)
        if status != _OK:
            return i, status
    return 0, _OK


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _measure(hist, head, latency_steps, noise, meas):  # pragma: no cover - compiled
    """Motion capture: the ring-buffer state ``latency_steps`` physics steps ago, plus ``noise``
    (6,) on position and velocity, into ``meas`` (13,)."""
    tail = (head + 1) % (latency_steps + 1) if latency_steps > 0 else head
    for a in range(3):
        meas[a] = hist[tail, a] + noise[a]
        meas[3 + a] = hist[tail, 3 + a] + noise[3 + a]
    for a in range(6, _HIST):
        meas[a] = hist[tail, a]


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _advance(x, cmd, plant, model, onboard, n_att, n_phys, dt, hist, head, latency_steps, work, ncmd, rdes, path,
             blo, bhi, bcells, bgeom, wlo, whi, check_world, vmax, wmax, counters):  # pragma: no cover - compiled
    """One offboard period under ``cmd``: ``n_att`` onboard ticks of ``n_phys`` RK4 steps each.

    Updates ``x`` and the ring buffer; ``counters`` = [physics steps taken]; ``path`` is scratch of
    shape (n_att n_phys + 3, 3) (the period's positions, then the broad phase's box). Divergence
    is checked at every step; collision after the period, step by step up to the divergence (the
    same first event as checking each step as it is taken); on a collision ``path[0]`` and
    ``path[1]`` hold the colliding step's start and end. Returns (status code, ring-buffer head).
    """
    _command_matrix(cmd, rdes)
    for a in range(3):
        path[0, a] = x[a]
    m = 0
    status = _OK
    for _ in range(n_att):
        _attitude_control(x, cmd, rdes, model, onboard, ncmd)
        for i in range(4):
            ncmd[i] = min(max(ncmd[i], plant[P_WMIN]), plant[P_WMAX])
        for _ in range(n_phys):
            _rk4(x, ncmd, plant, dt, work)
            m += 1
            head += 1
            if head > latency_steps:
                head = 0
            for a in range(_HIST):
                hist[head, a] = x[a]
            for a in range(3):
                path[m, a] = x[a]
            sp = x[3] * x[3] + x[4] * x[4] + x[5] * x[5]
            wr = x[10] * x[10] + x[11] * x[11] + x[12] * x[12]
            if not (sp == sp and wr == wr):
                status = _DIVERGED_NAN
            elif sp > vmax * vmax:
                status = _DIVERGED_SPEED
            elif wr > wmax * wmax:
                status = _DIVERGED_RATE
            if status != _OK:
                break
        if status != _OK:
            break
    if check_world:
        last = path.shape[0] - 2
        i, hit = _first_collision(path, m if status == _OK else m - 1, blo, bhi, bcells, bgeom, wlo, whi,
                                  path[last:])
        if hit != _OK:
            counters[0] += i
            for a in range(3):  # path[0] first: path[i - 1] is read before path[1] is written
                path[0, a] = path[i - 1, a]
            for a in range(3):
                path[1, a] = path[i, a]
            return hit, head
    counters[0] += m
    return status, head


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _command_ok(cmd):  # pragma: no cover - compiled
    for i in range(CMD_SIZE):
        if not (cmd[i] == cmd[i]) or abs(cmd[i]) > 1e12:
            return False
    return True


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _fly_core(step, ref, x0, plant, model, onboard, cparams, cstate, noise, latency_steps, n_att, n_phys, dt, t0,
              dt_pos, blo, bhi, bcells, bgeom, wlo, whi, check_world, vmax, wmax, log_x, log_cmd, log_meas,
              log_c, impact):  # pragma: no cover - compiled
    """Fly one flight with the compiled controller ``step``; returns (status, ticks, steps, end time)
    and, on a collision, writes the colliding step's start and end into ``impact`` (6,)."""
    n_ticks = ref.shape[0]
    n_log = log_c.shape[1]
    x = x0.copy()
    work = np.empty((5, STATE_SIZE))
    hist = np.empty((latency_steps + 1, _HIST))
    for i in range(latency_steps + 1):
        for a in range(_HIST):
            hist[i, a] = x[a]
    head = 0
    cmd = np.empty(CMD_SIZE)
    ncmd = np.empty(4)
    rdes = np.empty(9)
    path = np.empty((n_att * n_phys + 3, 3))
    meas = np.empty(MEAS_SIZE)
    rk = np.empty(REF_SIZE)
    params = cparams.copy()
    state = cstate.copy()
    counters = np.zeros(1, dtype=np.int64)
    status = _OK
    ticks = 0
    for k in range(n_ticks):
        _measure(hist, head, latency_steps, noise[k], meas)
        for a in range(REF_SIZE):
            rk[a] = ref[k, a]
        step(t0 + k * dt_pos, meas, rk, model, params, state, cmd)
        for a in range(STATE_SIZE):
            log_x[k, a] = x[a]
        for a in range(CMD_SIZE):
            log_cmd[k, a] = cmd[a]
        for a in range(3):
            log_meas[k, a] = meas[a]
        for a in range(n_log):
            log_c[k, a] = state[a]
        ticks = k + 1
        if not _command_ok(cmd):
            return _CONTROLLER, ticks, counters[0], counters[0] * dt
        status, head = _advance(x, cmd, plant, model, onboard, n_att, n_phys, dt, hist, head, latency_steps, work,
                                ncmd, rdes, path, blo, bhi, bcells, bgeom, wlo, whi, check_world, vmax, wmax,
                                counters)
        if status != _OK:
            if status == _COLLISION or status == _OUT_OF_BOUNDS:
                for a in range(3):
                    impact[a] = path[0, a]
                    impact[3 + a] = path[1, a]
            return status, ticks, counters[0], counters[0] * dt
    return status, ticks, counters[0], counters[0] * dt


_F1 = types.float64[::1]
_F2 = types.float64[:, ::1]
_F3 = types.float64[:, :, ::1]
_I1 = types.int64[::1]
_STEP = types.FunctionType(CONTROLLER_SIGNATURE)
_RESULT = types.Tuple((types.int64, types.int64, types.int64, types.float64))


@numba.njit(_RESULT(_STEP, _F2, _F1, _F1, _F1, _F1, _F1, _F1, _F2, types.int64, types.int64, types.int64,
                    types.float64, types.float64, types.float64, _F2, _F2, _I1, _F1, _F1, _F1, types.boolean,
                    types.float64, types.float64, _F2, _F2, _F2, _F2, _F1), cache=True, nogil=True,
         error_model="numpy")
def _fly_one(step, ref, x0, plant, model, onboard, cparams, cstate, noise, latency_steps, n_att, n_phys, dt, t0,
             dt_pos, blo, bhi, bcells, bgeom, wlo, whi, check_world, vmax, wmax, log_x, log_cmd, log_meas,
             log_c, impact):  # pragma: no cover - compiled
    """One flight (explicit signature: compiled once for every controller, cached on disk)."""
    return _fly_core(step, ref, x0, plant, model, onboard, cparams, cstate, noise, latency_steps, n_att, n_phys,
                     dt, t0, dt_pos, blo, bhi, bcells, bgeom, wlo, whi, check_world, vmax, wmax, log_x, log_cmd,
                     log_meas, log_c, impact)


@numba.njit(types.void(_STEP, _F3, _I1, _F2, _F2, _F1, _F1, _F1, _F1, _F3, _I1, types.int64, types.int64,
                       types.float64, _F1, types.float64, _F2, _F2, _I1, _F1, _F1, _F1, types.boolean, types.float64,
                       types.float64, _F3, _F3, _F3, _F3, _F2, _F2), cache=True, parallel=True, error_model="numpy")
def _fly_batch(step, refs, n_ticks, x0s, plants, model, onboard, cparams, cstate, noises, latencies, n_att, n_phys,
               dt, t0s, dt_pos, blo, bhi, bcells, bgeom, wlo, whi, check_world, vmax, wmax, log_x, log_cmd, log_meas,
               log_c, out, impacts):  # pragma: no cover - compiled
    for f in numba.prange(refs.shape[0]):
        n = n_ticks[f]
        s, ticks, steps, tend = _fly_core(step, refs[f, :n], x0s[f], plants[f], model, onboard, cparams, cstate,
                                          noises[f, :n], latencies[f], n_att, n_phys, dt, t0s[f], dt_pos, blo, bhi,
                                          bcells, bgeom, wlo, whi, check_world, vmax, wmax, log_x[f, :n],
                                          log_cmd[f, :n], log_meas[f, :n], log_c[f, :n], impacts[f])
        out[f, 0] = s
        out[f, 1] = ticks
        out[f, 2] = steps
        out[f, 3] = tend


# ---------------------------------------------------------------- preparation (Python)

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
    noise: np.ndarray
    latency_steps: int


def _as_x0(x0: FlightState | np.ndarray | None, ref0: np.ndarray, plant: Plant) -> np.ndarray:
    if x0 is None:
        return hover_state(ref0[0:3], plant.vehicle, yaw=float(ref0[12]))
    x = x0.to_vector() if isinstance(x0, FlightState) else np.asarray(x0, dtype=float)
    if x.shape != (STATE_SIZE,) or not np.all(np.isfinite(x)):
        raise ParameterError(f"sim: x0 must be a FlightState or {STATE_SIZE} finite numbers, got shape {x.shape}")
    return np.ascontiguousarray(x)


def _prepare(traj: Trajectory, plant: Plant, config: SimConfig, duration: float,
             x0: FlightState | np.ndarray | None, seed: int,
             tables: dict[tuple[int, int], np.ndarray] | None = None) -> _Prepared:
    """A flight's inputs for ``duration`` s (checked by the caller); ``tables`` holds the reference
    tables of the batch by (trajectory object, ticks), so flights of one trajectory sample it once
    (and share the table)."""
    dt_pos = 1.0 / config.position_rate_hz
    n = int(math.floor(duration * config.position_rate_hz + 1e-9)) + 1
    t = traj.t_start + dt_pos * np.arange(n)
    tables = {} if tables is None else tables
    ref = tables.get((id(traj), n))
    if ref is None:
        ref = tables[(id(traj), n)] = _reference_table(traj, t)
    rng = np.random.default_rng(seed)
    noise = np.zeros((n, 6))
    mc = plant.mocap
    if mc.noise_m > 0:
        noise[:, 0:3] = rng.normal(0.0, mc.noise_m, (n, 3))
    if mc.velocity_noise_m_s > 0:
        noise[:, 3:6] = rng.normal(0.0, mc.velocity_noise_m_s, (n, 3))
    latency_steps = int(round(mc.latency_s * config.physics_rate_hz))
    return _Prepared(t=t, ref=ref, x0=_as_x0(x0, ref[0], plant), plant=pack_plant(plant.vehicle), noise=noise,
                     latency_steps=latency_steps)


#: RK4's stability limit on the negative real axis: |rate x step| must stay below it (2.785...).
RK4_STABILITY_LIMIT = 2.785


def _check_stiffness(vehicle: VehicleParams, config: SimConfig) -> None:
    """Refuse a plant whose linear decay rates (drag / mass per axis, 1 / the rotor lag) the fixed
    RK4 step cannot integrate: the flight would blow up numerically and read as a diverged vehicle.

    Raises:
        ParameterError: the fastest rate times the physics step is not below :data:`RK4_STABILITY_LIMIT`.
    """
    dt = 1.0 / config.physics_rate_hz
    rates = {f"drag_{'xyz'[i]} / mass": d / vehicle.mass for i, d in enumerate(vehicle.drag)}
    rates["1 / motor_time_constant"] = 1.0 / vehicle.motor_time_constant
    name, rate = max(rates.items(), key=lambda kv: kv[1])
    if not rate * dt < RK4_STABILITY_LIMIT:
        raise ParameterError(
            f"sim: the plant {vehicle.name!r} is too stiff for the physics step: {name} = {rate:.4g} 1/s, and RK4 "
            f"at {config.physics_rate_hz:g} Hz is stable only below {RK4_STABILITY_LIMIT / dt:.4g} 1/s (it would "
            f"read as a diverged flight); give the plant less drag, more mass or a slower rotor lag, or simulate "
            f"with SimConfig(physics_rate_hz=...) above {rate / RK4_STABILITY_LIMIT:.4g} Hz (Python API)")


def _world_arrays(world: World | None):
    """Blocks, their index (:func:`quadopt.occupancy.box_index`), bounds, and whether to check."""
    if world is None:
        inf = np.full(3, np.inf)
        cells, geom = box_index(np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(3), np.ones(3))
        return np.zeros((0, 3)), np.zeros((0, 3)), cells, geom, -inf, inf, False
    # writable copies: the world's arrays are read-only, and the kernels' signatures take writable ones
    lo, hi = np.array(world.blocks_lower, dtype=float), np.array(world.blocks_upper, dtype=float)
    cells, geom = box_index(lo, hi, world.bounds_lower, world.bounds_upper)
    return (lo, hi, cells, geom, np.array(world.bounds_lower, dtype=float),
            np.array(world.bounds_upper, dtype=float), True)


_MESSAGES = {
    _OK: "flight completed",
    _COLLISION: "vehicle entered an obstacle",
    _OUT_OF_BOUNDS: "vehicle left the world bounds",
    _DIVERGED_NAN: "state became NaN",
    _DIVERGED_SPEED: "speed ran away",
    _DIVERGED_RATE: "body rate ran away",
    _CONTROLLER: "the controller returned a command that is not finite",
}


def _status(code: int) -> FlightStatus:
    if code == _OK:
        return FlightStatus.COMPLETED
    if code in (_COLLISION, _OUT_OF_BOUNDS):
        return FlightStatus.COLLISION
    if code == _CONTROLLER:
        return FlightStatus.CONTROLLER_FAILED
    return FlightStatus.DIVERGED


@dataclass(frozen=True)
class _Logs:
    x: np.ndarray
    cmd: np.ndarray
    meas: np.ndarray
    ctrl: np.ndarray


def _impact_point(step: np.ndarray, code: int, blo: np.ndarray, bhi: np.ndarray, wlo: np.ndarray,
                  whi: np.ndarray) -> np.ndarray | None:
    """Where the colliding step (start ``step[0:3]``, end ``step[3:6]``) first touches a closed block
    (``blo``, ``bhi``) or leaves the bounds (``wlo``, ``whi``): on the surface, not past a thin
    wall; None unless ``code`` is a collision."""
    if code not in (_COLLISION, _OUT_OF_BOUNDS):
        return None
    a, b = step[0:3], step[3:6]
    d = b - a
    with np.errstate(divide="ignore", invalid="ignore"):
        if code == _OUT_OF_BOUNDS:  # the first face crossed, the point put on it (not a rounding past it)
            t = np.where(b < wlo, (wlo - a) / d, np.where(b > whi, (whi - a) / d, np.inf))
            first = float(np.clip(np.nanmin(t), 0.0, 1.0)) if np.isfinite(t).any() else 1.0
            return np.clip(a + first * d, wlo, whi) if np.all((a >= wlo) & (a <= whi)) else a.copy()
        # slab test against every block: the smallest entry parameter of those the step meets
        t1, t2 = (blo - a) / d, (bhi - a) / d
        flat = d == 0  # an axis the step does not move along: inside the slab or not at all
        inside = (a >= blo) & (a <= bhi)
        enter = np.where(flat, np.where(inside, -np.inf, np.inf), np.minimum(t1, t2))
        lo = enter.max(axis=1)
        hi = np.where(flat, np.where(inside, np.inf, -np.inf), np.maximum(t1, t2)).min(axis=1)
        meets = (lo <= hi) & (hi >= 0.0) & (lo <= 1.0)
    if not meets.any():
        return b.copy()
    k = int(np.flatnonzero(meets)[np.argmin(lo[meets])])
    if lo[k] <= 0.0:  # the step starts on or in the block
        return a.copy()
    point = a + lo[k] * d
    axis = int(np.argmax(enter[k]))  # the face it enters through: the point exactly on it
    point[axis] = blo[k, axis] if d[axis] > 0 else bhi[k, axis]
    return point


def _flight(p: _Prepared, ticks: int, code: int, steps: int, t_end: float, wall: float, logs: _Logs,
            config: SimConfig, controller: Controller, log_names: tuple[str, ...], impact: np.ndarray | None,
            step_times: np.ndarray | None = None, message: str | None = None) -> Flight:
    msg = _MESSAGES[code] if message is None else message
    if code != _OK:
        pos = impact if impact is not None else logs.x[ticks - 1, 0:3]
        msg = f"{msg} at t = {p.t[0] + t_end:.3f} s near {(np.round(pos, 3) + 0.0).tolist()}"  # no -0.0
        if code in (_DIVERGED_SPEED, _DIVERGED_RATE):
            msg += f" (limits {config.max_speed} m/s, {config.max_body_rate} rad/s)"
    n = ticks
    lx = logs.x
    return Flight(
        t=p.t[:n], position=lx[:n, 0:3], velocity=lx[:n, 3:6], attitude=lx[:n, 6:10], body_rates=lx[:n, 10:13],
        rotor_speeds=lx[:n, 13:17], ref_position=p.ref[:n, 0:3], ref_velocity=p.ref[:n, 3:6],
        ref_acceleration=p.ref[:n, 6:9], ref_yaw=p.ref[:n, 12], thrust_cmd=logs.cmd[:n, 0],
        attitude_cmd=logs.cmd[:n, 1:5], body_rate_cmd=logs.cmd[:n, 5:8], measured_position=logs.meas[:n],
        status=_status(code), message=msg, end_time_s=float(p.t[0] + t_end), sim_wall_time_s=wall,
        physics_steps=int(steps), controller=controller.spec.name,
        commands_body_rates=bool(controller.commands_body_rates), controller_log=logs.ctrl[:n],
        controller_log_names=log_names, controller_step_time_s=None if step_times is None else step_times[:n],
        impact_position=impact)


def default_controller() -> Controller:
    """The report's SE(3) controller with its gains (the default of every flight)."""
    from quadopt.controllers.se3 import SE3  # the shared default, part of the core

    return SE3()


def _setup(model: VehicleParams, loop: AttitudeLoop, config: SimConfig,
           limits: FeasibilityLimits | None) -> ControlSetup:
    return ControlSetup(model=model, attitude_loop=loop, rate_hz=config.position_rate_hz,
                        limits=limits or FeasibilityLimits())


def simulate(traj: Trajectory, plant: Plant | None = None, model: VehicleParams | None = None,
             controller: Controller | None = None, config: SimConfig | None = None, world: World | None = None,
             duration: float | None = None, x0: FlightState | np.ndarray | None = None, seed: int = 0,
             loop: AttitudeLoop | None = None, limits: FeasibilityLimits | None = None) -> Flight:
    """Fly ``traj`` in closed loop.

    Args:
        traj: the reference.
        plant: what is simulated (default: the nominal Crazyflie 2.0, perfect motion capture).
        model: what the controller believes (default: the nominal Crazyflie 2.0).
        controller: the offboard controller (default: the report's ``se3``, :func:`default_controller`).
        config: rates and limits.
        world: if given, collisions with its un-inflated boxes and bounds end the flight.
        duration: simulated time, s (default: the trajectory's end plus ``config.settle_time_s``).
        x0: initial state (default: hovering at the reference's start).
        seed: seed of the motion-capture noise.
        loop: onboard attitude-loop gains (default: the report's, :func:`quadopt.control.attitude_loop`).
        limits: the flyable limits told to the controller (default :class:`~quadopt.flatness.FeasibilityLimits`).
    Returns:
        The :class:`Flight`; collision, divergence and a failed controller are statuses, not exceptions.
    """
    return simulate_batch([traj], plants=[plant] if plant is not None else None, model=model, controller=controller,
                          config=config, world=world, duration=duration, x0s=None if x0 is None else [x0],
                          seeds=[seed], parallel=False, loop=loop, limits=limits)[0]


def simulate_batch(trajs: Sequence[Trajectory], plants: Sequence[Plant] | None = None,
                   model: VehicleParams | None = None, controller: Controller | None = None,
                   config: SimConfig | None = None, world: World | None = None, duration: float | None = None,
                   x0s: Sequence[FlightState | np.ndarray] | None = None, seeds: Sequence[int] | None = None,
                   parallel: bool = True, loop: AttitudeLoop | None = None,
                   limits: FeasibilityLimits | None = None) -> list[Flight]:
    """Fly many references with one controller (in parallel over flights when ``parallel`` and the
    controller is compiled).

    Arguments as :func:`simulate`, one per flight in ``trajs`` (references), ``plants`` (default:
    the model, perfect motion capture), ``x0s`` (initial states, default hovering) and ``seeds``
    (default 0, 1, ...); ``model``, ``controller``, ``config``, ``world``, ``duration``, ``loop``
    and ``limits`` are shared. ``parallel``: run the flights on numba's threads.

    Raises:
        ParameterError: lists of different lengths, a negative seed, or a bad duration or x0.
    """
    if isinstance(trajs, (str, bytes)) or not isinstance(trajs, Sequence):
        raise ParameterError(f"sim: the references must be a sequence of Trajectory, got {type(trajs).__name__}")
    for name, value, kind in (("config", config, SimConfig), ("model", model, VehicleParams),
                              ("controller", controller, Controller), ("world", world, World),
                              ("loop", loop, AttitudeLoop), ("limits", limits, FeasibilityLimits)):
        if value is not None:
            expect_type(value, kind, f"sim: {name}")
    for tr in trajs:
        expect_type(tr, Trajectory, "sim: the reference")
    for pl in plants or ():
        expect_type(pl, Plant, "sim: plant")
    config = config or SimConfig()
    model = model or crazyflie2()
    controller = controller if controller is not None else default_controller()
    loop = loop or attitude_loop()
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
    if duration is not None:
        expect_number(duration, "sim: duration")
    durations = [duration if duration is not None else tr.duration + config.settle_time_s for tr in trajs]
    bad_d = [d for d in durations if not (math.isfinite(d) and d > 0)]
    if bad_d:
        raise ParameterError(f"sim: duration must be positive and finite, got {bad_d[0]!r}")
    for pl in dict.fromkeys(plants):
        _check_stiffness(pl.vehicle, config)
    ticks = sum(durations) * config.position_rate_hz
    check_memory(f"the log of {nf} flight(s) of {ticks / config.position_rate_hz:.3g} s in all", ticks * BYTES_PER_TICK,
                 "fly shorter (a shorter --duration, --preroll or settle time) or fewer flights at once")
    tables: dict[tuple[int, int], np.ndarray] = {}
    preps = [_prepare(tr, pl, config, durations[i], None if x0s is None else x0s[i], seeds[i], tables)
             for i, (tr, pl) in enumerate(zip(trajs, plants))]
    setup = _setup(model, loop, config, limits)
    compiled = controller.compiled(setup)
    if compiled is None:
        return [_fly_python(p, controller, setup, config, world) for p in preps]
    return _fly_compiled(preps, controller, compiled, setup, config, world, parallel)


def _fly_compiled(preps: list[_Prepared], controller: Controller, cc: CompiledController, setup: ControlSetup,
                  config: SimConfig, world: World | None, parallel: bool) -> list[Flight]:
    nf = len(preps)
    n_max = max(p.t.size for p in preps)
    n_log = len(cc.log_names)
    model = pack_model(setup.model)
    onboard = pack_attitude_loop(setup.attitude_loop)
    blo, bhi, bcells, bgeom, wlo, whi, check = _world_arrays(world)
    dt = 1.0 / config.physics_rate_hz
    dt_pos = 1.0 / config.position_rate_hz
    logs = [_Logs(np.zeros((n_max, STATE_SIZE)), np.zeros((n_max, CMD_SIZE)), np.zeros((n_max, 3)),
                  np.zeros((n_max, n_log))) for _ in range(nf)]
    out = np.zeros((nf, 4))
    impacts = np.full((nf, 6), np.nan)
    t0 = time.perf_counter()
    if parallel and nf > 1:
        refs = np.zeros((nf, n_max, REF_SIZE))
        noises = np.zeros((nf, n_max, 6))
        for i, p in enumerate(preps):
            refs[i, :p.t.size] = p.ref
            noises[i, :p.t.size] = p.noise
        lx = np.zeros((nf, n_max, STATE_SIZE))
        lc = np.zeros((nf, n_max, CMD_SIZE))
        lm = np.zeros((nf, n_max, 3))
        lg = np.zeros((nf, n_max, n_log))
        _fly_batch(cc.step, refs, np.array([p.t.size for p in preps], dtype=np.int64),
                   np.array([p.x0 for p in preps]), np.array([p.plant for p in preps]), model, onboard, cc.params,
                   cc.state0, noises, np.array([p.latency_steps for p in preps], dtype=np.int64),
                   config.attitude_substeps, config.physics_substeps, dt, np.array([p.t[0] for p in preps]), dt_pos,
                   blo, bhi, bcells, bgeom, wlo, whi, check, config.max_speed, config.max_body_rate, lx, lc, lm, lg,
                   out, impacts)
        logs = [_Logs(lx[i], lc[i], lm[i], lg[i]) for i in range(nf)]
    else:
        for i, p in enumerate(preps):
            lg_ = logs[i]
            out[i] = _fly_one(cc.step, p.ref, p.x0, p.plant, model, onboard, cc.params, cc.state0, p.noise,
                              p.latency_steps, config.attitude_substeps, config.physics_substeps, dt, float(p.t[0]),
                              dt_pos, blo, bhi, bcells, bgeom, wlo, whi, check, config.max_speed,
                              config.max_body_rate, lg_.x, lg_.cmd, lg_.meas, lg_.ctrl, impacts[i])
    wall = (time.perf_counter() - t0) / nf
    return [_flight(p, int(out[i, 1]), int(out[i, 0]), int(out[i, 2]), float(out[i, 3]), wall, logs[i], config,
                    controller, cc.log_names, _impact_point(impacts[i], int(out[i, 0]), blo, bhi, wlo, whi))
            for i, p in enumerate(preps)]


def _fly_python(p: _Prepared, controller: Controller, setup: ControlSetup, config: SimConfig,
                world: World | None) -> Flight:
    """The Python path: compiled measurement and physics between Python controller calls."""
    n = p.t.size
    names = tuple(controller.log_names)
    logs = _Logs(np.zeros((n, STATE_SIZE)), np.zeros((n, CMD_SIZE)), np.zeros((n, 3)), np.zeros((n, len(names))))
    step_times = np.zeros(n)
    model = pack_model(setup.model)
    onboard = pack_attitude_loop(setup.attitude_loop)
    blo, bhi, bcells, bgeom, wlo, whi, check = _world_arrays(world)
    dt = 1.0 / config.physics_rate_hz
    lat = p.latency_steps
    x = p.x0.copy()
    hist = np.tile(x[:_HIST], (lat + 1, 1))
    head = 0
    work = np.empty((5, STATE_SIZE))
    ncmd = np.empty(4)
    rdes = np.empty(9)
    path = np.empty((config.attitude_substeps * config.physics_substeps + 3, 3))
    meas = np.empty(MEAS_SIZE)
    counters = np.zeros(1, dtype=np.int64)
    code, ticks, message = _OK, 0, None
    t0 = time.perf_counter()
    controller.start(setup, p.ref)
    for k in range(n):
        _measure(hist, head, lat, p.noise[k], meas)
        state = FlightState(position=meas[0:3].copy(), velocity=meas[3:6].copy(), attitude=meas[6:10].copy(),
                            body_rates=meas[10:13].copy(), rotor_speeds=x[13:17].copy())
        logs.x[k] = x
        logs.meas[k] = meas[0:3]
        ticks = k + 1
        c0 = time.perf_counter()
        try:
            command, values = controller.step(k, float(p.t[k]), state)
            cmd = np.ascontiguousarray(command.to_array())
        except ControllerError as exc:
            step_times[k] = time.perf_counter() - c0
            code, message = _CONTROLLER, f"controller {controller.spec.name} failed: {exc}"
            break
        step_times[k] = time.perf_counter() - c0
        logs.cmd[k] = cmd
        if len(names):
            logs.ctrl[k] = values
        if not _command_ok(cmd):
            code = _CONTROLLER
            break
        code, head = _advance(x, cmd, p.plant, model, onboard, config.attitude_substeps, config.physics_substeps, dt,
                              hist, head, lat, work, ncmd, rdes, path, blo, bhi, bcells, bgeom, wlo, whi, check,
                              config.max_speed, config.max_body_rate, counters)
        if code != _OK:
            break
    wall = time.perf_counter() - t0
    steps = int(counters[0])
    impact = _impact_point(path[0:2].ravel(), code, blo, bhi, wlo, whi)
    return _flight(p, ticks, code, steps, steps * dt, wall, logs, config, controller, names, impact, step_times,
                   message)
