"""``--json``: stdout holds the JSON object and nothing else, whatever native libraries print.

The real CLI runs as a subprocess with a ``sitecustomize`` that makes the QP backend noisy
the ways native code is: OSQP with polishing forced on (OSQP 1.1.3 then prints "Polishing
not needed" through ``sys.stdout`` whatever its verbosity), a C ``printf`` left in the C
library's buffer, a raw ``write(1, ...)``, and qpOASES (through CasADi), which prints its
banner from C++. The same noise without ``--json`` reaches stdout, so the tests would see a
missing guard.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadopt.native_output import reserved_stdout

NOISE = r'''
import ctypes, os
import qpsolvers

_real = qpsolvers.solve_problem
_libc = ctypes.CDLL(None)


def _noisy(problem, **kwargs):
    _libc.printf(b"NATIVE-PRINTF-NOISE ")  # no newline: stays in the C buffer until a flush
    os.write(1, b"NATIVE-WRITE-NOISE\n")
    try:
        import casadi as ca
        if ca.has_conic("qpoases"):
            h = ca.DM.eye(1)
            ca.conic("s", "qpoases", {"h": h.sparsity()}, {"printLevel": "none"})(h=h, g=ca.DM(1.0))
    except Exception:
        pass
    if kwargs.get("solver") == "osqp":
        kwargs["polish"] = True  # what the settings before issue 8 did: OSQP prints on stdout
    return _real(problem, **kwargs)


qpsolvers.solve_problem = _noisy
'''


def _cli() -> list[str]:
    script = Path(sys.executable).with_name("quadopt")
    return [str(script)] if script.exists() else [sys.executable, "-m", "quadopt"]


@pytest.fixture
def noisy_env(tmp_path):
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(NOISE)
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


def _run(args: list[str], env: dict, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(_cli() + args, env=env, cwd=cwd, capture_output=True, text=True, timeout=240)


def _only_json(stdout: str) -> dict:
    """The parsed object, after checking stdout is exactly one JSON line."""
    obj = json.loads(stdout)
    assert stdout.endswith("\n") and stdout.count("\n") == 1, stdout[:300]
    return obj


@pytest.fixture
def walk_file(tmp_path):
    p = tmp_path / "w.json"
    p.write_text(json.dumps([[0, 0, 1], [1, 0, 1], [1.01, 0, 1], [1.5, 1, 1.5], [2.5, 1, 1], [2.5, 2, 1]]))
    return p


def test_trajectory_json_stdout_is_only_the_object(noisy_env, walk_file, tmp_path):
    args = ["trajectory", "--waypoints", str(walk_file), "--generator", "minsnap", "--param", "fast_path=false"]
    text = _run(args, noisy_env, tmp_path)
    assert text.returncode == 0, text.stderr
    assert "NATIVE-WRITE-NOISE" in text.stdout  # the noise is real and, unguarded, lands on stdout
    res = _run(["-vv"] + args + ["--json"], noisy_env, tmp_path)
    assert res.returncode == 0, res.stderr
    out = _only_json(res.stdout)
    assert out["status"] == "success" and out["n_segments"] == 5
    assert "NATIVE-WRITE-NOISE" in res.stderr and "NATIVE-PRINTF-NOISE" in res.stderr
    assert "Polishing not needed" in res.stderr  # OSQP's own line, through the log


def test_fly_json_stdout_is_only_the_object(noisy_env, tmp_path):
    res = _run(["fly", "--world", "maze3", "--json"], noisy_env, tmp_path)  # maze3: corridor QPs
    assert res.returncode == 0, res.stderr
    out = _only_json(res.stdout)
    assert out["status"] == "success" and out["reached_goal"] is True
    assert "NATIVE-WRITE-NOISE" in res.stderr and "NATIVE-PRINTF-NOISE" in res.stderr


def test_fly_json_without_noise(tmp_path):
    res = _run(["fly", "--json"], dict(os.environ), tmp_path)
    assert res.returncode == 0, res.stderr
    assert _only_json(res.stdout)["status"] == "success"


def test_reserved_stdout_routes_descriptor_1_to_stderr(capfd):
    """In-process: Python's stdout still reaches stdout, descriptor-1 writes reach stderr."""
    with reserved_stdout():
        os.write(1, b"native\n")
        sys.stdout.write("result\n")
    os.write(1, b"after\n")  # descriptor 1 is restored
    cap = capfd.readouterr()
    assert cap.out == "result\nafter\n"
    assert cap.err == "native\n"
    with reserved_stdout(enabled=False):
        os.write(1, b"plain\n")
    assert capfd.readouterr().out == "plain\n"


