"""Controllers as components: se3 through the plugin path flies as before, the compiled and Python
paths agree, the adaptive controller removes the mass-error offset, failures are statuses."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pytest

from quadopt import plugin
from quadopt.control import CMD_SIZE, Command, CommandMode, ControlSetup
from quadopt.controllers.adaptive import SE3Adaptive
from quadopt.controllers.se3 import SE3
from quadopt.dynamics import FlightState
from quadopt.errors import ControllerError, ParameterError
from quadopt.pipeline import FlyConfig, FlyStatus, fly, make_controller
from quadopt.plugin import PluginSpec
from quadopt.sim import FlightStatus, SimConfig, simulate
from quadopt.step import step_response
from quadopt.trajectory import hover, line
from quadopt.vehicle import crazyflie2, make_plant

CF = crazyflie2()
REFERENCE = json.loads((Path(__file__).parent / "data" / "se3_reference_flights.json").read_text())
#: The hardware-like plant of the report reproduction (studies/hardware.py).
HW = dict(mass_scale=1.13, mocap_noise_m=0.001, mocap_latency_s=0.02, motor_time_constant=0.05)


def test_registered_and_listed():
    assert {"se3", "se3-adaptive"} <= set(plugin.names(plugin.CONTROLLERS))
    spec = plugin.load(plugin.CONTROLLERS, "se3").spec
    assert spec.defaults() == {"kp_xy": 5.0, "kp_z": 11.0, "damping": 1.0, "feedforward": False}
    with pytest.raises(ParameterError, match="unknown parameter"):
        make_controller("se3", gain=1.0)
    with pytest.raises(ParameterError, match="initial_mass_ratio"):
        make_controller("se3-adaptive", initial_mass_ratio=3.0)


def test_se3_flies_as_before_the_plugin_redesign():
    """The simulator built from the se3 component gives the flights of the kernel that called the
    controller directly (tests/data, recorded before the redesign), to 1e-9 m."""
    ref = REFERENCE["cases"]["maze1_minsnap_nominal"]
    f = fly(FlyConfig(world="maze1", trajectory="minsnap")).flight
    assert f.t.size == ref["n_ticks"]
    idx = np.array(ref["index"])
    np.testing.assert_allclose(f.position[idx], ref["position"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(f.thrust_cmd[idx], ref["thrust_cmd"], atol=1e-9, rtol=0)


def test_se3_with_feedforward_flies_as_the_flag_did():
    """feedforward=true of se3 flies what the former --feedforward flag flew: the recorded trajectory flown again
    gives the recorded flight to 1e-9 m."""
    from quadopt.trajectory import Trajectory
    from quadopt.world import load_world

    ref = REFERENCE["cases"]["maze1_minsnap_feedforward"]
    tr = ref["trajectory"]
    traj = Trajectory.from_local_coefficients(tr["durations"], tr["coefficients"])
    f = simulate(traj, controller=SE3(feedforward=True), config=SimConfig(settle_time_s=2.0),
                 world=load_world("maze1"), seed=0)
    assert f.t.size == ref["n_ticks"]
    np.testing.assert_allclose(f.position[ref["index"]], ref["position"], atol=1e-9, rtol=0)
    np.testing.assert_allclose(f.thrust_cmd[ref["index"]], ref["thrust_cmd"], atol=1e-9, rtol=0)


def test_se3_on_a_noisy_delayed_plant_flies_as_before():
    from quadopt.pipeline import generate, plan
    from quadopt.planning import PlanningProblem
    from quadopt.world import load_world

    ref = REFERENCE["cases"]["maze2_bangbang_hardware"]
    w = load_world("maze2")
    prob = PlanningProblem.from_world(w)
    traj = generate(plan(prob, "astar").waypoints, "bangbang", grid=prob.grid).trajectory
    f = simulate(traj, plant=make_plant(**HW), config=SimConfig(settle_time_s=2.0), world=w, seed=3)
    assert f.t.size == ref["n_ticks"]
    np.testing.assert_allclose(f.position[ref["index"]], ref["position"], atol=1e-9, rtol=0)


class _PythonPath:
    """Wraps a compiled controller so the simulator takes its Python path (same law, called from Python)."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.spec = inner.spec
        self.params = inner.params
        self.log_names = inner.log_names
        self.commands_body_rates = inner.commands_body_rates

    def compiled(self, setup: ControlSetup) -> None:
        return None

    def start(self, setup: ControlSetup, reference: np.ndarray) -> None:
        self.inner.start(setup, reference)

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        return self.inner.step(k, t, state)


