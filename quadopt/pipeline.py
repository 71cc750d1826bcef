"""The whole mission: world -> plan -> prune -> trajectory -> closed-loop flight -> metrics.

:func:`fly` takes one picklable :class:`FlyConfig` and returns one :class:`FlyResult`, so a
process pool or a Dask cluster runs the same function (the studies runner does). Planners,
generators and controllers are found by name through the plugin registry and created (their
parameters validated) before any work starts. Expected failures (no path, an infeasible
trajectory, a collision, a diverging flight, a flight that ends away from the goal, a failed
controller) are statuses; input that cannot be used (unknown world, start inside an obstacle,
unknown plant key or plugin parameter) raises a :class:`~quadopt.errors.QuadoptError`.

The stages are also public, for a notebook: :func:`plan` (a planner on a
:class:`~quadopt.planning.PlanningProblem`, then pruning), :func:`generate` (a generator through
waypoints) and :func:`quadopt.sim.simulate` (a controller flying a trajectory).
"""

from __future__ import annotations

import dataclasses
import enum
import json
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadopt import plugin
from quadopt.control import Controller
from quadopt.errors import ParameterError, QuadoptError, expect_number, expect_type
from quadopt.flatness import FeasibilityLimits, check_feasibility
from quadopt.generation import FALLBACK_WARNING, GenerationResult, TimeAllocation
from quadopt.jsonable import to_jsonable
from quadopt.metrics import INSIDE_MARGIN, MissionMetrics, mission_metrics, trajectory_peaks
from quadopt.occupancy import OccupancyGrid
from quadopt.planning import PlanningProblem, PlanResult, seeded
from quadopt.plugin import Params
from quadopt.pruning import PruningMethod, pruning_method
from quadopt.resources import check_memory
from quadopt.sim import BYTES_PER_TICK, Flight, FlightStatus, SimConfig, simulate_batch
from quadopt.trajectory import Trajectory
from quadopt.vehicle import make_plant
from quadopt.world import World, load_world, world_digest

__all__ = ["FlyConfig", "FlyStatus", "FlyResult", "fly", "fly_batch", "plan", "generate", "make_planner",
           "make_generator", "make_controller", "DEFAULT_CONTROLLER"]

logger = logging.getLogger(__name__)

#: The controller of every flight unless another is named: the report's geometric controller.
DEFAULT_CONTROLLER = "se3"

#: FlyConfig fields that the generator's parameters must not repeat (one parameter, one route).
_GENERATOR_FIELDS = ("accel", "times")