@pytest.mark.parametrize("argv, code", [
    (["fly", "--accel", "-1", "--json"], 2),                                    # bad input
    (["plan", "--world", "no-such-world.json", "--json"], 2),                   # a missing file
    (["step", "--axis", "y", "--size", "1", "--duration", "1", "--json"], 2),   # a bad duration
])
def test_a_failed_json_command_still_prints_one_json_object(argv, code):
    r = subprocess.run([sys.executable, "-m", "quadopt", *argv], capture_output=True, text=True, timeout=120)
    assert r.returncode == code and r.stderr.count("\n") == 1
    d = json.loads(r.stdout)
    command, message = r.stderr.rstrip("\n").split(": ", 1)
    assert d == {"status": "error", "exit_code": code, "command": command, "message": message}
    assert command == f"quadopt {argv[0]}"


def test_study_run_json_with_report_is_one_object(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text('[study]\nname = "s"\nworlds = ["maze1"]\ntrajectories = ["bangbang"]\n'
                    '[sweep]\naccel = [1.0, 2.0]\n')
    r = subprocess.run([sys.executable, "-m", "quadopt", "study", "run", str(spec), "--out", str(tmp_path / "o"),
                        "--workers", "0", "--no-progress", "--report", "--json"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["n_recorded"] == 2 and any(p.endswith("summary.md") for p in d["report_files"])


def test_listings_under_json_are_one_object(capsys) -> None:
    from quadopt.cli import main
    from quadopt.world import shipped_worlds

    assert main(["worlds", "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert isinstance(d, dict) and [w["name"] for w in d["worlds"]] == list(shipped_worlds())
    for group in ("planners", "trajectories", "controllers"):
        assert main([group, "--json"]) == 0
        d = json.loads(capsys.readouterr().out)
        assert isinstance(d, dict) and list(d) == [group] and d[group]


def _quadopt(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "quadopt", *args], stderr=subprocess.PIPE, text=True, **kw)


def test_a_reader_that_leaves_early_is_exit_141_not_a_bug() -> None:
    """stdout's reader closed before any output (as `| head -1` can be): exit 141, nothing on stderr."""
    p = _quadopt("plan", "--pruning", "none", stdout=subprocess.PIPE)
    p.stdout.close()  # the reader leaves at once: every write meets a broken pipe
    _, err = p.communicate(timeout=120)
    assert p.returncode == 141 and err == "", err


def test_a_full_or_closed_stdout_and_a_closed_stderr_are_handled() -> None:
    """stdout on /dev/full: exit 2 and one line naming it; stdout closed: exit 2, "stdout is closed";
    stderr closed: the command runs and its JSON is on stdout (its diagnostics go nowhere)."""
    with open("/dev/full", "w") as full:
        p = _quadopt("plan", "--json", stdout=full)
        _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and err.strip().splitlines() == ["quadopt plan: error: [Errno 28] No space left on device"]
    p = _quadopt("plan", "--json", stdout=subprocess.PIPE, preexec_fn=lambda: os.close(1))
    _, err = p.communicate(timeout=120)
    assert p.returncode == 2 and "stdout is closed" in err and "Traceback" not in err
    cp = subprocess.run([sys.executable, "-m", "quadopt", "plan", "--json"], stdout=subprocess.PIPE, text=True,
                        preexec_fn=lambda: os.close(2), timeout=120)
    assert cp.returncode == 0 and json.loads(cp.stdout)["status"] == "solved"


def test_a_stderr_reader_that_leaves_does_not_change_the_outcome(tmp_path: Path) -> None:
    """stderr's reader closed before the command's status line (no path: one line on stderr): the
    exit code is still 3 and, under --json, the object is on stdout; it was a broken-pipe exit."""
    from quadopt.world import World

    sealed = tmp_path / "sealed.json"
    World.from_dict({"bounds": {"extents": [0, 4, 0, 2, 0, 2]}, "blocks": [{"extents": [1.9, 2.1, 0, 2, 0, 2]}],
                     "start": [1, 1, 1], "goal": [3, 1, 1]}).save(sealed)
    for extra in ((), ("--json",)):
        p = _quadopt("plan", "--world", str(sealed), *extra, stdout=subprocess.PIPE)
        p.stderr.close()  # the reader of stderr leaves at once
        out, _ = p.communicate(timeout=120)
        assert p.returncode == 3, (extra, p.returncode, out)
        if extra:
            assert json.loads(out)["status"] == "no_path"


def test_the_safe_stderr_stream_drops_what_it_cannot_write(capsys) -> None:
    """SafeStream: what the stream takes arrives; a closed, missing or full stream raises nothing."""
    import io

    from quadopt.outputs import SafeStream, safe_stderr

    assert safe_stderr.write("seen\n") == 5
    assert capsys.readouterr().err == "seen\n"
    closed = io.StringIO()
    closed.close()
    with open("/dev/full", "w") as full:
        for target in (closed, None, full):
            s = SafeStream(lambda t=target: t)
            assert s.write("x" * 10000) == 10000
            s.flush()
            assert s.isatty() is False
            assert isinstance(s.encoding, str) and s.encoding
    assert SafeStream(lambda: None).encoding == "utf-8"  # a progress bar on it draws its own glyphs


def test_a_broken_pipe_that_is_not_stdout_s_is_bad_input_with_its_json() -> None:
    """A command that meets a broken pipe of its own (a plugin's, a helper process's stdin) while
    stdout is fine: exit 2 and the error object on stdout; exit 141 is only for stdout's reader."""
    code = ("import sys\nfrom quadopt.cli import main\nfrom quadopt.cli import plan as plan_cli\n"
            "def failing(args):\n    raise BrokenPipeError(32, 'Broken pipe')\n"
            "plan_cli._plan = failing\nsys.exit(main(['plan', '--json']))\n")
    cp = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    d = json.loads(cp.stdout)
    assert cp.returncode == 2 and d["exit_code"] == 2, (cp.returncode, cp.stdout, cp.stderr)
    assert "a pipe the command wrote to was closed by its reader" in d["message"]


def test_sigterm_to_any_command_is_an_interrupt_with_its_json() -> None:
    """SIGTERM (a scheduler's stop) to a long `fly --json`: exit 130 and its one JSON object saying
    so, as Ctrl-C gives, not a silent death by the signal."""
    import signal
    import time

    p = _quadopt("-v", "fly", "--controller", "mpc", "--preroll", "600", "--json", stdout=subprocess.PIPE)
    deadline = time.monotonic() + 120
    line = ""
    while time.monotonic() < deadline and "flying" not in line:  # the command runs: its handler is in place
        line = p.stderr.readline()
        assert line or p.poll() is None, "fly ended before it could be stopped"
    p.send_signal(signal.SIGTERM)
    out, _ = p.communicate(timeout=60)
    assert p.returncode == 130
    obj = json.loads(out)
    assert obj["status"] == "interrupted" and obj["exit_code"] == 130 and obj["command"] == "quadopt fly"
