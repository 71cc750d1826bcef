"""quadopt: optimisation-centric quadrotor planning and control for a simulated Crazyflie 2.0.

Data flows one way: world file -> :class:`~quadopt.world.World` -> occupancy grid ->
planner -> pruned waypoints -> trajectory generator -> :class:`~quadopt.trajectory.Trajectory`
-> closed-loop simulation under the lab report's geometric controller -> flight log -> metrics.
Planners and trajectory generators are plugins (entry-point groups ``quadopt.planners`` and
``quadopt.trajectories``); :func:`quadopt.pipeline.fly` runs the whole mission.
"""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("quadopt")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"

__all__ = ["__version__"]