@dataclass(frozen=True)
class FlyConfig:
    """Everything one mission depends on (what ``quadopt fly`` takes).

    Attributes:
        world: shipped world name, JSON path, or a :class:`~quadopt.world.World`.
        planner: registered planner name (``quadopt planners``).
        trajectory: registered trajectory-generator name (``quadopt trajectories``).
        controller: registered controller name (``quadopt controllers``).
        accel: the generator's ``accel`` parameter, m/s^2: bang-bang's nominal acceleration,
            minimum snap's acceleration limit (None: the generator's default, the report's 1.5).
            The only route to it: ``trajectory_params`` may not hold it.
        times: the generator's ``times`` parameter, a :class:`~quadopt.generation.TimeAllocation`
            (None: the generator's default). Likewise the only route.
        margin: safety margin, m (None: world file, else the report's; :func:`quadopt.planning.grid_options`).
        resolution: grid resolution, m, one value or three (None: likewise).
        plant: plant overrides, keys of :data:`quadopt.vehicle.PLANT_KEYS`.
        seed: seeds the sampling planners and the motion-capture noise.
        start: start, m (None: the world's).
        goal: goal, m (None: the world's).
        time_limit_s: planner time budget, s (None: the planner's own default; A* runs to
            completion, the OMPL planners take 1 s).
        pruning: how the dense path becomes waypoints (:class:`~quadopt.pruning.PruningMethod`).
        planner_params: extra planner parameters (declared in its spec).
        trajectory_params: extra generator parameters (declared in its spec).
        controller_params: controller parameters (declared in its spec), e.g. ``{"feedforward": True}``.
        settle_time_s: time simulated after the trajectory ends, s.
        preroll_s: hover at the start for this long before the mission, s, in the same flight
            (as a real vehicle takes off and settles first: a plant heavier than the model then
            starts at its steady altitude offset, and an adaptive controller has converged).
            Metrics cover the mission only. 0: start exactly at rest at the start point.
        goal_tolerance_m: the flight reaches the goal when it ends within this distance, m.
    """

    world: str | World = "maze1"
    planner: str = "astar"
    trajectory: str = "minsnap"
    controller: str = DEFAULT_CONTROLLER
    accel: float | None = None
    times: TimeAllocation | None = None
    margin: float | None = None
    resolution: float | tuple[float, float, float] | None = None
    plant: dict[str, float] = field(default_factory=dict)
    seed: int = 0
    start: tuple[float, float, float] | None = None
    goal: tuple[float, float, float] | None = None
    time_limit_s: float | None = None
    pruning: PruningMethod = PruningMethod.FEWEST
    planner_params: dict[str, Any] = field(default_factory=dict)
    trajectory_params: dict[str, Any] = field(default_factory=dict)
    controller_params: dict[str, Any] = field(default_factory=dict)
    settle_time_s: float = 2.0
    preroll_s: float = 0.0
    goal_tolerance_m: float = 0.15

    def __post_init__(self) -> None:
        if not isinstance(self.world, (str, Path, World)):
            raise ParameterError(f"world must be a shipped world's name, a JSON file path or a World, got "
                                 f"{self.world!r}")
        for name in ("plant", "planner_params", "trajectory_params", "controller_params"):
            value = getattr(self, name)
            if not isinstance(value, Mapping) or not all(isinstance(k, str) for k in value):
                raise ParameterError(f"{name} must be a mapping of parameter names to values, got {value!r}")
        for name in ("planner", "trajectory", "controller"):
            if not isinstance(getattr(self, name), str):
                raise ParameterError(f"{name} must be a registered name (a string), got {getattr(self, name)!r}")
        for name in ("margin", "time_limit_s", "settle_time_s", "preroll_s", "goal_tolerance_m", "accel"):
            value = getattr(self, name)  # numpy scalars count as numbers; each is kept as a float
            if value is None and name in ("margin", "time_limit_s", "accel"):  # None: the default
                continue
            expect_number(value, name)
            object.__setattr__(self, name, float(value))
        for name in ("start", "goal"):
            value = getattr(self, name)
            if value is None:
                continue
            try:
                point = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                point = np.zeros(0)
            if isinstance(value, (str, bytes)) or point.shape != (3,) or not np.all(np.isfinite(point)):
                raise ParameterError(f"{name} must be three finite numbers x, y, z (m), got {value!r:.60}")
            object.__setattr__(self, name, tuple(float(v) for v in point))
        if self.accel is not None and not (math.isfinite(self.accel) and self.accel > 0):
            raise ParameterError(f"accel must be a positive number of m/s^2, got {self.accel!r}")
        if self.margin is not None and not (math.isfinite(self.margin) and self.margin >= 0):
            raise ParameterError(f"margin must be a number >= 0 (m), got {self.margin!r}")
        if self.times is not None:
            try:
                object.__setattr__(self, "times", TimeAllocation(self.times))
            except ValueError:
                raise ParameterError(f"times must be one of {[t.value for t in TimeAllocation]}, "
                                     f"got {self.times!r}") from None
        object.__setattr__(self, "pruning", pruning_method(self.pruning, "pruning", ParameterError))
        if self.time_limit_s is not None and not (math.isfinite(self.time_limit_s) and self.time_limit_s > 0):
            raise ParameterError(f"time_limit_s must be positive, got {self.time_limit_s!r}")
        if not (math.isfinite(self.settle_time_s) and self.settle_time_s >= 0):
            raise ParameterError(f"settle_time_s must be a number of seconds >= 0, got {self.settle_time_s!r}")
        if not (math.isfinite(self.preroll_s) and self.preroll_s >= 0):
            raise ParameterError(f"preroll_s must be a number of seconds >= 0, got {self.preroll_s!r}")
        # what the flight's log needs besides the trajectory: refused with the config, before any work
        check_memory(f"the log of a {self.preroll_s + self.settle_time_s:.3g} s pre-roll and settle",
                     (self.preroll_s + self.settle_time_s) * SimConfig().position_rate_hz * BYTES_PER_TICK,
                     "choose a shorter --preroll or settle time")
        if not (math.isfinite(self.goal_tolerance_m) and self.goal_tolerance_m > 0):
            raise ParameterError(f"goal_tolerance_m must be positive, got {self.goal_tolerance_m!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, (int, np.integer)) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")
        if "seed" in self.planner_params:
            raise ParameterError("planner_params ['seed']: give the seed as the FlyConfig field (--seed), not as a "
                                 "planner parameter: one parameter, one route (it seeds the planner and the noise)")
        twice = sorted(set(_GENERATOR_FIELDS) & set(self.trajectory_params))
        if twice:
            raise ParameterError(f"trajectory_params {twice}: give {', '.join(twice)} as the FlyConfig field(s) "
                                 "(--accel, --times), not as a generator parameter: one parameter, one route")

    @property
    def world_name(self) -> str:
        """The world's label: its shipped name, file path or :attr:`World.name`."""
        return self.world.name if isinstance(self.world, World) else str(self.world)

    def generator_params(self) -> dict[str, Any]:
        """The generator's keyword parameters: ``trajectory_params`` plus ``accel`` and ``times`` when set."""
        out = dict(self.trajectory_params)
        if self.accel is not None:
            out["accel"] = self.accel
        if self.times is not None:
            out["times"] = self.times
        return out


