"""The whole mission: world -> plan -> prune -> trajectory -> closed-loop flight -> metrics.

:func:`fly` takes one picklable :class:`FlyConfig` and returns one :class:`FlyResult`, so a
process pool or a Dask cluster runs the same function (the studies runner does). Planners and
generators are found by name through the plugin registry. Expected failures (no path, an
infeasible trajectory, a collision, a diverging flight) are statuses; input that cannot be
used (unknown world, start inside an obstacle, unknown plant key) raises a QuadoptError.
"""

from __future__ import annotations

import enum
import logging
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from quadopt import plugin
from quadopt.control import ControllerGains
from quadopt.errors import ParameterError
from quadopt.generation import GenerationResult
from quadopt.metrics import TrackingErrors, tracking_errors
from quadopt.planning import PlanningProblem, PlanResult
from quadopt.sim import Flight, FlightStatus, SimConfig, simulate
from quadopt.trajectory import Trajectory, hover
from quadopt.vehicle import make_plant
from quadopt.world import World, load_world

__all__ = ["FlyConfig", "FlyStatus", "FlyResult", "fly", "plan", "generate"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class FlyConfig:
    """Everything one mission depends on (what ``quadopt fly`` takes).

    Attributes:
        world: shipped world name or JSON path.
        planner: registered planner name.
        trajectory: registered trajectory-generator name.
        accel: bang-bang's nominal acceleration and minimum snap's acceleration limit, m/s^2
            (None: the generator's default, the report's 1.5).
        margin: safety margin, m (None: world file, else 0.3).
        resolution: grid resolution, m, one value or three (None: world file, else 0.125).
        times: time allocation, "heuristic" or "optimised" (None: the generator's default).
        plant: plant overrides, keys of :data:`quadopt.vehicle.PLANT_KEYS`.
        seed: seeds the sampling planners and the motion-capture noise.
        start: start, m (None: the world's).
        goal: goal, m (None: the world's).
        time_limit_s: planner time budget, s.
        planner_params: extra planner parameters (declared in its spec).
        trajectory_params: extra generator parameters (declared in its spec).
        settle_time_s: time simulated after the trajectory ends, s.
        preroll_s: hover at the start for this long before the mission, s, and start the mission
            from the state reached (as a real vehicle takes off and settles first; a plant heavier
            than the model then starts at its steady altitude offset). 0: start exactly at rest
            at the start point.
        feedforward: add the body-rate feed-forward from the reference jerk to the report's
            controller (Mellinger & Kumar 2011; off in the report).
        goal_tolerance_m: the flight reaches the goal when it ends within this distance, m.
    """

    world: str = "maze1"
    planner: str = "astar"
    trajectory: str = "minsnap"
    accel: float | None = None
    margin: float | None = None
    resolution: float | tuple[float, float, float] | None = None
    times: str | None = None
    plant: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    start: tuple[float, float, float] | None = None
    goal: tuple[float, float, float] | None = None
    time_limit_s: float = 1.0
    planner_params: dict[str, Any] = field(default_factory=dict)
    trajectory_params: dict[str, Any] = field(default_factory=dict)
    settle_time_s: float = 2.0
    preroll_s: float = 0.0
    feedforward: bool = False
    goal_tolerance_m: float = 0.15

    def __post_init__(self) -> None:
        if self.accel is not None and not (math.isfinite(self.accel) and self.accel > 0):
            raise ParameterError(f"accel must be a positive number of m/s^2, got {self.accel!r}")
        if self.margin is not None and not (math.isfinite(self.margin) and self.margin >= 0):
            raise ParameterError(f"margin must be a number >= 0 (m), got {self.margin!r}")
        if self.times is not None and self.times not in ("heuristic", "optimised"):
            raise ParameterError(f"times must be 'heuristic' or 'optimised', got {self.times!r}")
        if not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ParameterError(f"time_limit_s must be positive, got {self.time_limit_s!r}")
        if not (math.isfinite(self.preroll_s) and self.preroll_s >= 0):
            raise ParameterError(f"preroll_s must be a number of seconds >= 0, got {self.preroll_s!r}")
        if not (math.isfinite(self.goal_tolerance_m) and self.goal_tolerance_m > 0):
            raise ParameterError(f"goal_tolerance_m must be positive, got {self.goal_tolerance_m!r}")


class FlyStatus(enum.Enum):
    """Outcome of a mission."""

    SUCCESS = "success"
    """Planned, generated and flown to the end without collision or divergence."""
    COLLISION = "collision"
    """The flight hit an obstacle or left the bounds."""
    DIVERGED = "diverged"
    """The flight's state ran away."""
    NO_PATH = "no_path"
    """The planner found no path."""
    INFEASIBLE = "infeasible"
    """The generator could not produce a (collision-free) trajectory."""


@dataclass(frozen=True, eq=False)
class FlyResult:
    """A mission's outcome, its intermediate results and its metrics.

    Attributes:
        config: what was asked.
        status: the outcome.
        message: a sentence on it.
        world: the world flown.
        problem: the planning problem (grid with its resolution and margin, start, goal).
        plan: the planner's result.
        generation: the generator's result (None when planning failed).
        flight: the simulated flight (None when no trajectory).
        tracking: tracking errors of the flight against its reference.
        reached_goal: the flight ended within ``goal_tolerance_m`` of the goal.
        goal_error_m: distance from the final position to the goal, m.
        min_clearance_m: smallest distance from the flown path to an un-inflated obstacle or bound, m.
    """

    config: FlyConfig
    status: FlyStatus
    message: str
    world: World
    problem: PlanningProblem
    plan: PlanResult
    generation: GenerationResult | None = None
    flight: Flight | None = None
    tracking: TrackingErrors | None = None
    reached_goal: bool = False
    goal_error_m: float = float("nan")
    min_clearance_m: float = float("nan")

    @property
    def success(self) -> bool:
        """True when the mission succeeded."""
        return self.status is FlyStatus.SUCCESS

    @property
    def trajectory(self) -> Trajectory | None:
        """The generated trajectory, if any."""
        return None if self.generation is None else self.generation.trajectory

    def summary(self) -> dict[str, Any]:
        """The flat record printed by ``quadopt fly --json`` and stored by studies (JSON-able)."""
        nan = float("nan")
        axes = ("x", "y", "z")
        tr = self.tracking
        traj = self.trajectory
        peak_acc = peak_speed = nan
        if traj is not None:
            peak_acc, peak_speed = traj.peak_norm(2), traj.peak_norm(1)
        g = self.generation
        out: dict[str, Any] = {
            "status": self.status.value,
            "message": self.message,
            "world": self.world.name,
            "planner": self.config.planner,
            "trajectory": self.config.trajectory,
            "accel": _used(self.config.trajectory, "accel", self.config.accel, self.config.trajectory_params),
            "margin": self.problem.grid.margin,
            "resolution": self.problem.grid.resolution.tolist(),
            "times": _used(self.config.trajectory, "times", self.config.times, self.config.trajectory_params),
            "feedforward": self.config.feedforward,
            "preroll_s": self.config.preroll_s,
            "seed": self.config.seed,
            "plant": dict(self.config.plant),
            "reached_goal": self.reached_goal,
            "collided": self.flight is not None and self.flight.status is FlightStatus.COLLISION,
            "goal_error_m": self.goal_error_m,
            "flight_time_s": traj.duration if traj is not None else nan,
            "min_clearance_m": self.min_clearance_m,
            "position_rmse_m": tr.position_rmse_m if tr else nan,
            "max_position_error_m": tr.max_position_error_m if tr else nan,
            "mae_m": dict(zip(axes, tr.mae_m.tolist())) if tr else dict.fromkeys(axes, nan),
            "mae_pct": dict(zip(axes, tr.mae_pct.tolist())) if tr else dict.fromkeys(axes, nan),
            "velocity_mae_pct": dict(zip(axes, tr.velocity_mae_pct.tolist())) if tr else dict.fromkeys(axes, nan),
            "peak_acceleration_m_s2": peak_acc,
            "peak_speed_m_s": peak_speed,
            "path_length_m": self.plan.path_length_m,
            "pruned_length_m": self.plan.pruned_length_m,
            "n_waypoints": int(self.plan.waypoints.shape[0]),
            "n_segments": traj.n_segments if traj is not None else 0,
            "planning_time_s": self.plan.planning_time_s,
            "expansions": self.plan.expansions,
            "trajectory_time_s": g.generation_time_s if g is not None else nan,
            "trajectory_status": g.status.value if g is not None else None,
            "n_repairs": g.n_repairs if g is not None else 0,
            "time_scale": g.time_scale if g is not None else nan,
            "feasibility_violations": list(g.feasibility_violations) if g is not None else [],
            "sim_wall_time_s": self.flight.sim_wall_time_s if self.flight is not None else nan,
            "flight_status": self.flight.status.value if self.flight is not None else None,
        }
        return out


def _used(generator: str, key: str, given: Any, params: dict[str, Any]) -> Any:
    """The value of generator parameter ``key`` a mission used: given, else in params, else the default."""
    if given is not None:
        return given
    if key in params:
        return params[key]
    spec = plugin.load(plugin.TRAJECTORIES, generator).spec
    return next((p.default for p in spec.params if p.name == key), None)


def plan(config: FlyConfig, world: World | None = None) -> tuple[PlanningProblem, PlanResult]:
    """Pose the planning problem of ``config`` and solve it with its planner."""
    world = world or load_world(config.world)
    problem = PlanningProblem.from_world(world, start=config.start, goal=config.goal,
                                         resolution=config.resolution, margin=config.margin)
    params = dict(config.planner_params)
    spec = plugin.load(plugin.PLANNERS, config.planner).spec
    if "seed" in {p.name for p in spec.params} and "seed" not in params:
        params["seed"] = config.seed
    planner = plugin.create(plugin.PLANNERS, config.planner, **params)
    return problem, planner.solve(problem, time_limit=config.time_limit_s)


def generate(config: FlyConfig, waypoints: np.ndarray, problem: PlanningProblem | None) -> GenerationResult:
    """Generate the trajectory of ``config`` through ``waypoints`` (kept outside the problem's obstacles)."""
    params = dict(config.trajectory_params)
    if config.accel is not None:
        params["accel"] = config.accel
    if config.times is not None:
        params["times"] = config.times
    gen = plugin.create(plugin.TRAJECTORIES, config.trajectory, **params)
    return gen.generate(waypoints, grid=None if problem is None else problem.grid, yaw=0.0)


def fly(config: FlyConfig) -> FlyResult:
    """Run the mission described by ``config``: plan, generate, fly, measure."""
    world = load_world(config.world)
    plant = make_plant(**config.plant)  # validate before the expensive steps
    problem, plan_result = plan(config, world)
    meta = {"world": world, "problem": problem, "plan": plan_result}
    if not plan_result.success:
        return FlyResult(config=config, status=FlyStatus.NO_PATH, message=plan_result.message, **meta)
    gen = generate(config, plan_result.waypoints, problem)
    if not gen.success or gen.trajectory is None:
        return FlyResult(config=config, status=FlyStatus.INFEASIBLE, message=gen.message, generation=gen,
                         **meta)
    traj = gen.trajectory
    gains = ControllerGains(body_rate_feedforward=config.feedforward)
    t0 = time.perf_counter()
    x0 = None
    if config.preroll_s > 0:  # take off and settle at the start (no world: it may sag towards the floor)
        pre = simulate(hover(problem.start, config.preroll_s), plant=plant, gains=gains,
                       config=SimConfig(settle_time_s=0.0), seed=config.seed + 1)
        x0 = pre.state(-1)
    flight = simulate(traj, plant=plant, gains=gains, config=SimConfig(settle_time_s=config.settle_time_s),
                      world=world, x0=x0, seed=config.seed)
    logger.info("pipeline: flew %.2f s of trajectory in %.4f s wall time", traj.duration, time.perf_counter() - t0)
    tracking = tracking_errors(flight.position, flight.ref_position, flight.velocity, flight.ref_velocity)
    goal_error = float(np.linalg.norm(flight.position[-1] - problem.goal))
    reached = flight.success and goal_error <= config.goal_tolerance_m
    clearance = float(world.clearance(flight.position).min())
    status = {FlightStatus.COMPLETED: FlyStatus.SUCCESS, FlightStatus.COLLISION: FlyStatus.COLLISION,
              FlightStatus.DIVERGED: FlyStatus.DIVERGED}[flight.status]
    msg = (f"flew {traj.duration:.2f} s through {plan_result.waypoints.shape[0]} waypoints; ended "
           f"{goal_error:.3f} m from the goal" if flight.success else flight.message)
    return FlyResult(config=config, status=status, message=msg, generation=gen, flight=flight, tracking=tracking,
                     reached_goal=reached, goal_error_m=goal_error, min_clearance_m=clearance, **meta)


def config_from_dict(d: dict[str, Any]) -> FlyConfig:
    """A FlyConfig from a mapping of its field names (unknown keys are an error)."""
    known = set(FlyConfig.__dataclass_fields__)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ParameterError(f"unknown mission parameter(s) {unknown}; known: {sorted(known)}")
    return FlyConfig(**d)


def config_to_dict(c: FlyConfig) -> dict[str, Any]:
    """The mapping of a FlyConfig's fields (JSON-able)."""
    return asdict(c)
