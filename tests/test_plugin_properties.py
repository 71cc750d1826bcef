"""Every registered plugin passes the shipped property suite (quadopt.testing). Plugins are
discovered through the entry points, so a newly installed one is covered without editing this file."""

from __future__ import annotations

import numpy as np
import pytest

from quadopt import plugin
from quadopt.generation import GenerationResult, GenerationStatus
from quadopt.plugin import ParamSpec, PluginSpec
from quadopt.testing import PropertyViolation, check_controller, check_generator, check_planner
from quadopt.trajectory import Trajectory


@pytest.mark.parametrize("name", plugin.names(plugin.PLANNERS))
def test_planner_properties(name):
    check_planner(name, time_limit_s=0.5)


@pytest.mark.parametrize("name", plugin.names(plugin.TRAJECTORIES))
def test_generator_properties(name):
    check_generator(name)


@pytest.mark.parametrize("name", plugin.names(plugin.CONTROLLERS))
def test_controller_properties(name):
    check_controller(name)


class _Jumpy:
    """A generator that claims continuous acceleration but joins its pieces with corners."""

    spec = PluginSpec(name="jumpy", description="corners", capabilities=frozenset({"continuous-acceleration"}),
                      params=(ParamSpec("accel", 1.5, 1e-3, 1e3, description="m/s^2"),))

    def __init__(self, **params):
        self.params = self.spec.bind(params)

    def generate(self, waypoints, grid=None, yaw=0.0):
        from quadopt.generation import check_waypoints

        w = check_waypoints(waypoints)
        d = np.linalg.norm(np.diff(w, axis=0), axis=1)
        c = np.zeros((d.size, 2, 4))
        c[:, 0, :3] = w[:-1]
        c[:, 1, :3] = np.diff(w, axis=0) / d[:, None]
        traj = Trajectory.from_local_coefficients(d, c, waypoints=w, name="jumpy")
        return GenerationResult(GenerationStatus.SUCCESS, "", "jumpy", traj, 0.0)


def test_the_suite_catches_a_broken_generator():
    with pytest.raises(PropertyViolation, match="rest at both ends|continuous"):
        check_generator(_Jumpy)