#: Share of a flyable limit (tilt, thrust, body rate) from which a failed flight's warning names it.
LIMIT_SHARE_HINT = 0.9


class FlyStatus(enum.Enum):
    """Outcome of a mission."""

    SUCCESS = "success"
    """Planned, generated and flown to the end, without collision or divergence, to the goal."""
    MISSED_GOAL = "missed_goal"
    """Flown to the end without collision, but it ended farther from the goal than the tolerance."""
    COLLISION = "collision"
    """The flight hit an obstacle or left the bounds."""
    DIVERGED = "diverged"
    """The flight's state ran away."""
    CONTROLLER_FAILED = "controller_failed"
    """The controller could not produce a command (its solver failed)."""
    NO_PATH = "no_path"
    """The planner found no path."""
    INFEASIBLE = "infeasible"
    """The generator could not produce a (collision-free) trajectory."""


_FLIGHT_STATUS = {FlightStatus.COLLISION: FlyStatus.COLLISION, FlightStatus.DIVERGED: FlyStatus.DIVERGED,
                  FlightStatus.CONTROLLER_FAILED: FlyStatus.CONTROLLER_FAILED}


@dataclass(frozen=True, eq=False)
class FlyResult:
    """A mission's outcome, its intermediate results and its metrics.

    Attributes:
        config: what was asked.
        status: the outcome.
        message: a sentence on it.
        world: the world flown.
        problem: the planning problem (grid with its resolution and margin, start, goal).
        plan: the planner's result, pruned.
        metrics: the mission's metrics (:class:`~quadopt.metrics.MissionMetrics`).
        planner_params: the planner's parameters as used (defaults filled in).
        generator_params: the generator's parameters as used.
        controller_params: the controller's parameters as used.
        generation: the generator's result (None when planning failed).
        flight: the simulated mission (None when no trajectory); with a pre-roll, from t = 0.
    """

    config: FlyConfig
    status: FlyStatus
    message: str
    world: World
    problem: PlanningProblem
    plan: PlanResult
    metrics: MissionMetrics
    planner_params: Params
    generator_params: Params
    controller_params: Params
    generation: GenerationResult | None = None
    flight: Flight | None = None

    @property
    def success(self) -> bool:
        """True when the mission succeeded."""
        return self.status is FlyStatus.SUCCESS

    @property
    def trajectory(self) -> Trajectory | None:
        """The generated trajectory, if any."""
        return None if self.generation is None else self.generation.trajectory

    @property
    def warnings(self) -> list[str]:
        """Sentences on what the status does not say: a generator that returned its fallback,
        flatness-limit violations with their reason, a failed flight's reference at the vehicle's
        limits, a flown clearance inside the safety margin."""
        out: list[str] = []
        if self.generation is not None:
            if self.generation.fallback:
                out.append(f"generation: {self.generation.generator} {FALLBACK_WARNING}: {self.generation.fallback}")
            out.extend(f"feasibility: {v}" for v in self.generation.feasibility_violations)
        out.extend(self._limit_hint())
        clearance, margin = self.metrics.min_clearance_m, self.problem.grid.margin
        if math.isfinite(clearance) and clearance < margin and not self.metrics.collided:  # a collision says more
            shown = next((t for d in (3, 6, 9) if float(t := f"{clearance:.{d}f}") < margin), f"{clearance!r}")
            out.append(f"the flight came {shown} m from an obstacle or bound, inside the {margin:g} m "
                       f"{INSIDE_MARGIN}")
        return out

    def _limit_hint(self) -> list[str]:
        """For a flight that failed in the air: the flyable limit its reference came nearest (as a
        share of it), when that leaves the controller almost no authority to correct errors."""
        if self.status not in (FlyStatus.COLLISION, FlyStatus.MISSED_GOAL, FlyStatus.DIVERGED) \
                or self.trajectory is None:
            return []
        rep, limits = check_feasibility(self.trajectory), FeasibilityLimits()
        shares = {"tilt": rep.max_tilt_rad / limits.max_tilt_rad, "thrust": rep.max_thrust_n / rep.thrust_limit_n,
                  "body-rate": rep.max_body_rate_rad_s / limits.max_body_rate_rad_s}
        name, share = max(shares.items(), key=lambda kv: kv[1])
        if not share >= LIMIT_SHARE_HINT:
            return []
        off = self.controller_params.get("feedforward") is False
        return [f"the reference uses {share:.0%} of the vehicle's {name} limit, leaving the controller almost no "
                "authority to correct its errors" + ("; the controller's body-rate feed-forward is off "
                                                     "(--controller-param feedforward=true)" if off else "")]

    def summary(self) -> dict[str, Any]:
        """The flat record printed by ``quadopt fly --json`` and stored by studies (JSON-able):
        what was flown, the outcome, then every :class:`~quadopt.metrics.MissionMetrics` field."""
        g = self.generation
        c = self.config
        out: dict[str, Any] = {
            "status": self.status.value,
            "message": self.message,
            "world": self.world.name,
            "planner": c.planner,
            "trajectory": c.trajectory,
            "controller": c.controller,
            "accel": self.generator_params.get("accel"),
            "margin": self.problem.grid.margin,
            "resolution": self.problem.grid.resolution.tolist(),
            "times": self.generator_params.get("times"),
            "feedforward": bool(self.controller_params.get("feedforward", False)),
            "planner_params": dict(self.planner_params),
            "trajectory_params": {k: v for k, v in self.generator_params.items() if k not in _GENERATOR_FIELDS},
            "controller_params": dict(self.controller_params),
            "pruning": c.pruning.value,
            "preroll_s": c.preroll_s,
            "seed": c.seed,
            "plant": dict(c.plant),
            "trajectory_status": g.status.value if g is not None else None,
            "trajectory_fallback": bool(g.fallback) if g is not None else False,
            "feasibility_violations": list(g.feasibility_violations) if g is not None else [],
            "flight_status": self.flight.status.value if self.flight is not None else None,
            "warnings": self.warnings,
        }
        out.update(self.metrics.to_dict())
        return out


