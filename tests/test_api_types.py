"""The public API refuses an argument of the wrong type with a typed error naming it (not an
AttributeError from deep inside)."""

from __future__ import annotations

import pytest

import quadopt
from quadopt.errors import ParameterError, PlanningError, PluginError, TrajectoryError, WorldError
from quadopt.pipeline import fly_batch
from quadopt.vehicle import make_plant


@pytest.fixture(scope="module")
def mission():
    world = quadopt.load_world("maze1")
    problem = quadopt.PlanningProblem.from_world(world)
    path = quadopt.plan(problem)
    gen = quadopt.generate(path.waypoints, "bangbang", grid=problem.grid)
    return world, problem, path, gen


CASES = [
    (lambda m: quadopt.fly(None), ParameterError, "fly: config must be a FlyConfig, got NoneType"),
    (lambda m: quadopt.fly("maze1"), ParameterError, "fly: config must be a FlyConfig, got str"),
    (lambda m: fly_batch([quadopt.FlyConfig(), {}]), ParameterError, "got dict"),
    (lambda m: quadopt.simulate(m[3]), ParameterError, "the reference must be a Trajectory, got GenerationResult"),
    (lambda m: quadopt.simulate(m[3].trajectory, plant={"mass_scale": 2}), ParameterError, "plant must be a Plant"),
    (lambda m: quadopt.simulate(m[3].trajectory, controller="se3"), ParameterError, "controller must be a Controller"),
    (lambda m: quadopt.simulate(m[3].trajectory, world="maze1"), ParameterError, "world must be a World"),
    (lambda m: quadopt.simulate(m[3].trajectory, config={"a": 1}), ParameterError, "config must be a SimConfig"),
    (lambda m: quadopt.plan(m[0]), ParameterError, "plan: problem must be a PlanningProblem, got World"),
    (lambda m: quadopt.generate(m[2].waypoints, grid=m[0]), ParameterError, "grid must be an OccupancyGrid"),
    (lambda m: quadopt.generate(print), TrajectoryError, "waypoints must be an (n, 3) array of numbers"),
    (lambda m: quadopt.load_world(123), WorldError, "load_world: world must be a str or Path, got int"),
    (lambda m: quadopt.plan(m[1], pruning="bogus"), ParameterError, "plan: pruning must be one of"),
    (lambda m: m[2].pruned(m[1].grid, "bogus"), PlanningError, "pruning: method must be one of"),
    (lambda m: quadopt.plan(m[1], time_limit_s="1"), ParameterError, "plan: time_limit_s must be a number"),
    (lambda m: quadopt.plan(m[1], planner=[]), PluginError, "a planner is named by a string, got list"),
    (lambda m: quadopt.generate(m[2].waypoints, generator=None), PluginError, "named by a string, got NoneType"),
    (lambda m: quadopt.PlanningProblem.from_world(m[0], start="1,1,1"), PlanningError, "start must be numbers"),
    (lambda m: quadopt.PlanningProblem.from_world(m[0], margin=[]), ParameterError, "margin must be one number"),
    (lambda m: quadopt.PlanningProblem.from_world(m[0], resolution="a"), ParameterError, "resolution must be numbers"),
    (lambda m: quadopt.FlyConfig(preroll_s=None), ParameterError, "preroll_s must be a number"),
    (lambda m: quadopt.FlyConfig(start="x"), ParameterError, "start must be three finite numbers"),
    (lambda m: make_plant("crazyflie"), ParameterError, "make_plant: model must be a VehicleParams, got str"),
    (lambda m: quadopt.SimConfig(max_speed="x"), ParameterError, "sim: max_speed must be a number"),
    (lambda m: m[0].clearance([1.0, 2.0]), ParameterError, "points must have shape (..., 3)"),
    (lambda m: quadopt.World.empty("x"), WorldError, "extents must be numbers"),
    (lambda m: quadopt.step_response(size="1"), ParameterError, "step: size must be a number"),
    (lambda m: quadopt.simulate_batch(None), ParameterError, "the references must be a sequence of Trajectory"),
    # from an outside review: bare AttributeError, ValueError, OSError or silent nonsense before
    (lambda m: _plots().plot_positions(None), ParameterError, "plot_positions: flight must be a Flight"),
    (lambda m: _plots().plot_body_rates("f"), ParameterError, "plot_body_rates: flight must be a Flight"),
    (lambda m: _plots().plot_mission(None), ParameterError, "plot_mission: result must be a FlyResult"),
    (lambda m: _plots().plot_step_response(None), ParameterError, "plot_step_response: resp must be a StepResponse"),
    (lambda m: _plot_plan()(m[0], None), ParameterError, "plot_plan: result must be a PlanResult"),
    (lambda m: _metrics().mission_metrics(None, None, None, m[0], m[0].goal, 0.15), ParameterError,
     "mission_metrics: plan must be a PlanResult"),
    (lambda m: _metrics().mission_metrics(m[2], m[3], None, m[0], m[0].goal, -1.0), ParameterError,
     "goal_tolerance_m must be a positive distance"),
    (lambda m: _metrics().tracking_errors("a", "b"), ParameterError, "tracking_errors: position must be numbers"),
    (lambda m: _metrics().step_info("a", "b", 1.0), ParameterError, "step_info: t must be numbers"),
    (lambda m: m[3].trajectory.position(1.0, nu=-1), TrajectoryError, "derivative order must be a whole number >= 0"),
    (lambda m: m[3].trajectory.position(1.0, nu=1.5), TrajectoryError, "got 1.5"),
    (lambda m: m[3].trajectory.yaw(1.0, nu=-1), TrajectoryError, "derivative order must be a whole number"),
    (lambda m: m[3].trajectory.peak_norm(-1), TrajectoryError, "derivative order must be a whole number >= 1"),
    (lambda m: m[3].trajectory.position(None), TrajectoryError, "t must be numbers, got NoneType"),
    (lambda m: m[3].trajectory.position(float("nan")), TrajectoryError, "the times t must be numbers of seconds"),
    (lambda m: m[3].trajectory.position(__import__("numpy").array(["1"])), TrajectoryError, "t must be numbers"),
    (lambda m: m[3].trajectory.sample("a"), TrajectoryError, "t must be numbers, got str"),
    (lambda m: m[3].trajectory.time_scaled("a"), TrajectoryError, "time scale factor must be a number"),
    (lambda m: m[0].with_query(start="abc"), WorldError, "with_query: start must be numbers"),
    (lambda m: m[0].in_collision([float("nan"), 1.0, 1.0]), ParameterError, "every point must be three finite"),
    (lambda m: quadopt.load_world("a" * 300), WorldError, "cannot be a world file (File name too long)"),
    (lambda m: quadopt.PlanningProblem.from_world(m[0], resolution=True), ParameterError, "got True"),
    (lambda m: quadopt.simulate(m[3].trajectory, duration=float("nan")), ParameterError,
     "duration must be positive and finite"),
]