@pytest.mark.parametrize("make", [lambda: SE3(feedforward=True), lambda: SE3Adaptive()], ids=["se3", "adaptive"])
def test_compiled_and_python_paths_fly_the_same(make):
    traj = line([0, 0, 1], [2, 1, 1.5], 3.0)
    plant = make_plant(mass_scale=1.1, mocap_noise_m=0.002, mocap_latency_s=0.01)
    a = simulate(traj, plant=plant, controller=make(), seed=4)
    b = simulate(traj, plant=plant, controller=_PythonPath(make()), seed=4)
    assert a.success and b.success
    np.testing.assert_allclose(a.position, b.position, atol=1e-12, rtol=0)
    np.testing.assert_allclose(a.controller_log, b.controller_log, atol=1e-15, rtol=0)
    assert a.controller_step_time_s is None and b.controller_step_time_s.shape == b.t.shape


def _hover(plant: Any, controller: Any, duration: float = 12.0, seed: int = 1):
    return simulate(hover([0, 0, 1], duration), plant=plant, controller=controller,
                    config=SimConfig(settle_time_s=0.0), seed=seed)


@pytest.mark.parametrize("mass_scale", [1.0, 1.13, 0.9])
def test_mass_estimate_converges_to_the_true_mass(mass_scale):
    f = _hover(make_plant(mass_scale=mass_scale), SE3Adaptive())
    m = f.controller_series("mass_estimate_kg")
    assert m[0] == pytest.approx(CF.mass, rel=0.01)  # starts at the model's mass
    assert m[-1] == pytest.approx(mass_scale * CF.mass, rel=0.01)
    assert np.abs(m[f.t > 8.0] / (mass_scale * CF.mass) - 1).max() < 0.01


def test_adaptive_removes_the_reports_altitude_offset():
    """On the hardware-like plant se3 hovers g (m_p/m_m - 1)/Kp_z = 0.116 m low; se3-adaptive under
    5 mm within 5 s, with the report's y step still under 5 % overshoot."""
    plant = make_plant(**HW)
    expected = CF.gravity * 0.13 / SE3().params.kp_z
    se3 = _hover(plant, SE3())
    ada = _hover(plant, SE3Adaptive())
    late = lambda f: 1.0 - f.position[(f.t >= 5.0) & (f.t < 6.0), 2].mean()  # noqa: E731
    assert late(se3) == pytest.approx(expected, rel=0.02)
    assert abs(late(ada)) < 0.005
    assert abs(1.0 - ada.position[ada.t >= 10.0, 2].mean()) < 0.001
    r = step_response("y", 1.0, plant=plant, controller=SE3Adaptive(), seed=1)
    assert r.success and r.info.overshoot_pct < 5.0


def test_estimate_is_bounded_and_does_not_wind_up():
    """A vehicle 2.5 times the model's mass cannot hover under the 0.8 thrust limit: the estimate
    stops at its bound instead of growing without end, and the flight reports what happened."""
    c = SE3Adaptive(mass_max_ratio=1.5)
    f = _hover(make_plant(mass_scale=2.5), c, duration=4.0)
    m = f.controller_series("mass_estimate_kg")
    assert m.max() <= 1.5 * CF.mass + 1e-15
    # anti-windup: the estimate stops growing once the commanded thrust reaches the 0.8 limit
    g = _hover(make_plant(mass_scale=2.0), SE3Adaptive(), duration=4.0)
    mg = g.controller_series("mass_estimate_kg")
    t_max = 0.8 * CF.max_thrust
    saturated = g.thrust_cmd >= t_max
    assert saturated.any() and mg.max() < 1.2 * CF.mass  # far under its bound of 2
    # the update at tick k (mg[k] - mg[k-1]) is made with the command of tick k: never up when saturated
    assert np.all(np.diff(mg)[saturated[1:]] <= 0.0)