def make_planner(name: str = "astar", **params: Any) -> Any:
    """The registered planner ``name`` with ``params`` (validated; ``quadopt planners`` lists them)."""
    return plugin.create(plugin.PLANNERS, name, **params)


def make_generator(name: str = "minsnap", **params: Any) -> Any:
    """The registered trajectory generator ``name`` with ``params`` (``quadopt trajectories``)."""
    return plugin.create(plugin.TRAJECTORIES, name, **params)


def make_controller(name: str = DEFAULT_CONTROLLER, **params: Any) -> Controller:
    """The registered controller ``name`` with ``params`` (``quadopt controllers``), for
    :func:`quadopt.sim.simulate`."""
    return plugin.create(plugin.CONTROLLERS, name, **params)


def plan(problem: PlanningProblem, planner: str = "astar", *, time_limit_s: float | None = None, seed: int | None = 0,
         pruning: PruningMethod = PruningMethod.FEWEST, **params: Any) -> PlanResult:
    """Solve ``problem`` with the registered ``planner`` and prune the path (the pipeline's first stages).

    Args:
        problem: the query (:meth:`PlanningProblem.from_world`).
        planner: registered planner name.
        time_limit_s: time budget, s (None: the planner's default).
        seed: given to planners that declare a ``seed`` parameter (None: their default).
        pruning: how the dense path becomes waypoints.
        **params: the planner's parameters (``quadopt planners`` lists them).
    Returns:
        the planner's result with its waypoints.
    """
    expect_type(problem, PlanningProblem, "plan: problem")
    if time_limit_s is not None:
        expect_number(time_limit_s, "plan: time_limit_s")
        if not (math.isfinite(time_limit_s) and time_limit_s > 0):
            raise ParameterError(f"plan: time_limit_s must be a positive number of seconds, got {time_limit_s!r}")
    pruning = pruning_method(pruning, "plan: pruning", ParameterError)
    cls = plugin.load(plugin.PLANNERS, planner)
    return cls(**seeded(cls.spec, params, seed)).solve(problem, time_limit=time_limit_s).pruned(problem.grid, pruning)


