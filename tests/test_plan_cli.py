"""``quadopt plan``: JSON output, exit codes, plots, and the course's reference world."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import PEER_WORLDS

import quadopt
from quadopt.cli import main
from quadopt.planners._voxel_graph import build_graph
from quadopt.planners.grid_astar import search
from quadopt.planning import PlanningProblem
from quadopt.world import World

COURSE_WORLD = PEER_WORLDS / "course_test_world.json"

FIELDS = {"status", "path", "waypoints", "path_length_m", "pruned_length_m", "planning_time_s", "expansions",
          "planner", "world", "resolution", "margin", "n_waypoints", "message"}


def _own_lines(err: str) -> list[str]:
    """The non-blank stderr lines."""
    return [ln for ln in err.splitlines() if ln.strip()]


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(["plan", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def _sealed_world(tmp_path: Path) -> Path:
    p = tmp_path / "sealed.json"
    World.from_dict({"bounds": {"extents": [0, 4, 0, 2, 0, 2]},
                     "blocks": [{"extents": [1.9, 2.1, 0, 2, 0, 2]}],
                     "start": [1, 1, 1], "goal": [3, 1, 1]}).save(p)
    return p


def test_json_for_a_solved_plan(capsys):
    code, out, err = _run(capsys, "--json")
    assert code == 0 and _own_lines(err) == []
    d = json.loads(out)
    assert FIELDS <= set(d)
    assert d["status"] == "solved" and d["planner"] == "astar" and d["world"] == "maze1"
    assert d["resolution"] == 0.125 and d["margin"] == 0.3  # from the world file
    path, wp = np.array(d["path"]), np.array(d["waypoints"])
    assert path.shape[1] == 3 and wp.shape == (d["n_waypoints"], 3)
    assert path[0].tolist() == [0.6, 0.6, 1.0] and path[-1].tolist() == [4.4, 0.6, 1.0]
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1).sum()
    assert d["path_length_m"] == pytest.approx(seg) and d["pruned_length_m"] <= d["path_length_m"]
    assert isinstance(d["expansions"], int) and d["expansions"] > 0 and d["planning_time_s"] > 0


def test_human_summary_and_options(capsys):
    code, out, err = _run(capsys, "--world", "window", "--resolution", "0.1", "0.1", "0.2", "--margin", "0.25",
                          "--start", "1", "1.5", "0.6", "--goal", "5", "1.2", "0.6")
    assert code == 0 and "astar on window: solved" in out
    code, out, _ = _run(capsys, "--world", "window", "--resolution", "0.1", "0.1", "0.2", "--margin", "0.25",
                        "--start", "1", "1.5", "0.6", "--goal", "5", "1.2", "0.6", "--json")
    d = json.loads(out)
    assert d["resolution"] == [0.1, 0.1, 0.2] and d["margin"] == 0.25
    assert d["path"][0] == [1.0, 1.5, 0.6] and d["path"][-1] == [5.0, 1.2, 0.6]
    assert max(p[2] for p in d["waypoints"]) > 1.6 + 0.25  # climbed through the window


def test_no_path_exits_3_with_one_line(capsys, tmp_path):
    code, out, err = _run(capsys, "--world", str(_sealed_world(tmp_path)))
    assert code == 3 and out == ""
    lines = _own_lines(err)
    assert len(lines) == 1 and lines[0].startswith("quadopt plan: no path:")
    code, out, err = _run(capsys, "--world", str(_sealed_world(tmp_path)), "--json")
    assert code == 3 and json.loads(out)["status"] == "no_path" and len(_own_lines(err)) == 1


@pytest.mark.parametrize("argv, needle", [
    (["--planner", "nope"], "unknown planner 'nope'; available: astar"),
    (["--start", "1.3", "1", "1"], "lies inside obstacle blocks[0]"),
    (["--goal", "4.4", "0.6", "9"], "outside the bounds"),
    (["--goal", "0.6", "0.6", "1.0"], "start and goal coincide"),  # maze1 starts there; as fly refuses it
    (["--resolution", "0.1", "0.2"], "--resolution takes one value or three"),
    (["--resolution", "-0.1"], "resolution must be one positive number"),
    (["--margin", "-1"], "margin must be a finite number >= 0"),
    (["--time-limit", "0"], "--time-limit must be > 0"),
    (["--world", "no-such-world"], "no such world file"),
    (["--world", ""], "world: empty name"),  # was ": is a folder" (the current folder)
    (["--param", "connect_radius"], "--param takes KEY=VALUE"),
    (["--param", "bogus=1"], "unknown parameter(s) ['bogus']"),
    (["--planner", "ompl-rrtconnect", "--param", "range=-2"], "range must lie in"),
    (["--param", "connect_radius=2.5"], "connect_radius must be an integer, got 2.5"),
    (["--param", "connect_radius=true"], "connect_radius must be a number, got True"),
    (["--plot", "/nonexistent-dir/maze.png"], "does not exist"),
    (["--plot", "maze.foo"], "unknown format .foo"),
    (["--plot", "maze"], "no file suffix"),
])
def test_bad_input_exits_2_with_one_line(capsys, argv, needle):
    code, out, err = _run(capsys, *argv)
    lines = _own_lines(err)
    assert code == 2 and out == ""
    assert len(lines) == 1 and lines[0].startswith("quadopt plan: error:") and needle in lines[0], err
    assert "Traceback" not in err


def test_bad_argument_syntax_exits_2(capsys):
    assert main(["plan", "--start", "1", "2"]) == 2
    cap = capsys.readouterr()
    assert "Traceback" not in cap.err and cap.err.startswith("quadopt plan: error:") and cap.out == ""


@pytest.mark.parametrize("argv", [
    ["fly", "--json", "--accel", "abc"], ["plan", "--json", "--start", "1", "2"], ["step", "--axis", "w", "--json"],
    ["fly", "--json", "--no-such-option"], ["--memory-limit", "-1", "fly", "--json"],
    ["fly", "--js", "--no-such-option"],  # argparse's abbreviation of --json
])
def test_bad_argument_syntax_under_json_prints_one_json_object(capsys, argv):
    assert main(argv) == 2
    cap = capsys.readouterr()
    out = json.loads(cap.out)
    assert out["status"] == "error" and out["exit_code"] == 2 and out["message"] in cap.err


def test_plot_writes_a_png(capsys, tmp_path):
    f = tmp_path / "maze.png"
    code, _, _ = _run(capsys, "--world", "maze2", "--plot", str(f))
    assert code == 0 and f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f.stat().st_size > 20_000


def test_ompl_planner_through_the_cli_keeps_stderr_clean():
    # a fresh interpreter: nanobind's leak report would come at exit, OMPL's log during solve
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(__file__).parents[1]) + os.pathsep + env.get("PYTHONPATH", "")
    cp = subprocess.run([sys.executable, "-m", "quadopt", "plan", "--planner", "ompl-bitstar", "--time-limit",
                         "0.3", "--seed", "2", "--json"], capture_output=True, text=True, env=env, timeout=120)
    assert cp.returncode == 0, cp.stderr
    assert _own_lines(cp.stderr) == []
    d = json.loads(cp.stdout)
    assert d["status"] == "solved" and d["planner"] == "ompl-bitstar" and d["expansions"] is None


@pytest.mark.skipif(not COURSE_WORLD.is_file(), reason="peer worlds not available")
def test_course_world_matches_its_expected_path_length(capsys):
    """The course's A* finds 20.52 m; ours, with default options, 20.76 m (+1.2 %).

    The difference is two conventions, both reproduced below on the same grid and search:
    the course's graph search lets diagonal moves cut voxel corners, and joins start and goal
    to their own voxel only. Here the wall (x 1.9-3.1 m, z up to 10.1 m inflated) is crossed at
    z = 10.75 m; without corner cutting the climb must end at x = 1.625 m before moving over
    (1.75 m along the top instead of 1.25 m, minus the diagonals saved): 20.89 m; joining the
    start and goal to their best visible neighbour rather than their own voxel saves 0.13 m.
    """
    d = json.loads(_run(capsys, "--world", str(COURSE_WORLD), "--json")[1])
    expected = json.loads(COURSE_WORLD.read_text())["expected_path_length"]
    assert d["status"] == "solved" and d["resolution"] == [0.25, 0.25, 0.5] and d["margin"] == 0.1
    assert d["path_length_m"] == pytest.approx(expected, rel=0.02)
    assert d["path_length_m"] == pytest.approx(20.763, abs=0.001)

    # the course's conventions on the same grid: corner cutting, start/goal in their own voxel
    prob = PlanningProblem.from_world(World.from_file(COURSE_WORLD))
    g = build_graph(prob)

    def own_voxel(p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        idx = prob.grid.metric_to_index(p)
        return np.array([(idx + 1) @ g.strides]), np.array([np.linalg.norm(prob.grid.index_to_metric(idx) - p)])

    (sn, sc), (gn, gc) = own_voxel(prob.start), own_voxel(prob.goal)
    course = dataclasses.replace(g, start_nodes=sn, start_cost_m=sc, goal_nodes=gn, goal_cost_m=gc)
    no_cut = search(course, prob.goal).cost_m
    cut = search(course.with_corner_cutting(), prob.goal).cost_m
    assert cut == pytest.approx(expected, abs=0.01)
    assert no_cut == pytest.approx(20.894, abs=0.001)


def test_a_seed_given_to_a_seedless_planner_is_reported_not_silently_dropped(capsys):
    code, out, _ = _run(capsys, "--seed", "7")
    assert code == 0 and out.startswith("warning: --seed 7 has no effect: planner 'astar' takes no seed")
    code, out, _ = _run(capsys, "--seed", "7", "--json")
    assert json.loads(out)["warnings"] == ["--seed 7 has no effect: planner 'astar' takes no seed"]
    code, out, _ = _run(capsys, "--json")
    assert "warnings" not in json.loads(out)


def test_seeds_change_a_sampling_planners_path_and_repeat_it(capsys):
    paths = {}
    for seed in ("1", "1", "2"):
        code, out, _ = _run(capsys, "--planner", "ompl-rrtconnect", "--seed", seed, "--param", "simplify=false",
                            "--json")
        assert code == 0
        paths.setdefault(seed, []).append(json.loads(out)["path"])
    assert paths["1"][0] == paths["1"][1] and paths["1"][0] != paths["2"][0]


def test_an_internal_error_is_one_line_and_exit_1(capsys, monkeypatch):
    import quadopt.pipeline

    def broken(*args, **kwargs):
        raise ZeroDivisionError("injected")

    monkeypatch.setattr(quadopt.pipeline, "plan", broken)
    code, out, err = _run(capsys)
    assert code == 1 and out == ""
    assert _own_lines(err) == ["quadopt plan: internal error: ZeroDivisionError: injected (a bug in quadopt or a "
                               "plugin; -vv prints the traceback)"]


@pytest.mark.parametrize("exc, code", [
    (OSError(28, "No space left on device"), 2),
    (PermissionError(13, "Permission denied", "/somewhere/out.json"), 2),
    (FileNotFoundError(2, "No such file or directory", "/no/such/user/file.json"), 2),
    (TimeoutError("a pool timed out"), 1),  # an OSError subclass without a file: a bug
    (FileNotFoundError(2, "No such file", str(Path(quadopt.__file__).parent / "data" / "gone.toml")), 1),
])
def test_an_os_error_is_bad_input_only_when_it_is_the_machines_or_a_users_path(capsys, monkeypatch, exc, code):
    import quadopt.pipeline

    def broken(*args, **kwargs):
        raise exc

    monkeypatch.setattr(quadopt.pipeline, "plan", broken)
    got, out, err = _run(capsys)
    assert got == code and out == "" and len(_own_lines(err)) == 1
    assert ("internal error" in err) is (code == 1)


@pytest.mark.parametrize("param, option", [("seed=3", "--seed"), ("pruning=none", "--pruning"),
                                           ("time_limit_s=2", "--time-limit")])
def test_a_routed_parameter_given_as_a_planner_parameter_is_refused(capsys, param, option):
    code, out, err = _run(capsys, "--param", param)
    assert code == 2 and _own_lines(err) == [f"quadopt plan: error: --param {param.split('=')[0]}: give {option} "
                                             "instead (one parameter, one route)"]


def test_a_reduced_bounds_margin_is_in_the_json_not_only_on_stderr(tmp_path: Path, capsys) -> None:
    """A start 0.05 m from a face shrinks the 0.2 m bounds margin there: the logged warning is in
    ``warnings`` of plan's and fly's JSON, and plan's ``bounds_margin`` holds the reduced value."""
    w = tmp_path / "nearbound.json"
    w.write_text(json.dumps({"bounds": {"extents": [0, 4, 0, 3, 0, 2]}, "blocks": [], "start": [0.05, 1.5, 1.0],
                             "goal": [3.5, 1.5, 1.0], "resolution": 0.1, "margin": 0.2}))
    code, out, err = _run(capsys, "--world", str(w), "--json")
    d = json.loads(out)
    assert code == 0 and d["margin"] == 0.2
    assert d["bounds_margin"]["lower"][0] == pytest.approx(0.05) and d["bounds_margin"]["upper"] == [0.2] * 3
    assert any("margin reduced on xmin to 0.050 m" in m for m in d["warnings"]), d.get("warnings")
    code = main(["fly", "--world", str(w), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert any("margin reduced on xmin to 0.050 m" in m for m in d["warnings"]), d["warnings"]
    code = main(["plan", "--json"])  # nothing logged: no warnings key added
    assert "warnings" not in json.loads(capsys.readouterr().out)


def test_a_failing_command_s_json_has_the_logged_warnings_and_they_stay_bounded(monkeypatch, capsys) -> None:
    """A command that logs 25 distinct warnings (each twice) and then fails with bad input: exit 2,
    and its error object holds the first MAX_LOGGED_WARNINGS of them, once each, and counts the 10
    messages logged after them (not kept: memory stays bounded)."""
    import logging

    from quadopt.cli import _common
    from quadopt.cli import plan as plan_cli
    from quadopt.errors import ParameterError

    def failing(args) -> int:
        for i in range(25):
            for _ in range(2):
                logging.getLogger("quadopt.test").warning("warning %d", i)
        raise ParameterError("bad on purpose")

    monkeypatch.setattr(plan_cli, "_plan", failing)
    assert main(["plan", "--json"]) == 2
    d = json.loads(capsys.readouterr().out)
    n = _common.MAX_LOGGED_WARNINGS
    assert d["status"] == "error" and d["message"] == "error: bad on purpose"
    more = f"... and {2 * (25 - n)} more logged warnings (on stderr)"
    assert d["warnings"] == [f"warning {i}" for i in range(n)] + [more]
