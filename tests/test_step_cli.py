"""``quadopt step``: JSON fields and exit codes, through the real console entry point."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "quadopt", *args], capture_output=True, text=True, timeout=300)


def test_step_json_fields(tmp_path) -> None:
    png = tmp_path / "step.png"
    r = run("step", "--axis", "y", "--size", "1", "--json", "--plot", str(png))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for k in ("rise_time_s", "settling_time_s", "overshoot_pct", "steady_state_error_pct", "steady_state_error_m"):
        assert isinstance(out[k], float)
    assert 1.3 < out["rise_time_s"] < 1.8
    assert png.stat().st_size > 10_000


def test_heavier_plant_offset_through_cli() -> None:
    r = run("step", "--axis", "z", "--size", "0.5", "--duration", "10", "--plant", "mass_scale=1.13", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["steady_state_error_m"] == pytest.approx(9.81 * 0.13 / 11, rel=0.05)


def test_failed_flight_reports_no_step_metrics() -> None:
    """A 100 m step saturates the tilt and the flight runs away: exit 4 and no made-up metrics."""
    r = run("step", "--axis", "y", "--size", "100", "--json")
    out = json.loads(r.stdout)
    assert r.returncode == 4 and out["status"] == "diverged"
    assert out["rise_time_s"] is None and out["steady_state_error_m"] is None  # NaN -> null


@pytest.mark.parametrize("args, needle", [
    (["step", "--axis", "w"], "invalid choice"),
    (["step", "--size", "abc"], "invalid float"),
    (["step", "--size", "0"], "step size"),
    (["step", "--plant", "bogus=1"], "unknown plant key"),
    (["step", "--plant", "mass_scale"], "KEY=VALUE"),
    (["step", "--plant", "mass_scale=-2"], "mass_scale"),
    (["step", "--plant", "mass_scale=true"], "must be a number"),
    (["step", "--duration", "1"], "duration"),
    (["step", "--plot", "/nonexistent-dir/step.png"], "does not exist"),
    (["step", "--seed", "-1", "--plant", "mocap_noise_m=0.01"], "seeds must be integers >= 0"),
])
def test_bad_input_is_one_line(args: list[str], needle: str) -> None:
    r = run(*args)
    assert r.returncode == 2
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, r.stderr
    assert needle in lines[0]
    assert "Traceback" not in r.stderr


def test_a_step_too_short_to_settle_is_not_a_success() -> None:
    """2 s is shorter than the y loop's 2.77 s settling time: status not_settled, exit 4, and no settling time."""
    r = run("step", "--axis", "y", "--size", "1", "--duration", "2", "--json")
    out = json.loads(r.stdout)
    assert r.returncode == 4 and out["status"] == "not_settled" and out["settling_time_s"] is None
    ok = json.loads(run("step", "--axis", "y", "--size", "1", "--duration", "4", "--json").stdout)
    assert ok["status"] == "settled" and 2.0 < ok["settling_time_s"] < 3.0


def test_no_position_gain_is_one_line_not_a_library_warning() -> None:
    """kp_z = 0 (allowed: its range starts at 0) leaves no feedback on z: the vehicle does not move,
    the step does not settle (exit 4), and stderr holds quadopt's one line, no scipy warning."""
    r = run("step", "--axis", "z", "--controller-param", "kp_z=0")
    assert r.returncode == 4 and "not_settled" in r.stderr
    assert "BadCoefficients" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr


def test_a_flight_that_ends_off_the_goal_is_missed_goal_exit_4() -> None:
    """50 % heavier than the model: the altitude offset g * 0.5 / Kp_z = 0.446 m exceeds the 0.15 m goal tolerance."""
    r = run("fly", "--plant", "mass_scale=1.5", "--json")
    out = json.loads(r.stdout)
    assert r.returncode == 4 and out["status"] == "missed_goal" and not out["reached_goal"] and not out["collided"]
    assert out["goal_error_m"] == pytest.approx(9.81 * 0.5 / 11, rel=0.02)
    r = run("fly", "--plant", "mass_scale=1.05", "--json")  # 0.045 m: inside the tolerance
    assert r.returncode == 0 and json.loads(r.stdout)["status"] == "success"


def test_the_memory_limit_refuses_work_before_it_starts() -> None:
    r = run("--memory-limit", "0.001", "fly")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "1 MB limit" in r.stderr
    r = run("plan", "--resolution", "0.002")
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "voxels (limit" in r.stderr
    r = run("--memory-limit", "-1", "fly")
    assert r.returncode == 2 and "--memory-limit must be a positive number" in r.stderr