def generate(waypoints: np.ndarray, generator: str = "minsnap", *, grid: OccupancyGrid | None = None,
             yaw: float = 0.0, **params: Any) -> GenerationResult:
    """A trajectory through ``waypoints`` (n, 3), m, by the registered ``generator``.

    Args:
        waypoints: m, shape (n, 3).
        generator: registered generator name.
        grid: keep the trajectory outside this grid's inflated obstacles (None: no obstacles).
        yaw: constant heading, rad.
        **params: the generator's parameters (``accel``, ``times``, ...; ``quadopt trajectories``).
    """
    if grid is not None:
        expect_type(grid, OccupancyGrid, "generate: grid")
    return make_generator(generator, **params).generate(waypoints, grid=grid, yaw=yaw)


def _with_preroll(traj: Trajectory, preroll_s: float) -> Trajectory:
    """``traj`` preceded by a hover at its start for ``preroll_s`` s (the hover from t = -preroll_s)."""
    c = traj.local_coefficients()
    hold = np.zeros((1,) + c.shape[1:])
    hold[0, 0] = traj(traj.t_start)
    return Trajectory.from_local_coefficients(np.concatenate([[preroll_s], traj.durations]),
                                              np.concatenate([hold, c]), t_start=traj.t_start - preroll_s,
                                              waypoints=traj.waypoints, name=traj.name)


def fly(config: FlyConfig) -> FlyResult:
    """Run the mission described by ``config``: plan, prune, generate, fly, measure.

    Every plugin is created (its parameters checked) and the plant built before planning, so
    bad input fails at once.
    """
    return fly_batch([config])[0]


def _key(*parts: Any) -> str:
    return json.dumps(to_jsonable(parts), sort_keys=True, default=repr)


