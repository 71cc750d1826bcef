"""OMPL's sampling planners (ompl 2.x Python bindings) as quadopt planner plugins.

Every planner plans in ``RealVectorStateSpace(3)`` over the grid's free bounds
(``grid.free_lower .. grid.free_upper``). A state is valid when the exact point test finds it
outside every inflated obstacle, and a motion when the exact segment test does
(:mod:`quadopt.planners._exact_kernel`, the same tests as the occupancy grid's): OMPL's default
discrete motion checking at a resolution would let segments clip obstacle corners.

The objective is the path length. RRT-Connect returns its first solution; the asymptotically
optimal planners (RRT*, Informed RRT*, BIT*, PRM*) improve theirs until the time limit; FMT*
stops when its batch of samples is processed. The solution may be shortened with OMPL's
``PathSimplifier``; that (simplified) path is the dense path of the result, pruned like every
planner's by :func:`quadopt.planners.pruning.prune`.

OMPL's console output is off unless this module's logger is enabled for DEBUG. The random
seed is OMPL's global seed (``ompl.util.RNG.setSeed``), set before each query: OMPL ignores a
seed of 0, so ``seed`` maps to OMPL seed ``seed + 1``.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from typing import Any, ClassVar

import numpy as np

from quadopt.errors import PlanningError
from quadopt.planners._exact_kernel import point_free, segment_free
from quadopt.planning import PlanningProblem, PlanResult, coincident, no_path, solved
from quadopt.plugin import ParamSpec, PluginSpec

__all__ = ["OMPLPlanner", "RRTConnect", "RRTstar", "InformedRRTstar", "BITstar", "PRMstar", "FMTstar"]

logger = logging.getLogger(__name__)

#: Default time limit, s.
DEFAULT_TIME_LIMIT_S = 1.0
#: Longest time limit handed to OMPL, s (about 30 years): OMPL converts the limit to a
#: ``std::chrono`` duration, which overflows for inf or 1e300 and then times out at once.
_MAX_OMPL_TIME_S = 1e9

_COMMON = (
    ParamSpec("seed", 0, low=0, high=2**31 - 2, description="random seed (OMPL seed = seed + 1)"),
    ParamSpec("simplify", True, description="shorten the solution with OMPL's PathSimplifier"),
    ParamSpec("simplify_time", 0.1, low=0.0, high=60.0,
              description="time budget of the path simplification, s"),
)
_RANGE = ParamSpec("range", 0.0, low=0.0, high=100.0,
                   description="longest motion added to the tree, m (0: OMPL's default, 20% of the extent)")
# RRT* and Informed RRT* extend by whole motions: with OMPL's default range (20% of the extent,
# 5.5 m in the 20 m office) most extensions end in a wall, and at 0.5 s RRT* solved the office
# for 5 of 8 seeds; with 1.5 m for 8 of 8, with the same lengths on the small worlds.
_RANGE_STAR = dataclasses.replace(_RANGE, default=1.5)
_GOAL_BIAS = ParamSpec("goal_bias", 0.05, low=0.0, high=1.0, description="probability of sampling the goal")
_REWIRE = ParamSpec("rewire_factor", 1.1, low=1.0, high=10.0,
                    description="multiple of the minimal asymptotically optimal rewiring radius")


class _Checker:
    """Exact validity and motion tests on one grid, as plain callables for OMPL."""

    def __init__(self, problem: PlanningProblem):
        g = problem.grid
        self.lo = np.ascontiguousarray(g.inflated_lower, dtype=float).copy()
        self.hi = np.ascontiguousarray(g.inflated_upper, dtype=float).copy()
        self.flo = np.array(g.free_lower, dtype=float)
        self.fhi = np.array(g.free_upper, dtype=float)
        self.motions = 0

    def state_valid(self, s: Any) -> bool:
        return bool(point_free(s[0], s[1], s[2], self.lo, self.hi, self.flo, self.fhi))

    def motion_valid(self, s1: Any, s2: Any) -> bool:
        self.motions += 1
        return bool(segment_free(s1[0], s1[1], s1[2], s2[0], s2[1], s2[2],
                                 self.lo, self.hi, self.flo, self.fhi))


def _ompl_modules() -> tuple[Any, Any, Any]:
    import ompl.base as ob
    import ompl.geometric as og
    import ompl.util as ou

    return ob, og, ou


class OMPLPlanner:
    """Base of the OMPL planner plugins: builds the space, the exact checkers and the query.

    Subclasses set ``spec``, ``_algorithm`` (the ``ompl.geometric`` class name) and
    ``_setters`` (parameter name -> OMPL setter name).

    Args:
        **params: the parameters of ``spec``: ``seed`` (the same seed gives the same path for the
            planners that stop at a solution), ``simplify`` (shorten the solution with
            ``og.PathSimplifier``), ``simplify_time`` (its budget, s) and the planner's own.
    """

    spec: ClassVar[PluginSpec]
    _algorithm: ClassVar[str]
    _setters: ClassVar[dict[str, str]] = {}
    #: Whether to count the graph's vertices with ``PlannerData`` after the query.
    _planner_data: ClassVar[bool] = True

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)

    def solve(self, problem: PlanningProblem, time_limit: float | None = None) -> PlanResult:
        """Plan from ``problem.start`` to ``problem.goal`` within ``time_limit`` s (default 1 s).

        No exact solution in time is ``no_path``.

        Raises:
            PlanningError: the time limit is not positive, or the free space is flat on an axis.
        """
        t_lim = DEFAULT_TIME_LIMIT_S if time_limit is None else float(time_limit)
        if not t_lim > 0:
            raise PlanningError(f"{self.spec.name}: time_limit must be > 0 s, got {time_limit!r}")
        grid = problem.grid
        if np.any(grid.free_upper <= grid.free_lower):
            raise PlanningError(f"{self.spec.name}: the free bounds {grid.free_lower.tolist()} .. "
                                f"{grid.free_upper.tolist()} have no volume")
        ob, og, ou = _ompl_modules()
        ou.setLogLevel(ou.LogLevel.LOG_DEBUG if logger.isEnabledFor(logging.DEBUG) else ou.LogLevel.LOG_NONE)
        ou.RNG.setSeed(self.params.seed + 1)
        checker = _Checker(problem)
        checker.motion_valid(problem.start, problem.goal)  # compile or load the kernels off the clock
        checker.motions = 0

        t0 = time.perf_counter()
        same = coincident(problem, self.spec.name, grid_search=False)  # Informed RRT* would throw
        if same is not None:
            return same
        space = ob.RealVectorStateSpace(3)
        bounds = ob.RealVectorBounds(3)
        for a in range(3):
            bounds.setLow(a, float(grid.free_lower[a]))
            bounds.setHigh(a, float(grid.free_upper[a]))
        space.setBounds(bounds)
        si = ob.SpaceInformation(space)
        si.setStateValidityChecker(checker.state_valid)

        class _ExactMotion(ob.MotionValidator):
            # OMPL's bindings expose checkMotion(s1, s2) only; none of these planners calls the
            # overload with a last valid state, which *args would receive
            def checkMotion(self, s1: Any, s2: Any, *args: Any) -> bool:  # noqa: N802 (OMPL's name)
                return checker.motion_valid(s1, s2)

        si.setup()
        # Python objects owned by OMPL's C++ objects outlive the query whenever a C++ object
        # leaks (BIT*'s planner data keeps its SpaceInformation), and nanobind reports them at
        # exit. So the exact validator is built on a throwaway SpaceInformation (nanobind keeps
        # a constructor's argument alive with the object; OMPL uses it only in the default
        # methods we override) and is swapped back for OMPL's own once the query is done.
        default_validator = si.getMotionValidator()
        validator = _ExactMotion(ob.SpaceInformation(space))
        si.setMotionValidator(validator)
        pdef = planner = None
        path, vertices, status_text = None, None, ""
        try:
            si.setup()
            start, goal = space.allocState(), space.allocState()
            for a in range(3):
                start[a] = float(problem.start[a])
                goal[a] = float(problem.goal[a])
            pdef = ob.ProblemDefinition(si)
            pdef.setStartAndGoalStates(start, goal)
            objective = ob.PathLengthOptimizationObjective(si)
            pdef.setOptimizationObjective(objective)
            planner = getattr(og, self._algorithm)(si)
            for name, setter in self._setters.items():
                getattr(planner, setter)(self.params[name])
            planner.setProblemDefinition(pdef)
            planner.setup()
            try:
                status_text = str(planner.solve(min(t_lim, _MAX_OMPL_TIME_S)))
            except RuntimeError as exc:  # OMPL's C++ exceptions (ompl::Exception)
                raise PlanningError(f"{self.spec.name}: OMPL failed: {exc}") from None
            if pdef.hasExactSolution():
                sol = pdef.getSolutionPath()
                if self.params.simplify:
                    og.PathSimplifier(si, pdef.getGoal(), objective).simplify(sol, self.params.simplify_time)
                path = np.array([[sol.getState(i)[a] for a in range(3)] for i in range(sol.getStateCount())])
                del sol
            elapsed = time.perf_counter() - t0
            if hasattr(planner, "milestoneCount"):  # PRM*: its roadmap's size, without copying it
                vertices = int(planner.milestoneCount())
            elif self._planner_data:
                data = ob.PlannerData(si)
                planner.getPlannerData(data)
                vertices = int(data.numVertices())
                del data
        finally:
            # drop OMPL's objects now, so none outlives the query (nanobind reports leaks at exit)
            if planner is not None:
                planner.clear()
            if pdef is not None:
                pdef.clearSolutionPaths()
            si.setMotionValidator(default_validator)
            del planner, pdef, validator, default_validator, si, space, bounds

        name = self.spec.name
        if path is None:
            msg = (f"{name}: no exact solution within {t_lim:g} s (OMPL: {status_text}; "
                   f"{checker.motions} motions checked)")
            logger.info(msg)
            return no_path(name, elapsed, msg, graph_vertices=vertices)
        path[0], path[-1] = problem.start, problem.goal  # OMPL's goal tolerance is machine epsilon
        msg = f"{name}: solved in {elapsed:.3f} s, {checker.motions} motions checked"
        logger.info(msg)
        return solved(name, path, elapsed, msg, graph_vertices=vertices)


def _spec(name: str, description: str, extra: tuple[ParamSpec, ...], capabilities: set[str]) -> PluginSpec:
    return PluginSpec(name=name, description=description, params=_COMMON + extra,
                      capabilities=frozenset(capabilities | {"sampling", "seeded", "time-limited"}))


class RRTConnect(OMPLPlanner):
    """OMPL RRT-Connect: two trees grown towards each other; stops at the first solution."""

    spec = _spec("ompl-rrtconnect", "OMPL RRT-Connect (first solution, bidirectional trees)",
                 (_RANGE,), {"probabilistically-complete"})
    _algorithm = "RRTConnect"
    _setters = {"range": "setRange"}


class RRTstar(OMPLPlanner):
    """OMPL RRT*: asymptotically optimal tree with rewiring; runs for the whole time limit."""

    spec = _spec("ompl-rrtstar", "OMPL RRT* (asymptotically optimal, anytime)",
                 (_RANGE_STAR, _GOAL_BIAS, _REWIRE), {"asymptotically-optimal", "anytime"})
    _algorithm = "RRTstar"
    _setters = {"range": "setRange", "goal_bias": "setGoalBias", "rewire_factor": "setRewireFactor"}


class InformedRRTstar(OMPLPlanner):
    """OMPL Informed RRT*: RRT* sampling the ellipsoid that can improve the solution."""

    spec = _spec("ompl-informedrrtstar", "OMPL Informed RRT* (asymptotically optimal, anytime)",
                 (_RANGE_STAR, _GOAL_BIAS, _REWIRE), {"asymptotically-optimal", "anytime"})
    _algorithm = "InformedRRTstar"
    _setters = {"range": "setRange", "goal_bias": "setGoalBias", "rewire_factor": "setRewireFactor"}


class BITstar(OMPLPlanner):
    """OMPL BIT*: batches of informed samples searched in order of estimated cost."""

    spec = _spec("ompl-bitstar", "OMPL BIT* (batch informed trees, asymptotically optimal, anytime)",
                 (ParamSpec("samples_per_batch", 100, low=1, high=100_000,
                            description="samples per batch (a batch is drawn whole before the time limit is "
                                        "checked: 1,000,000 overran a 1 s limit by 6 s)"), _REWIRE),
                 {"asymptotically-optimal", "anytime"})
    _algorithm = "BITstar"
    _setters = {"samples_per_batch": "setSamplesPerBatch", "rewire_factor": "setRewireFactor"}
    # BIT*'s getPlannerData keeps its SpaceInformation alive for good (OMPL 2.0.1 bindings), so
    # its Python objects would be reported as leaked at exit: graph_vertices stays None.
    _planner_data = False


class PRMstar(OMPLPlanner):
    """OMPL PRM*: a roadmap with the asymptotically optimal connection radius."""

    spec = _spec("ompl-prmstar", "OMPL PRM* (roadmap, asymptotically optimal, anytime)", (),
                 {"asymptotically-optimal", "anytime", "multi-query"})
    _algorithm = "PRMstar"
    _setters = {}


class FMTstar(OMPLPlanner):
    """OMPL FMT*: one batch of samples explored by a lazy dynamic-programming wavefront."""

    spec = _spec("ompl-fmtstar", "OMPL FMT* (fast marching tree over one batch of samples)",
                 (ParamSpec("num_samples", 1000, low=10, high=50_000,
                            description="samples in the batch (FMT* draws and connects all of them before it checks "
                                        "the time limit, which it cannot stop: 50,000 take about 3 s on maze1, "
                                        "200,000 minutes)"),
                  ParamSpec("radius_multiplier", 1.1, low=0.1, high=100.0,
                            description="multiple of the connection radius")),
                 {"asymptotically-optimal"})
    _algorithm = "FMT"
    _setters = {"num_samples": "setNumSamples", "radius_multiplier": "setRadiusMultiplier"}
