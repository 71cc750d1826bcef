"""``quadopt trajectory`` and ``quadopt fly``: output, export, plots, one-line errors with exit 2 on bad input."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from quadopt.cli import main


@pytest.fixture
def waypoints_file(tmp_path):
    p = tmp_path / "w.json"
    p.write_text(json.dumps([[0, 0, 1], [1, 0, 1], [1, 1, 1.5], [2, 1, 1]]))
    return p


@pytest.mark.parametrize("gen", ["bangbang", "minsnap", "minjerk"])
def test_json_output(capsys, waypoints_file, gen):
    assert main(["trajectory", "--waypoints", str(waypoints_file), "--generator", gen, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "success" and out["n_segments"] == 3
    assert out["duration_s"] > 0 and 0 < out["generation_time_s"] < 1.0
    assert out["peak_acceleration_m_s2"] == pytest.approx(1.5, rel=1e-3)


@pytest.mark.parametrize("gen", ["bangbang", "minsnap"])
def test_peak_acceleration_of_a_short_flight_is_the_accel(capsys, tmp_path, gen):
    """Waypoints millimetres apart: a 0.3 s flight still reports --accel as its peak (dense sampling)."""
    p = tmp_path / "mm.json"
    p.write_text(json.dumps([[0, 0, 1], [0.005, 0, 1], [0.01, 0, 1], [0.012, 0.003, 1]]))
    assert main(["trajectory", "--waypoints", str(p), "--generator", gen, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["duration_s"] < 0.5 and out["peak_acceleration_m_s2"] == pytest.approx(1.5, rel=1e-4)


def test_text_output_times_and_export(capsys, waypoints_file, tmp_path):
    csv = tmp_path / "cf.csv"
    args = ["trajectory", "--waypoints", str(waypoints_file), "--accel", "2.0", "--times", "optimised",
            "--export-crazyflie", str(csv)]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "duration_s" in text and "generation_time_s" in text and "n_segments 3" in text
    assert csv.read_text().startswith("Duration,x^0")


def test_world_collision_exit_4(capsys, tmp_path):
    p = tmp_path / "through.json"
    p.write_text(json.dumps([[0.6, 0.6, 1.0], [4.4, 0.6, 1.0]]))  # maze1: through the walls
    assert main(["trajectory", "--waypoints", str(p), "--world", "maze1"]) == 4
    assert "collision" in capsys.readouterr().err


def test_a_plan_file_is_judged_on_the_grid_it_was_planned_on(capsys, caplog, tmp_path):
    plan = tmp_path / "plan.json"
    assert main(["plan", "--world", "maze1", "--margin", "0.15", "--json"]) == 0
    plan.write_text(capsys.readouterr().out)
    assert json.loads(plan.read_text())["margin"] == 0.15
    base = ["trajectory", "--waypoints", str(plan), "--world", "maze1", "--generator", "bangbang", "--json"]
    # the plan's 0.15 m margin, not maze1's 0.3 m: the pruned path keeps 0.15 m, not 0.3 m
    assert main(base) == 0 and json.loads(capsys.readouterr().out)["status"] == "success"
    assert main([*base, "--margin", "0.3"]) == 4  # an explicit --margin still decides
    assert json.loads(capsys.readouterr().out)["status"] == "collision"
    # the plan of another world: its grid is not that world's, and the message says so
    main(["trajectory", "--waypoints", str(plan), "--world", "office", "--generator", "bangbang", "--json"])
    assert "the plan was made on world 'maze1', not 'office'" in caplog.text


@pytest.mark.parametrize("content, match", [
    (None, "cannot read"),
    ("[[0, 0, 1], [1, 0", "malformed JSON"),
    ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
    ('[[0, 0, 1], [1, 0, NaN]]', "not finite"),
    ("[[0, 0], [1, 0]]", "shape"),
    ('[["a", 0, 1], [1, 0, 1]]', "list of"),
    ("[[0, 0, 1]]", "at least 2"),
    ("[[0, 0, 1], [1, 0]]", "different lengths"),
    ('[[true, 0, 1], [1, 0, 1]]', "item 0 is [true, 0, 1]"),
    ('[[null, 0, 1], [1, 0, 1]]', "item 0 is [null, 0, 1]"),
    ('{"points": [[0, 0, 1], [1, 0, 1]]}', "list of"),
    ('{"status": "no_path", "message": "astar: no path", "waypoints": []}', "the plan holds no waypoints"),
    ("[[0, 0, 1], [1, 0, 1], [1, 0, 1]]", "waypoints 1 and 2 coincide"),
    ("[[0, 0, 1], [1e300, 0, 1]]", "too far apart"),
])
def test_bad_input_is_one_line_exit_2(capsys, tmp_path, content, match):
    p = tmp_path / "bad.json"
    if content is not None:
        p.write_text(content)
    assert main(["trajectory", "--waypoints", str(p)]) == 2
    err = capsys.readouterr().err
    assert match in err and err.count("\n") == 1 and err.startswith("quadopt trajectory: error:")


def test_bad_options_exit_2(capsys, waypoints_file):
    w = str(waypoints_file)
    assert main(["trajectory", "--waypoints", w, "--param", "times=optimised"]) == 2  # --times is the route
    assert main(["trajectory", "--waypoints", w, "--param", "solver=nope"]) == 2
    assert main(["trajectory", "--waypoints", w, "--generator", "nope"]) == 2
    assert main(["trajectory", "--waypoints", w, "--resolution", "0.2"]) == 2  # no effect without --world
    err = capsys.readouterr().err
    assert "use --times" in err and "solver" in err and "available" in err and "no effect without --world" in err


FLY_KEYS = ("status", "reached_goal", "collided", "flight_time_s", "min_clearance_m", "position_rmse_m",
            "max_position_error_m", "mae_pct", "velocity_mae_pct", "planning_time_s", "trajectory_time_s",
            "sim_wall_time_s", "n_waypoints")


@pytest.mark.parametrize("gen", ["bangbang", "minsnap"])
@pytest.mark.parametrize("maze", ["maze1", "maze2", "maze3"])
def test_fly_reaches_the_goal_of_every_maze_without_collision(capsys, maze, gen):
    """Issue 4: both generators fly the whole pipeline to the goal, collision-free, at --accel peak."""
    assert main(["fly", "--world", maze, "--trajectory", gen, "--accel", "1.5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for k in FLY_KEYS:
        assert k in out, k
    assert out["status"] == "success" and out["reached_goal"] is True and out["collided"] is False
    assert out["world"] == maze and out["trajectory"] == gen
    assert out["min_clearance_m"] > 0 and out["max_position_error_m"] < 0.2
    assert out["peak_acceleration_m_s2"] == pytest.approx(1.5, rel=1e-3)
    assert set(out["mae_pct"]) == set(out["velocity_mae_pct"]) == {"x", "y", "z"}
    assert out["n_waypoints"] >= 2 and out["flight_time_s"] > 0


def test_fly_defaults_export_and_plot(capsys, tmp_path):
    from quadopt.crazyflie import read_crazyflie_csv

    csv, plots = tmp_path / "cf.csv", tmp_path / "new" / "plots"  # folders made as by mkdir -p, as --out's
    assert main(["fly", "--json", "--export-crazyflie", str(csv), "--plot", str(plots)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert (out["world"], out["planner"], out["trajectory"]) == ("maze1", "astar", "minsnap")
    back = read_crazyflie_csv(csv)
    assert back.n_segments == out["n_segments"] and back.duration == pytest.approx(out["flight_time_s"], rel=1e-12)
    assert len(out["figures"]) == 5
    for fig in map(Path, out["figures"]):
        assert fig.parent == plots and fig.is_file() and fig.stat().st_size > 5_000
    from quadopt.flight_plots import FIGURE_KINDS  # the names the check before a flight guards
    names = [Path(f).name for f in out["figures"]]
    assert all(any(n.endswith(f"_{k}.png") for k in FIGURE_KINDS) for n in names)
    assert all(any(n.endswith(f"_{k}.png") for n in names) for k in FIGURE_KINDS)


def test_a_folder_named_like_a_figure_is_refused_before_the_flight(capsys, tmp_path, monkeypatch):
    import quadopt.pipeline

    def no_flight(*a, **k):
        raise AssertionError("flew before checking the figure folder")

    monkeypatch.setattr(quadopt.pipeline, "fly", no_flight)
    (tmp_path / "maze1_astar_minsnap_se3_a1.5_position.png").mkdir()
    assert main(["fly", "--json", "--plot", str(tmp_path)]) == 2
    assert "maze1_astar_minsnap_se3_a1.5_position.png is not a regular file" in json.loads(
        capsys.readouterr().out)["message"]


def test_a_mission_that_crashed_is_not_exported(capsys, tmp_path):
    csv = tmp_path / "cf.csv"
    assert main(["fly", "--json", "--plant", "mass_scale=3", "--export-crazyflie", str(csv)]) == 4
    out = json.loads(capsys.readouterr().out)
    assert out["status"] != "success" and not csv.exists() and "export_crazyflie" not in out
    assert any(w.startswith(f"not exported to {csv}") for w in out["warnings"])


@pytest.mark.parametrize("argv, dest", [
    (["fly", "--plant", "mass_scale=1.13", "--plant", "mocap_latency_s=0.02"], "plant"),
    (["fly", "--controller-param", "feedforward=true", "--controller-param", "kp_z=15"], "controller_param"),
    (["fly", "--trajectory-param", "collision=repair", "--trajectory-param", "max_speed=5"], "trajectory_param"),
    (["fly", "--planner-param", "a=1", "--planner-param", "b=2"], "planner_param"),
    (["plan", "--param", "a=1", "--param", "b=2"], "param"),
    (["trajectory", "--waypoints", "w.json", "--param", "a=1", "--param", "b=2"], "param"),
    (["step", "--plant", "mass_scale=1.13", "--plant", "mocap_latency_s=0.02"], "plant"),
])
def test_repeated_key_value_flags_add_up(argv, dest):
    from quadopt.cli import build_parser
    args = build_parser().parse_args(argv)
    assert len(getattr(args, dest)) == 2  # not the last flag alone
    assert build_parser().parse_args(argv[:1] + (["--waypoints", "w.json"] if argv[0] == "trajectory" else [])
                                     ).__dict__.get(dest) == []  # the default is not the last call's list


def test_repeated_plant_flags_reach_the_flight(capsys):
    assert main(["step", "--axis", "z", "--size", "0.1", "--plant", "mass_scale=1.13", "--plant",
                 "mocap_latency_s=0.02", "--json"]) in (0, 4)
    out = json.loads(capsys.readouterr().out)
    assert out["plant"] == {"mass_scale": 1.13, "mocap_latency_s": 0.02}


def test_a_loop_of_symbolic_links_as_an_output_is_bad_input(capsys, tmp_path):
    (tmp_path / "a").symlink_to(tmp_path / "b")
    (tmp_path / "b").symlink_to(tmp_path / "a")
    for argv in (["fly", "--plot", str(tmp_path / "a")], ["fly", "--export-crazyflie", str(tmp_path / "a")],
                 ["study", "run", "margin_vs_accel", "--out", str(tmp_path / "a")]):
        assert main([*argv, "--json"]) == 2, argv
        cap = capsys.readouterr()
        assert "cannot follow its symbolic links" in json.loads(cap.out)["message"] and "Traceback" not in cap.err


def test_a_number_python_cannot_read_is_bad_input(capsys, tmp_path):
    w = tmp_path / "big.json"
    w.write_text('{"bounds": {"extents": [0, ' + "9" * 5000 + ', 0, 1, 0, 1]}}')
    assert main(["fly", "--world", str(w), "--json"]) == 2
    assert "holds a number Python cannot read" in json.loads(capsys.readouterr().out)["message"]


def test_nearly_coincident_waypoints_are_bad_input_not_a_crash(capsys, tmp_path):
    p = tmp_path / "near.json"
    p.write_text(json.dumps([[0, 0, 1], [1, 0, 1], [1.000000000001, 0, 1], [2, 0, 1]]))
    assert main(["trajectory", "--waypoints", str(p), "--generator", "minsnap", "--json"]) == 2
    assert "less than 1e-06 of the longest segment" in json.loads(capsys.readouterr().out)["message"]


def test_endless_input_is_refused_at_the_memory_limit_not_read_to_the_end(monkeypatch, capsys) -> None:
    import io
    import sys as _sys

    class Endless(io.RawIOBase):
        served = 0

        def readable(self) -> bool:
            return True

        def readinto(self, b) -> int:
            Endless.served += len(b)
            b[:] = b" " * len(b)
            return len(b)

    monkeypatch.setenv("QUADOPT_MEMORY_LIMIT_GB", "2")  # --memory-limit below sets it: restored after the test
    monkeypatch.setattr(_sys, "stdin", io.TextIOWrapper(io.BufferedReader(Endless())))
    assert main(["--memory-limit", "0.5", "trajectory", "--waypoints", "-", "--json"]) == 2
    assert "reading standard input" in json.loads(capsys.readouterr().out)["message"]
    assert Endless.served < 0.5e9 / 25 + 2 * 2**20  # stopped at the limit, not at the end
    assert main(["--memory-limit", "0.01", "trajectory", "--waypoints", "/dev/zero", "--json"]) == 2
    assert "reading /dev/zero" in json.loads(capsys.readouterr().out)["message"]


def test_a_trajectory_beyond_the_flyable_limits_is_not_exported(capsys, tmp_path) -> None:
    """Flown to success in simulation (a 1 um hop), but its reference asks for body rates far beyond
    the Crazyflie's: the hardware file is not written, and the command says so (exit 4)."""
    from quadopt.flatness import FeasibilityLimits

    w = tmp_path / "open.json"
    w.write_text(json.dumps({"bounds": {"extents": [0, 5, 0, 5, 0, 3]}, "start": [1, 1, 1], "goal": [4, 4, 2]}))
    csv = tmp_path / "cf.csv"
    assert main(["fly", "--world", str(w), "--start", "1", "1", "1", "--goal", "1.000001", "1", "1", "--json",
                 "--export-crazyflie", str(csv)]) == 4
    out = json.loads(capsys.readouterr().out)
    rate = float(out["feasibility_violations"][0].split("rate ")[1].split(" ")[0])
    assert out["status"] == "success" and rate > FeasibilityLimits().max_body_rate_rad_s and not csv.exists()
    assert any(x.startswith(f"not exported to {csv}: the trajectory exceeds") for x in out["warnings"])
    wp = tmp_path / "wp.json"
    wp.write_text(json.dumps([[1, 1, 1], [1.000001, 1, 1]]))
    assert main(["trajectory", "--waypoints", str(wp), "--json", "--export-crazyflie", str(csv)]) == 4
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == "success" and out["feasibility_violations"] and not csv.exists()
    assert out["warnings"][0].startswith(f"not exported to {csv}")


