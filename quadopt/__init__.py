"""quadopt: optimisation-centric quadrotor planning and control for a simulated Crazyflie 2.0.

Data flows one way: world file -> :class:`World` -> occupancy grid -> planner -> dense path ->
pruning -> waypoints -> trajectory generator -> :class:`Trajectory` -> closed-loop simulation
(controller -> onboard attitude loop -> rigid body and rotors; motion capture) -> :class:`Flight`
-> :class:`MissionMetrics`. Planners, trajectory generators and controllers are plugins
(entry-point groups ``quadopt.planners``, ``quadopt.trajectories``, ``quadopt.controllers``).

The Python API (names load on first use, so ``import quadopt`` is cheap)::

    import quadopt
    result = quadopt.fly(quadopt.FlyConfig(world="maze1", trajectory="minsnap"))
    result.metrics.max_position_error_m

or stage by stage: :func:`load_world`, :class:`PlanningProblem`, :func:`plan`, :func:`generate`,
:func:`simulate`, :func:`mission_metrics`; figures from :func:`plot_mission` and the other
``quadopt.flight_plots`` functions (matplotlib ``Figure`` objects; nothing global is changed).
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("quadopt")
except PackageNotFoundError:  # a source tree that is not installed
    __version__ = "0+unknown"

# numba keys a cached kernel by its own file only; clear the cache when any source changed
# (quadopt.kernel_cache), before any kernel loads.
importlib.import_module("quadopt.kernel_cache").ensure_fresh()

#: Public name -> the module that defines it.
_API = {
    "fly": "pipeline", "FlyConfig": "pipeline", "FlyResult": "pipeline", "FlyStatus": "pipeline",
    "plan": "pipeline", "generate": "pipeline", "make_planner": "pipeline", "make_generator": "pipeline",
    "make_controller": "pipeline",
    "simulate": "sim", "simulate_batch": "sim", "SimConfig": "sim", "Flight": "sim", "FlightStatus": "sim",
    "World": "world", "load_world": "world", "shipped_worlds": "world",
    "PlanningProblem": "planning", "PlanResult": "planning", "PlanStatus": "planning",
    "OccupancyGrid": "occupancy",
    "Trajectory": "trajectory",
    "GenerationResult": "generation", "GenerationStatus": "generation", "TimeAllocation": "generation",
    "PruningMethod": "pruning",
    "MissionMetrics": "metrics", "mission_metrics": "metrics", "tracking_errors": "metrics", "step_info": "metrics",
    "FlightState": "dynamics",
    "Command": "control", "Controller": "control",
    "make_plant": "vehicle", "crazyflie2": "vehicle",
    "step_response": "step",
    "plot_mission": "flight_plots", "plot_positions": "flight_plots", "plot_velocities": "flight_plots",
    "plot_attitude": "flight_plots", "plot_body_rates": "flight_plots", "plot_step_response": "flight_plots",
    "plot_plan": "plots", "plot_world": "plots",
    "QuadoptError": "errors",
}

__all__ = ["__version__", *sorted(_API)]


def __getattr__(name: str) -> Any:
    module = _API.get(name)
    if module is None:
        raise AttributeError(f"module 'quadopt' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"quadopt.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    """The public API (:data:`__all__`) and the module's own dunder names, not its imports."""
    return sorted(set(__all__) | {n for n in globals() if n.startswith("__") and n.endswith("__")})
