"""Trajectory generators: the plugins of the entry-point group ``quadopt.trajectories``.

Built-in: ``bangbang`` (:mod:`quadopt.trajectories.bangbang`, the report's baseline), ``minsnap`` and
``minjerk`` (:mod:`quadopt.trajectories.min_snap_qp`), ``timeopt`` (:mod:`quadopt.trajectories.timeopt`,
CasADi/IPOPT time-optimal inside minimum snap's corridors). ``quadopt trajectories`` lists what is
installed.

The generator contract (:class:`quadopt.generation.TrajectoryGenerator`)
-------------------------------------------------------------------------

A generator is a class registered in ``pyproject.toml``::

    [project.entry-points."quadopt.trajectories"]
    mygen = "mypackage.mymodule:MyGenerator"

1. It carries ``spec: ClassVar[quadopt.plugin.PluginSpec]``: name, one-line description,
   capabilities, and every tunable parameter as a ``ParamSpec`` with its default, range or
   choices and a description with units, so studies can sweep it unseen.
2. Its constructor takes those parameters as keywords only, validates them (raise
   :class:`quadopt.errors.ParameterError` naming the parameter and the value) and refuses
   incompatible options there. ``quadopt.plugin.create(TRAJECTORIES, name, **params)``
   validates against the spec first. Every generator accepts:

   - ``accel``: m/s^2: the nominal acceleration (bang-bang; default 1.5, the report's), the
     acceleration limit of the time allocation (minimum snap and jerk; default 1.5) or an
     optional extra bound besides the flatness limits (timeopt; default none);
   - ``times``: ``"heuristic"`` or ``"optimised"``, the time allocation (a generator with a
     fixed timing declares only the choices it supports).

3. ``generate(waypoints, grid=None, yaw=0.0) -> GenerationResult``: waypoints (n, 3) in m
   (validate with :func:`quadopt.generation.check_waypoints`), an optional
   :class:`~quadopt.occupancy.OccupancyGrid` and a constant yaw in rad. It returns the one
   :class:`~quadopt.trajectory.Trajectory` type (a piecewise polynomial of x, y, z, yaw in
   time, starting at t = 0, at rest at both ends), passing every waypoint in order.
4. With a grid, the trajectory must stay outside the inflated obstacles and inside the
   shrunk bounds, verified with the grid's exact tests before returning
   (:mod:`quadopt.trajectories.collision`); if it cannot, the status is ``COLLISION``.
5. Expected failures are statuses (``INFEASIBLE``, ``COLLISION``) with a message, never
   exceptions; bad input raises :class:`quadopt.errors.TrajectoryError`. Work is bounded
   (iterations, repairs, wall time): a generator never hangs.
6. ``generation_time_s`` excludes imports and one-time compilation; flatness-limit
   violations (:mod:`quadopt.flatness`) go to ``feasibility_violations``, and a stretch
   applied to remove them to ``time_scale``.
7. No printing; log through ``logging.getLogger(__name__)`` with messages led by the
   generator's name. Generators import :mod:`quadopt`; :mod:`quadopt` never imports them.

Crazyflie export of any generator's result: :mod:`quadopt.crazyflie`.
"""