class _NaNController:
    spec: ClassVar[PluginSpec] = PluginSpec(name="nan", description="returns NaN")
    log_names: tuple[str, ...] = ()
    commands_body_rates = False
    params: dict = {}

    def compiled(self, setup: ControlSetup) -> None:
        return None

    def start(self, setup: ControlSetup, reference: np.ndarray) -> None:
        pass

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        if t > 0.5:
            return Command(float("nan"), np.array([0, 0, 0, 1.0]), np.zeros(3)), np.zeros(0)
        return Command(CF.weight, np.array([0, 0, 0, 1.0]), np.zeros(3), CommandMode.ATTITUDE), np.zeros(0)


class _FailingController(_NaNController):
    spec: ClassVar[PluginSpec] = PluginSpec(name="failing", description="its solver fails")

    def step(self, k: int, t: float, state: FlightState) -> tuple[Command, np.ndarray]:
        if t > 0.3:
            raise ControllerError("solver status: infeasible")
        return super().step(k, t, state)


def test_a_failing_controller_ends_the_flight_with_a_status():
    f = simulate(hover([0, 0, 1], 2.0), controller=_NaNController())
    assert f.status is FlightStatus.CONTROLLER_FAILED and "not finite" in f.message
    assert f.t[-1] == pytest.approx(0.51, abs=1e-9)
    g = simulate(hover([0, 0, 1], 2.0), controller=_FailingController())
    assert g.status is FlightStatus.CONTROLLER_FAILED and "solver status: infeasible" in g.message
    assert CMD_SIZE == 9


def test_fly_takes_the_controller_by_name_and_reports_its_parameters():
    r = fly(FlyConfig(world="maze1", trajectory="bangbang", controller="se3-adaptive",
                      plant={"mass_scale": 1.13}, preroll_s=3.0))
    s = r.summary()
    assert r.status is FlyStatus.SUCCESS
    assert s["controller"] == "se3-adaptive" and s["controller_params"]["adaptation_gain"] == 10.0
    assert abs(s["mean_z_error_m"]) < 0.01  # the pre-roll let the estimate converge
    base = fly(FlyConfig(world="maze1", trajectory="bangbang", plant={"mass_scale": 1.13}, preroll_s=3.0))
    assert base.summary()["mean_z_error_m"] < -0.08  # se3 sags about 0.1 m
    assert s["max_position_error_m"] <= base.summary()["max_position_error_m"]


def test_a_collision_ends_at_one_impact_point_on_every_path() -> None:
    """The compiled single flight, the parallel batch and the Python controller path stop at the
    same impact point, on the wall's face, with the same clearance (zero); Flight.since keeps it."""
    from quadopt.metrics import flight_clearance
    from quadopt.sim import simulate_batch
    from quadopt.world import World

    w = World.from_dict({"bounds": {"extents": [-1, 5, -1, 1, 0, 2]}, "blocks": [{"extents": [2, 2.2, -1, 1, 0, 2]}]})
    traj = line([0, 0, 1], [4, 0, 1], 4.0)
    one = simulate(traj, world=w)
    batch = simulate_batch([traj, traj], world=w, seeds=[0, 0])
    py = simulate(traj, world=w, controller=_PythonPath(SE3()))
    for f in (one, *batch, py):
        assert f.impact_position is not None and f.impact_position[0] == pytest.approx(2.0, abs=1e-12)  # the face
        np.testing.assert_array_equal(f.impact_position, one.impact_position)
        assert flight_clearance(f, w) == flight_clearance(one, w) == 0.0 < float(w.clearance(f.position).min())
    late = one.since(1.0)
    np.testing.assert_array_equal(late.impact_position, one.impact_position)
    assert simulate(traj).impact_position is None