def _plots():
    import quadopt.flight_plots

    return quadopt.flight_plots


def _plot_plan():
    from quadopt.plots import plot_plan

    return plot_plan


def _metrics():
    import quadopt.metrics

    return quadopt.metrics


@pytest.mark.parametrize("call, error, words", CASES)
def test_wrong_argument_types_are_named(mission, call, error, words) -> None:
    with pytest.raises(error) as exc:
        call(mission)
    assert words in str(exc.value)


def test_a_planning_problem_takes_a_world_name_too() -> None:
    by_name = quadopt.PlanningProblem.from_world("maze1")
    by_world = quadopt.PlanningProblem.from_world(quadopt.load_world("maze1"))
    assert (by_name.start == by_world.start).all() and (by_name.grid.occupied == by_world.grid.occupied).all()


def test_numpy_scalars_are_numbers_in_a_config() -> None:
    import numpy as np
    c = quadopt.FlyConfig(accel=np.int64(2), margin=np.float32(0.25), preroll_s=np.int32(1))
    assert (c.accel, c.margin, c.preroll_s) == (2.0, 0.25, 1.0) and type(c.accel) is float
    for bad in (True, np.bool_(True), "2", [2.0]):
        with pytest.raises(ParameterError, match="accel must be a number"):
            quadopt.FlyConfig(accel=bad)


def test_a_mission_whose_start_is_its_goal_is_refused_as_such(capsys) -> None:
    from quadopt.cli import main
    from quadopt.errors import PlanningError
    with pytest.raises(PlanningError, match=r"start and goal coincide at \[0.6, 0.6, 1.0\]"):
        quadopt.fly(quadopt.FlyConfig(start=(0.6, 0.6, 1.0), goal=(0.6, 0.6, 1.0)))
    assert main(["fly", "--start", "0.6", "0.6", "1", "--goal", "0.6", "0.6", "1"]) == 2
    assert "nothing to fly" in capsys.readouterr().err


def test_numpy_bools_are_yes_or_no_in_plugin_parameters() -> None:
    import numpy as np
    assert quadopt.make_controller("se3", feedforward=np.bool_(True)).params.feedforward is True
    with pytest.raises(ParameterError, match="kp_z must be a number"):
        quadopt.make_controller("se3", kp_z=np.bool_(True))


def test_dir_of_the_package_is_its_public_api() -> None:
    public = [n for n in dir(quadopt) if not n.startswith("_")]
    assert public and set(public) == set(quadopt.__all__) - {"__version__"}  # no Any, importlib, ...


def test_complex_numbers_are_not_positions() -> None:
    """A cast to float would drop the imaginary part with a mere warning: refused, as text is."""
    import numpy as np

    from quadopt.errors import as_floats

    with pytest.raises(TrajectoryError, match="waypoints must be an"):
        quadopt.generate(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0j]]))
    with pytest.raises(ParameterError, match="x must be numbers"):
        as_floats([1.0, 2j], "x")
    assert as_floats([1, 2.5], "x").tolist() == [1.0, 2.5]


def test_numbers_numpy_gives_are_still_taken(mission) -> None:
    """What the checks must not refuse: a whole float or a 0-d array as a derivative order, 0-d
    arrays as numbers, and times beyond the ends (the trajectory holds its end values there)."""
    import numpy as np

    from quadopt.metrics import step_info

    tr = mission[3].trajectory
    assert np.array_equal(tr(0.5, 2.0), tr(0.5, 2)) and np.array_equal(tr(0.5, np.array(2)), tr(0.5, 2))
    assert np.array_equal(tr(0.5, np.int64(1)), tr(0.5, 1))
    assert tr.time_scaled(np.array(2.0)).duration == pytest.approx(2 * tr.duration)
    assert np.array_equal(tr.position(np.inf), tr.position(tr.t_end)) and not tr(-np.inf, 1).any()
    t = np.linspace(0.0, 3.0, 301)
    assert step_info(t, 1 - np.exp(-3 * t), np.array(1.0)) == step_info(t, 1 - np.exp(-3 * t), 1.0)
