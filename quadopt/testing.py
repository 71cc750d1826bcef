"""The property suite every planner, trajectory generator and controller must pass.

Call it from your plugin's tests (no pytest needed; a failed property raises
:class:`PropertyViolation`, an ``AssertionError``, naming the plugin, the case and the rule)::

    from quadopt.testing import check_planner, check_generator, check_controller
    check_planner(MyPlanner)          # or check_planner("my-planner") once it is installed

quadopt's own tests run it over every registered plugin, discovered through the entry points,
so a newly installed plugin is covered without editing a test. The properties (after OMPL's
``tests/base/PlannerTest.h``, one suite for every implementation):

- planners: the path starts and ends exactly at the query, is collision-free with the margin
  under the exact segment test, on mazes and a room; a sealed goal is ``no_path``, not an
  exception; the time limit is honoured; with a seed (or deterministic) the same query gives
  the same path; start equal to goal is handled; unknown parameters are refused.
- generators: the trajectory passes every waypoint in order, rests at both ends, is continuous
  to the order its capabilities claim (``continuous-acceleration`` 2, ``continuous-jerk`` 3,
  else 1), stays under the ``accel`` it was given, reports feasibility truthfully (its
  violations are empty exactly when :func:`quadopt.flatness.check_feasibility` finds none), is
  collision-free when given a grid (or says ``collision``), is deterministic, and refuses bad input.
- controllers: the commands are finite and within the vehicle's thrust; it holds a hover and
  tracks a gentle line on the nominal plant; two flights are identical; unknown parameters are
  refused.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from quadopt import plugin
from quadopt.errors import ParameterError, QuadoptError, TrajectoryError
from quadopt.flatness import check_feasibility
from quadopt.generation import GenerationStatus
from quadopt.planning import PlanningProblem, PlanStatus
from quadopt.trajectory import Trajectory, hover
from quadopt.world import World, load_world

__all__ = ["PropertyViolation", "check_planner", "check_generator", "check_controller", "sealed_goal_problem"]

#: Slack on a planner's time limit, s (process scheduling, Python around a compiled search).
TIME_LIMIT_SLACK_S = 1.0
#: Relative tolerance on a generator's peak acceleration against its ``accel``.
ACCEL_TOLERANCE = 1e-3


class PropertyViolation(AssertionError):
    """A plugin broke a property of its contract."""


def _check(ok: bool, who: str, rule: str) -> None:
    if not ok:
        raise PropertyViolation(f"{who}: {rule}")


def _plugin_class(group: str, plugin_or_name: Any) -> Any:
    return plugin.load(group, plugin_or_name) if isinstance(plugin_or_name, str) else plugin_or_name


def _make(cls: Any, params: dict[str, Any]) -> Any:
    return cls(**params)


# ---------------------------------------------------------------- planners

def sealed_goal_problem() -> PlanningProblem:
    """A room whose goal sits inside a closed box shell (no path exists, whatever the planner)."""
    shell = []
    lo, hi, t = np.array([1.4, 1.4, 0.4]), np.array([2.6, 2.6, 1.6]), 0.1
    for a in range(3):
        for side in (0, 1):
            b_lo, b_hi = lo.copy(), hi.copy()
            if side == 0:
                b_hi[a] = lo[a] + t
            else:
                b_lo[a] = hi[a] - t
            shell.append({"extents": [b_lo[0], b_hi[0], b_lo[1], b_hi[1], b_lo[2], b_hi[2]]})
    w = World.from_dict({"bounds": {"extents": [0, 4, 0, 4, 0, 2]}, "blocks": shell}, name="sealed-goal")
    return PlanningProblem.from_world(w, start=[0.3, 0.3, 1.0], goal=[2.0, 2.0, 1.0], resolution=0.1, margin=0.05)


def _planner_problems() -> dict[str, PlanningProblem]:
    out = {name: PlanningProblem.from_world(load_world(name)) for name in ("maze1", "maze2", "window")}
    room = World.from_dict({"bounds": {"extents": [0, 3, 0, 3, 0, 1.5]},
                            "blocks": [{"extents": [1.2, 1.8, 0.0, 2.2, 0.0, 1.5]}]}, name="room")
    out["room"] = PlanningProblem.from_world(room, start=[0.4, 0.5, 0.7], goal=[2.6, 0.5, 0.8], resolution=0.1,
                                             margin=0.1)
    return out


def check_planner(planner: Any, params: dict[str, Any] | None = None, time_limit_s: float = 1.0) -> None:
    """Run the planner properties on ``planner`` (a class or a registered name) created with ``params``.

    Args:
        planner: the planner class, or its registered name.
        params: constructor parameters (default: the planner's defaults).
        time_limit_s: time limit given to each query, s.
    Raises:
        PropertyViolation: the first property broken.
    """
    cls = _plugin_class(plugin.PLANNERS, planner)
    name = cls.spec.name
    params = dict(params or {})
    caps = cls.spec.capabilities
    for case, prob in _planner_problems().items():
        who = f"planner {name} on {case}"
        r = _make(cls, params).solve(prob, time_limit=time_limit_s)
        _check(r.status is PlanStatus.SOLVED, who, f"must solve this open query, got {r.status.value}: {r.message}")
        _check(np.array_equal(r.path[0], prob.start) and np.array_equal(r.path[-1], prob.goal), who,
               "the path must start exactly at the start and end exactly at the goal")
        _check(not prob.grid.segments_in_collision(r.path[:-1], r.path[1:]).any(), who,
               "every segment of the path must be free of the obstacles inflated by the margin (exact test)")
        _check(math.isclose(r.path_length_m, float(np.linalg.norm(np.diff(r.path, axis=0), axis=1).sum()),
                            rel_tol=1e-9), who, "path_length_m must be the length of the path")
        _check(r.waypoints is None, who, "a planner returns the dense path; pruning is the pipeline's next stage")
        pruned = r.pruned(prob.grid)
        _check(not prob.grid.segments_in_collision(pruned.waypoints[:-1], pruned.waypoints[1:]).any(), who,
               "its pruned waypoints must be joined by free segments")
    sealed = sealed_goal_problem()
    who = f"planner {name} on a sealed goal"
    t0 = time.perf_counter()
    try:
        r = _make(cls, params).solve(sealed, time_limit=min(time_limit_s, 0.5))
    except QuadoptError as exc:
        raise PropertyViolation(f"{who}: no path must be a status, not {type(exc).__name__}: {exc}") from None
    _check(r.status is PlanStatus.NO_PATH, who, f"must report no_path, got {r.status.value}")
    _check(r.path.shape == (0, 3), who, "an unsolved result has an empty (0, 3) path")
    _check(time.perf_counter() - t0 <= min(time_limit_s, 0.5) + TIME_LIMIT_SLACK_S, who,
           "the time limit must be honoured")
    prob = _planner_problems()["maze2"]
    t0 = time.perf_counter()
    _make(cls, params).solve(prob, time_limit=0.05)
    _check(time.perf_counter() - t0 <= 0.05 + TIME_LIMIT_SLACK_S, f"planner {name}",
           "a 0.05 s time limit must be honoured (it may end with no_path)")
    if "anytime" not in caps:
        who = f"planner {name} (determinism)"
        seeded = dict(params)
        if cls.spec.has_param("seed"):
            seeded.setdefault("seed", 7)
        a = _make(cls, seeded).solve(prob, time_limit=time_limit_s)
        b = _make(cls, seeded).solve(prob, time_limit=time_limit_s)
        _check(a.status is b.status and np.array_equal(a.path, b.path), who,
               "the same query with the same seed must give the same path")
    same = PlanningProblem.from_world(prob.world, start=prob.start, goal=prob.start)
    r = _make(cls, params).solve(same, time_limit=time_limit_s)
    _check(r.status is PlanStatus.SOLVED and np.allclose(r.path[[0, -1]], prob.start), f"planner {name}",
           "start equal to goal must be a solved zero-length path")
    try:
        _make(cls, {**params, "no_such_parameter": 1})
    except ParameterError:
        pass
    else:
        raise PropertyViolation(f"planner {name}: an unknown parameter must raise ParameterError "
                                "(validate with self.spec.bind(params))")


# ---------------------------------------------------------------- generators

def _continuity_order(caps: frozenset[str]) -> int:
    if "continuous-jerk" in caps:
        return 3
    if "continuous-acceleration" in caps:
        return 2
    return 1


def _jump(traj: Trajectory, nu: int) -> float:
    """Largest jump of the nu-th position derivative across an interior breakpoint, m/s^nu."""
    if traj.n_segments < 2:
        return 0.0
    b = traj.breaks[1:-1]
    span = max(traj.duration, 1e-9)
    eps = 1e-9 * span
    left = traj.ppoly(b - eps, nu=nu)[:, :3] if nu <= traj.degree else np.zeros((b.size, 3))
    right = traj.ppoly(b + eps, nu=nu)[:, :3] if nu <= traj.degree else np.zeros((b.size, 3))
    scale = max(1.0, float(np.abs(traj.ppoly(traj.breaks, nu=nu)[:, :3]).max()) if nu <= traj.degree else 1.0)
    return float(np.abs(left - right).max()) / scale


def _passes_in_order(traj: Trajectory, waypoints: np.ndarray, tol: float) -> bool:
    at = traj.ppoly(traj.breaks)[:, :3]
    j = 0
    for w in waypoints:
        hits = np.flatnonzero(np.linalg.norm(at[j:] - w, axis=1) <= tol)
        if hits.size == 0:
            return False
        j += int(hits[0])
    return True


def check_generator(generator: Any, params: dict[str, Any] | None = None) -> None:
    """Run the generator properties on ``generator`` (a class or a registered name) created with ``params``.

    Raises:
        PropertyViolation: the first property broken.
    """
    cls = _plugin_class(plugin.TRAJECTORIES, generator)
    name = cls.spec.name
    params = dict(params or {})
    caps = cls.spec.capabilities
    order = _continuity_order(caps)
    rng = np.random.default_rng(3)
    walk = np.cumsum(np.vstack([[0.0, 0.0, 1.0], rng.normal(0, 0.8, (5, 3))]), axis=0)
    cases = {"random walk": walk, "one segment": np.array([[0.0, 0.0, 1.0], [1.0, 0.5, 1.2]]),
             "right angle": np.array([[0.0, 0.0, 1.0], [2.0, 0.0, 1.0], [2.0, 2.0, 1.0]])}
    for case, w in cases.items():
        who = f"generator {name} on a {case}"
        accel = 2.0
        gen = _make(cls, {**params, "accel": accel})
        r = gen.generate(w)
        _check(r.status is GenerationStatus.SUCCESS and r.trajectory is not None, who,
               f"must succeed without obstacles, got {r.status.value}: {r.message}")
        traj = r.trajectory
        _check(isinstance(traj, Trajectory), who, "must return the one Trajectory type")
        _check(abs(traj.t_start) < 1e-12, who, "must start at t = 0")
        _check(_passes_in_order(traj, w, 1e-6 * max(1.0, float(np.abs(w).max()))), who,
               "must pass every waypoint, in order (at its breakpoints)")
        for nu in range(1, order + 1):
            ends = np.abs(np.vstack([traj(traj.t_start, nu), traj(traj.t_end - 1e-12 * traj.duration, nu)])[:, :3])
            _check(ends.max() < 1e-6 * max(1.0, accel ** nu), who, f"must rest at both ends (derivative {nu})")
        for nu in range(order + 1):
            _check(_jump(traj, nu) < 1e-6, who, f"must be continuous to derivative {order} (jump in {nu})")
        _check(traj.peak_norm(2) <= accel * (1 + ACCEL_TOLERANCE), who,
               f"peak acceleration {traj.peak_norm(2):.4g} m/s^2 must stay under accel = {accel}")
        _check(isinstance(r.feasibility_violations, tuple), who, "feasibility_violations must be a tuple")
        again = _make(cls, {**params, "accel": accel}).generate(w).trajectory
        _check(again is not None and np.array_equal(again.ppoly.c, traj.ppoly.c)
               and np.array_equal(again.breaks, traj.breaks), who, "must be deterministic")
    # the feasibility report tells the truth, on a request far beyond the vehicle's limits
    who = f"generator {name} (feasibility report)"
    fast = _make(cls, {**params, "accel": 30.0}).generate(cases["right angle"])
    if fast.trajectory is not None:
        report = check_feasibility(fast.trajectory, samples_per_piece=64)
        _check(bool(fast.feasibility_violations) == (not report.feasible), who,
               f"violations {list(fast.feasibility_violations)} must be reported exactly when "
               f"quadopt.flatness.check_feasibility finds some ({list(report.violations)})")
    # collision-free with a grid, on a maze
    from quadopt.pipeline import plan
    from quadopt.trajectories.collision import colliding_pieces

    prob = PlanningProblem.from_world(load_world("maze1"))
    wp = plan(prob, "astar").waypoints
    r = _make(cls, params).generate(wp, grid=prob.grid)
    who = f"generator {name} on maze1 with a grid"
    _check(r.status in (GenerationStatus.SUCCESS, GenerationStatus.COLLISION, GenerationStatus.INFEASIBLE), who,
           f"unexpected status {r.status}")
    if r.trajectory is not None:
        _check(colliding_pieces(r.trajectory, prob.grid).size == 0, who,
               "a trajectory returned with a grid must stay outside its inflated obstacles")
    for bad in (np.array([[0.0, 0.0, 1.0]]), np.array([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]])):
        try:
            _make(cls, params).generate(bad)
        except TrajectoryError:
            continue
        raise PropertyViolation(f"generator {name}: malformed waypoints must raise TrajectoryError")
    try:
        _make(cls, {**params, "no_such_parameter": 1})
    except ParameterError:
        pass
    else:
        raise PropertyViolation(f"generator {name}: an unknown parameter must raise ParameterError")


# ---------------------------------------------------------------- controllers

def check_controller(controller: Any, params: dict[str, Any] | None = None) -> None:
    """Run the controller properties on ``controller`` (a class or a registered name) created with ``params``.

    Raises:
        PropertyViolation: the first property broken.
    """
    from quadopt.sim import SimConfig, simulate
    from quadopt.vehicle import crazyflie2

    cls = _plugin_class(plugin.CONTROLLERS, controller)
    name = cls.spec.name
    params = dict(params or {})
    cf = crazyflie2()
    cfg = SimConfig(settle_time_s=0.0)
    f = simulate(hover([0.0, 0.0, 1.0], 3.0), controller=_make(cls, params), config=cfg)
    who = f"controller {name} (hover)"
    _check(f.success, who, f"must hold a hover, got {f.status.value}: {f.message}")
    _check(float(np.abs(f.position - [0.0, 0.0, 1.0]).max()) < 0.01, who, "must hold a hover within 1 cm")
    _check(bool(np.all(np.isfinite(f.thrust_cmd))) and f.thrust_cmd.min() >= 0.0
           and f.thrust_cmd.max() <= cf.max_thrust * (1 + 1e-9), who,
           "commanded thrust must be finite and within [0, the vehicle's maximum]")
    from quadopt.pipeline import generate

    traj = generate(np.array([[0.0, 0.0, 1.0], [2.0, 1.0, 1.3]]), "minsnap", accel=1.0).trajectory
    assert traj is not None  # minimum snap on one free segment, no grid, always succeeds
    a = simulate(traj, controller=_make(cls, params), config=SimConfig(settle_time_s=1.0))
    who = f"controller {name} (line)"
    _check(a.success, who, f"must fly a gentle line, got {a.status.value}: {a.message}")
    _check(float(np.linalg.norm(a.position - a.ref_position, axis=1).max()) < 0.05, who,
           "must track a 2.3 m minimum-snap line at 1 m/s^2 within 5 cm")
    b = simulate(traj, controller=_make(cls, params), config=SimConfig(settle_time_s=1.0))
    _check(np.array_equal(a.position, b.position), f"controller {name}", "two identical flights must be equal")
    _check(len(a.controller_log_names) == (a.controller_log.shape[1] if a.controller_log is not None else 0),
           f"controller {name}", "its log must have one column per log name")
    try:
        _make(cls, {**params, "no_such_parameter": 1})
    except ParameterError:
        pass
    else:
        raise PropertyViolation(f"controller {name}: an unknown parameter must raise ParameterError")