def test_the_export_is_checked_on_what_the_file_holds(capsys, tmp_path) -> None:
    """Not on what the generator said: its own check switched off, or a refit that breaks the
    limits the trajectory kept, still writes nothing (exit 4); the limits are checked on the file
    read back (quadopt.flatness.check_feasibility of it)."""
    import math

    from quadopt.crazyflie import read_crazyflie_csv
    from quadopt.flatness import check_feasibility

    csv = tmp_path / "cf.csv"
    wp = tmp_path / "wp.json"
    wp.write_text(json.dumps([[0, 0, 1], [2, 0, 1], [2, 2, 1]]))
    assert main(["trajectory", "--waypoints", str(wp), "--accel", "30", "--param", "check_feasibility=false",
                 "--json", "--export-crazyflie", str(csv)]) == 4
    out = json.loads(capsys.readouterr().out)
    assert out["feasibility_violations"] == [] and out["max_tilt_rad"] > math.radians(45) and not csv.exists()
    assert "exceeds the vehicle's flyable limits" in out["warnings"][0]
    many = tmp_path / "many.json"
    many.write_text(json.dumps([[0.5 * i, 0.6 * math.sin(i * 1.3), 1 + 0.3 * math.cos(i * 0.7)] for i in range(40)]))
    argv = ["trajectory", "--waypoints", str(many), "--generator", "bangbang", "--accel", "7", "--json",
            "--export-crazyflie", str(csv)]
    assert main([*argv, "--export-crazyflie-refit", "0.3"]) == 4  # the refit breaks them
    out = json.loads(capsys.readouterr().out)
    assert out["feasibility_violations"] == [] and "as refit exceeds" in out["warnings"][0] and not csv.exists()
    gentle = [*argv[:4], "minsnap", "--accel", "1", *argv[7:]]  # minimum snap at 1 m/s^2: its refit keeps to them
    assert main([*gentle, "--export-crazyflie-refit", "0.1"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["export_crazyflie_refit"] and not check_feasibility(read_crazyflie_csv(csv)).violations


@pytest.mark.parametrize("gen, accel", [("minsnap", "12"), ("minjerk", "20"), ("bangbang", "40")])
def test_a_trajectory_the_generator_stretched_to_the_limits_is_exported(capsys, tmp_path, gen, accel) -> None:
    """enforce_feasibility stretches time until the limits hold at the generators' samples; the
    export checks at the same samples, so what one calls feasible the other writes."""
    plan = tmp_path / "plan.json"
    assert main(["plan", "--world", "maze1", "--json"]) == 0
    plan.write_text(capsys.readouterr().out)
    csv = tmp_path / "cf.csv"
    assert main(["trajectory", "--waypoints", str(plan), "--world", "maze1", "--generator", gen, "--accel", accel,
                 "--param", "enforce_feasibility=true", "--json", "--export-crazyflie", str(csv)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["feasibility_violations"] == [] and out["time_scale"] > 1.0 and csv.is_file()


def test_a_refit_that_cuts_through_a_wall_is_not_exported(capsys, tmp_path) -> None:
    """maze1's unpruned plan has more pieces than the firmware holds; refit with a 1000 m tolerance
    it is one straight piece through two walls (a hostile tester's file). With the world known it is
    refused (exit 4, no file); within 5 cm of the trajectory it is written; without --world it is
    written and the warning says it was not checked."""
    assert main(["plan", "--pruning", "none", "--json"]) == 0
    plan = tmp_path / "plan.json"
    plan.write_text(capsys.readouterr().out)
    csv = tmp_path / "cf.csv"
    argv = ["trajectory", "--waypoints", str(plan), "--json", "--export-crazyflie", str(csv)]
    assert main([*argv, "--world", "maze1", "--export-crazyflie-refit", "1000"]) == 4
    out = json.loads(capsys.readouterr().out)
    assert not csv.exists() and "as refit enters a block of world 'maze1'" in out["warnings"][0]
    assert main([*argv[:-3], "--export-crazyflie", str(csv), "--world", "maze1", "--export-crazyflie-refit",
                 "1000"]) == 4  # in text: the refusal is said once, on stderr
    text, err = capsys.readouterr()
    assert "enters a block" not in text and err.count("enters a block") == 1
    assert main([*argv, "--world", "maze1", "--export-crazyflie-refit", "0.05"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert csv.exists() and out["export_crazyflie_refit"] and not out.get("warnings")
    csv.unlink()
    assert main([*argv, "--export-crazyflie-refit", "1000"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert csv.exists() and "was not checked against obstacles: give --world" in out["warnings"][0]