@dataclass
class _Mission:
    """One configuration's stages while a batch flies (internal); a mission exists once it is planned."""

    config: FlyConfig
    world: World
    plant: Any
    planner: Any
    generator: Any
    controller: Controller
    problem: PlanningProblem
    plan: PlanResult
    plan_key: str
    generation: GenerationResult | None = None
    generation_key: str = ""


def fly_batch(configs: Sequence[FlyConfig], *, return_exceptions: bool = False,
              parallel: bool = True) -> list[Any]:
    """Fly many missions, sharing the work they have in common; the results are those of
    :func:`fly` for each configuration, in order.

    Missions with the same planning input (world content, planner and its parameters, seed where
    the planner takes one, resolution, margin, start, goal, time limit, pruning) are planned
    once; those that also share the generator and its parameters are generated once; those
    that share the world, the controller and its parameters, the pre-roll and the settle time
    fly in one call of the batched simulator (their trajectories, plants and noise seeds may
    differ: the flights are independent, so each is the flight :func:`fly` would give).

    Args:
        configs: the missions.
        return_exceptions: put the exception a configuration raised (bad input) in its place
            instead of raising it, so one bad run costs no other.
        parallel: let the batched simulator fly on numba's threads.
    Raises:
        QuadoptError: the first configuration that cannot be used, unless ``return_exceptions``.
    """
    for c in configs:
        expect_type(c, FlyConfig, "fly: config")
    out: list[Any] = [None] * len(configs)
    worlds: dict[str, World] = {}
    missions: dict[int, _Mission] = {}
    plans: dict[str, tuple[PlanningProblem, PlanResult]] = {}
    gens: dict[str, GenerationResult] = {}

    def fail(i: int, exc: Exception) -> None:
        if not return_exceptions:
            raise exc
        out[i] = exc
        missions.pop(i, None)

    for i, c in enumerate(configs):  # validate everything, then plan (once per planning input)
        try:
            name = c.world_name if isinstance(c.world, World) else str(Path(c.world))
            world = c.world if isinstance(c.world, World) else worlds.get(name) or load_world(c.world)
            if not isinstance(c.world, World):
                worlds[name] = world
            pcls = plugin.load(plugin.PLANNERS, c.planner)
            plant = make_plant(**c.plant)
            planner = pcls(**seeded(pcls.spec, c.planner_params, c.seed))
            generator = make_generator(c.trajectory, **c.generator_params())
            controller = make_controller(c.controller, **c.controller_params)
            plan_key = _key(world_digest(world), c.planner, dict(planner.params), c.resolution, c.margin, c.start,
                            c.goal, c.time_limit_s, c.pruning)
            if plan_key not in plans:
                problem = PlanningProblem.from_world(world, start=c.start, goal=c.goal, resolution=c.resolution,
                                                     margin=c.margin)
                problem.require_motion()
                logger.info("pipeline: planning with %s on %s", c.planner, world.name)
                plans[plan_key] = (problem, planner.solve(problem, time_limit=c.time_limit_s)
                                   .pruned(problem.grid, c.pruning))
            problem, plan_result = plans[plan_key]
            missions[i] = _Mission(config=c, world=world, plant=plant, planner=planner, generator=generator,
                                   controller=controller, problem=problem, plan=plan_result, plan_key=plan_key)
        except QuadoptError as exc:
            fail(i, exc)
    for i, m in list(missions.items()):  # generate, once per generation input
        if not m.plan.success:
            continue
        m.generation_key = _key(m.plan_key, m.config.trajectory, dict(m.generator.params))
        try:
            if m.generation_key not in gens:
                logger.info("pipeline: generating with %s", m.config.trajectory)
                gens[m.generation_key] = m.generator.generate(m.plan.waypoints, grid=m.problem.grid, yaw=0.0)
            m.generation = gens[m.generation_key]
        except QuadoptError as exc:
            fail(i, exc)
    batches: dict[str, list[int]] = {}
    trajectories: dict[int, Trajectory] = {}  # the missions that fly, with their trajectories
    for i, m in missions.items():
        if m.generation is not None and m.generation.success and m.generation.trajectory is not None:
            trajectories[i] = m.generation.trajectory
            c = m.config
            k = _key(world_digest(m.world), c.controller, dict(m.controller.params), c.preroll_s, c.settle_time_s)
            batches.setdefault(k, []).append(i)
    flights: dict[int, Flight] = {}
    for members in batches.values():  # fly: one batched call per world, controller, pre-roll and settle time
        first = missions[members[0]]
        c = first.config
        refs = []
        for i in members:
            traj = trajectories[i]
            refs.append(_with_preroll(traj, c.preroll_s) if c.preroll_s > 0 else traj)
        t0 = time.perf_counter()
        logger.info("pipeline: flying %d mission(s) with %s", len(members), c.controller)
        done = simulate_batch(refs, plants=[missions[i].plant for i in members], controller=first.controller,
                              config=SimConfig(settle_time_s=c.settle_time_s), world=first.world,
                              seeds=[missions[i].config.seed for i in members], parallel=parallel)
        logger.info("pipeline: flew %d missions in %.4f s wall time", len(members), time.perf_counter() - t0)
        for i, f in zip(members, done):
            flights[i] = f.since(trajectories[i].t_start) if c.preroll_s > 0 else f
    peaks: dict[str, tuple[float, float]] = {}  # per trajectory, shared by the missions flying it
    for i, m in missions.items():
        if i in trajectories and m.generation_key not in peaks:
            peaks[m.generation_key] = trajectory_peaks(trajectories[i])
        out[i] = _result(m, flights.get(i), peaks.get(m.generation_key))
    return out


