"""A planner from a separate distribution, installed for the test, is found and usable."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest

from quadopt import plugin
from quadopt.planning import PlanningProblem, PlanStatus
from quadopt.world import load_world

NAME, VERSION = "quadopt_test_planners", "0.0.1"

ENTRY_POINTS = """\
[quadopt.planners]
test-straight = qtp_planners:StraightLine
test-nospec = qtp_planners:NoSpec
test-broken = qtp_broken:Planner
"""

PLANNER = '''\
"""A third-party planner: the straight segment when it is free (the contract's example)."""
from typing import Any, ClassVar

import numpy as np

from quadopt.planning import PlanningProblem, PlanResult, no_path, solved
from quadopt.plugin import ParamSpec, PluginSpec


class StraightLine:
    spec: ClassVar[PluginSpec] = PluginSpec(
        name="test-straight", description="straight segment if free (test plugin)",
        params=(ParamSpec("points", 5, low=2, high=100, description="dense points, -"),),
        capabilities=frozenset({"deterministic"}))

    def __init__(self, **params: Any):
        self.params = self.spec.bind(params)

    def solve(self, problem: PlanningProblem, time_limit: float | None = None) -> PlanResult:
        path = np.linspace(problem.start, problem.goal, self.params.points)
        if problem.grid.polyline_in_collision(path):
            return no_path(self.spec.name, 0.0, "test-straight: the segment is blocked")
        return solved(self.spec.name, path, 0.0, "test-straight: free")


class NoSpec:
    """Registered, but without a spec: must be skipped with a warning."""
'''

BROKEN = 'raise ImportError("qtp_broken needs a library that is not installed")\n'


def _build_wheel(out: Path) -> Path:
    """A pure-Python wheel of the test distribution, written by hand (PEP 427) so that the test
    needs neither network nor a particular setuptools/wheel: pip then installs it as usual."""
    files = {
        "qtp_planners.py": PLANNER,
        "qtp_broken.py": BROKEN,
        f"{NAME}-{VERSION}.dist-info/METADATA":
            f"Metadata-Version: 2.1\nName: {NAME.replace('_', '-')}\nVersion: {VERSION}\n",
        f"{NAME}-{VERSION}.dist-info/WHEEL":
            "Wheel-Version: 1.0\nGenerator: quadopt-tests\nRoot-Is-Purelib: true\nTag: py3-none-any\n",
        f"{NAME}-{VERSION}.dist-info/entry_points.txt": ENTRY_POINTS,
    }
    record = []
    for name, text in files.items():
        data = text.encode()
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(data)}")
    record.append(f"{NAME}-{VERSION}.dist-info/RECORD,,")
    files[f"{NAME}-{VERSION}.dist-info/RECORD"] = "\n".join(record) + "\n"
    wheel = out / f"{NAME}-{VERSION}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return wheel


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The test distribution installed by pip into a directory of its own."""
    wheel = _build_wheel(tmp_path_factory.mktemp("dist"))
    target = tmp_path_factory.mktemp("site")
    cp = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet",
                         "--disable-pip-version-check", "--target", str(target), str(wheel)],
                        capture_output=True, text=True, timeout=300)
    assert cp.returncode == 0, cp.stderr
    assert (target / f"{NAME}-{VERSION}.dist-info" / "entry_points.txt").is_file()
    assert (target / "qtp_planners.py").is_file()
    return target


def _quadopt(site: Path, *argv: str) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    repo = str(Path(__file__).parents[1])
    env["PYTHONPATH"] = os.pathsep.join([str(site), repo] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.run([sys.executable, "-m", "quadopt", *argv], capture_output=True, text=True, env=env,
                          timeout=120)


def test_listed_by_the_cli_and_broken_ones_skipped_with_a_warning(site):
    cp = _quadopt(site, "planners", "--json")
    assert cp.returncode == 0, cp.stderr
    listed = {p["name"]: p for p in json.loads(cp.stdout)}
    assert "test-straight" in listed and "astar" in listed and "ompl-rrtconnect" in listed
    assert listed["test-straight"]["params"][0]["name"] == "points"
    assert "test-broken" not in listed and "test-nospec" not in listed
    assert "'test-broken'" in cp.stderr and "qtp_broken needs a library" in cp.stderr
    assert "'test-nospec'" in cp.stderr and "no 'spec' attribute" in cp.stderr


def test_usable_from_the_cli(site):
    cp = _quadopt(site, "plan", "--planner", "test-straight", "--param", "points=7",
                  "--start", "0.6", "0.6", "1", "--goal", "0.6", "3.0", "1", "--json")
    assert cp.returncode == 0, cp.stderr
    d = json.loads(cp.stdout)
    assert d["status"] == "solved" and d["planner"] == "test-straight"
    assert len(d["path"]) == 7 and d["n_waypoints"] == 2
    assert d["path_length_m"] == pytest.approx(2.4)
    # maze1's own query is blocked by its first wall: the plugin's no_path is exit code 3
    cp = _quadopt(site, "plan", "--planner", "test-straight")
    assert cp.returncode == 3 and "test-straight: the segment is blocked" in cp.stderr
    cp = _quadopt(site, "plan", "--planner", "test-broken")
    assert cp.returncode == 2 and "failed to load" in cp.stderr and "Traceback" not in cp.stderr


def test_found_in_process_after_clear_cache(site, monkeypatch):
    assert "test-straight" not in plugin.names(plugin.PLANNERS)
    monkeypatch.syspath_prepend(str(site))
    plugin.clear_cache()
    try:
        with pytest.warns(RuntimeWarning) as caught:
            names = plugin.names(plugin.PLANNERS)
        skipped = " ".join(str(w.message) for w in caught)
        assert "'test-broken'" in skipped and "'test-nospec'" in skipped
        assert "test-straight" in names and "test-broken" not in names
        planner = plugin.create(plugin.PLANNERS, "test-straight", points=3)
        prob = PlanningProblem.from_world(load_world("maze1"), start=[0.6, 0.6, 1.0], goal=[0.6, 3.0, 1.0])
        r = planner.solve(prob).pruned(prob.grid)
        assert r.status is PlanStatus.SOLVED and np.array_equal(r.waypoints, r.path[[0, -1]])
    finally:
        monkeypatch.undo()
        plugin.clear_cache()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert "test-straight" not in plugin.names(plugin.PLANNERS)
