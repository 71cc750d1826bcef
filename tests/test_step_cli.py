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
    r = run("step", "--axis", "z", "--size", "0.5", "--duration", "10", "--plant", "mass_scale=1.11", "--json")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["steady_state_error_m"] == pytest.approx(9.81 * 0.11 / 11, rel=0.05)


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