def _result(m: _Mission, flight: Flight | None, peaks: tuple[float, float] | None) -> FlyResult:
    """The FlyResult of one mission from its stages (``peaks``: its trajectory's, if known)."""
    c, plan_result, gen = m.config, m.plan, m.generation
    meta: dict[str, Any] = dict(config=c, world=m.world, problem=m.problem, plan=plan_result,
                                planner_params=m.planner.params, generator_params=m.generator.params,
                                controller_params=m.controller.params, generation=gen, flight=flight)
    metrics = mission_metrics(plan_result, gen, flight, m.world, m.problem.goal, c.goal_tolerance_m, peaks)
    if not plan_result.success:
        return FlyResult(status=FlyStatus.NO_PATH, message=plan_result.message, metrics=metrics, **meta)
    assert gen is not None  # a planned mission is generated (or dropped with its exception)
    if flight is None:
        return FlyResult(status=FlyStatus.INFEASIBLE, message=gen.message, metrics=metrics, **meta)
    traj = gen.trajectory
    assert traj is not None and plan_result.waypoints is not None  # it flew: generated through the waypoints
    status = _FLIGHT_STATUS.get(flight.status, FlyStatus.SUCCESS)
    if status is FlyStatus.SUCCESS and not metrics.reached_goal:
        status = FlyStatus.MISSED_GOAL
    if flight.success:
        msg = (f"flew {traj.duration:.2f} s through {plan_result.waypoints.shape[0]} waypoints; ended "
               f"{metrics.goal_error_m:.3f} m from the goal")
        if status is FlyStatus.MISSED_GOAL:
            msg += f", farther than the {c.goal_tolerance_m:g} m tolerance"
    else:
        msg = flight.message
    return FlyResult(status=status, message=msg, metrics=metrics, **meta)


def config_from_dict(d: dict[str, Any]) -> FlyConfig:
    """A FlyConfig from a mapping of its field names (unknown keys are an error)."""
    known = set(FlyConfig.__dataclass_fields__)
    unknown = sorted(set(d) - known)
    if unknown:
        raise ParameterError(f"unknown mission parameter(s) {unknown}; known: {sorted(known)}")
    return FlyConfig(**d)


def config_to_dict(c: FlyConfig) -> dict[str, Any]:
    """The mapping of a FlyConfig's fields (a World object is named by its label)."""
    return asdict(dataclasses.replace(c, world=c.world_name))
