"""Planner plugins for quadopt, and the contract every planner follows.

Built-in planners: ``astar`` (:mod:`quadopt.planners.grid_astar`, the optimal grid reference) and
OMPL's sampling planners ``ompl-rrtconnect``, ``ompl-rrtstar``, ``ompl-informedrrtstar``,
``ompl-bitstar``, ``ompl-prmstar`` and ``ompl-fmtstar`` (:mod:`quadopt.planners.ompl_planners`).
:mod:`quadopt.planners.python_astar` is the plain-Python twin of ``astar``, a baseline, not a plugin.
The full contract, with a minimal example, is in ``planners/README.md``; in short:

1. **Register** a class under the entry-point group ``quadopt.planners`` of your
   distribution (``[project.entry-points."quadopt.planners"] myplanner = "pkg.mod:MyPlanner"``).
   ``quadopt planners`` lists it and ``quadopt plan --planner myplanner`` uses it; a plugin
   that fails to import is skipped with a warning.
2. **Declare** ``spec: ClassVar[PluginSpec]``: its registered name, one line of description,
   its tunable parameters as :class:`~quadopt.plugin.ParamSpec` (default, range) and its
   capabilities (``"optimal"``, ``"anytime"``, ``"deterministic"``...). The constructor takes
   exactly those parameters as keyword arguments and validates them with ``self.params =
   self.spec.bind(params)``.
3. **Solve** ``solve(problem: PlanningProblem, time_limit: float | None) -> PlanResult``.
   The problem (grid, start, goal) is already validated: start and goal are inside the bounds
   and outside the inflated obstacles. Respect ``time_limit`` (seconds; None: your default).
4. **Return** a :class:`~quadopt.planning.PlanResult` built with :func:`quadopt.planning.solved`
   (or ``no_path``, ``coincident``): the dense ``path`` from exactly ``problem.start`` to exactly
   ``problem.goal``, collision-free under the exact segment test
   ``problem.grid.segments_in_collision`` (obstacles inflated by the margin, no sampling). Fill
   the counters you have (``expansions``, ``graph_vertices``) and time the search in
   ``planning_time_s``, excluding one-time costs such as compilation. Pruning to waypoints is
   the pipeline's next stage (:mod:`quadopt.pruning`), the same for every planner.
5. **Fail softly**: no path found (search exhausted, time out) is ``PlanStatus.NO_PATH`` with a
   message, never an exception; input you cannot use raises a :mod:`quadopt.errors` type
   (``PlanningError``, ``ParameterError``). Log through ``logging.getLogger(__name__)`` with
   messages led by the planner's name; never print.
"""

from quadopt.planning import Planner, PlanningProblem, PlanResult, PlanStatus, coincident, no_path, solved
from quadopt.plugin import ParamSpec, PluginSpec

__all__ = ["Planner", "PlanningProblem", "PlanResult", "PlanStatus", "ParamSpec", "PluginSpec", "solved",
           "no_path", "coincident"]
