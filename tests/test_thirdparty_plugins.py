"""Plugins of a separate distribution, installed for the test, are found, listed, flown from the
CLI and pass the shipped property suite. The plugins are the examples of the authors' pages
(planners/README.md, trajectories/README.md, quadopt/controllers/README.md), read from them,
so those pages stay true."""

from __future__ import annotations

import base64
import hashlib
import json
import os
import re
import subprocess
import sys
import warnings
import zipfile
from pathlib import Path

import pytest

from quadopt import plugin
from quadopt.testing import check_controller, check_generator, check_planner

REPO = Path(__file__).resolve().parents[1]
NAME, VERSION = "quadopt_example_plugins", "0.0.1"
PAGES = {"planners/README.md": "quadopt.planners", "trajectories/README.md": "quadopt.trajectories",
         "quadopt/controllers/README.md": "quadopt.controllers"}

BROKEN = 'raise ImportError("qtp_broken needs a library that is not installed")\n'
NOSPEC = 'class NoSpec:\n    """Registered, but without a spec: skipped with a warning."""\n'


def _examples() -> tuple[dict[str, str], str]:
    """The README examples (``# file: pkg/module.py`` blocks) and their entry points."""
    files: dict[str, str] = {}
    groups: dict[str, list[str]] = {}
    for page, group in PAGES.items():
        text = (REPO / page).read_text(encoding="utf-8")
        blocks = re.findall(r"```python\n# file: (\S+)\n(.*?)```", text, flags=re.S)
        assert blocks, f"{page} has no example block"
        for path, code in blocks:
            files[path] = code
            pkg = path.split("/")[0]
            files.setdefault(f"{pkg}/__init__.py", "")
        toml = re.findall(rf'\[project\.entry-points\."{re.escape(group)}"\]\n(.*?)\n```', text, flags=re.S)
        assert toml, f"{page} has no entry-point block"
        groups[group] = [line.replace(" = ", " = ").replace('"', "") for line in toml[0].strip().splitlines()]
    groups["quadopt.planners"] += ["test-broken = qtp_broken:Planner", "test-nospec = qtp_nospec:NoSpec"]
    eps = "".join(f"[{g}]\n" + "\n".join(lines) + "\n\n" for g, lines in groups.items())
    files.update({"qtp_broken.py": BROKEN, "qtp_nospec.py": NOSPEC})
    return files, eps


def _build_wheel(out: Path) -> Path:
    """A pure-Python wheel written by hand (PEP 427): no network, no particular setuptools."""
    files, eps = _examples()
    dist = f"{NAME}-{VERSION}.dist-info"
    files = {**files,
             f"{dist}/METADATA": f"Metadata-Version: 2.1\nName: {NAME.replace('_', '-')}\nVersion: {VERSION}\n",
             f"{dist}/WHEEL": "Wheel-Version: 1.0\nGenerator: quadopt-tests\nRoot-Is-Purelib: true\n"
                              "Tag: py3-none-any\n",
             f"{dist}/entry_points.txt": eps}
    record = []
    for name, text in files.items():
        data = text.encode()
        digest = base64.urlsafe_b64encode(hashlib.sha256(data).digest()).rstrip(b"=").decode()
        record.append(f"{name},sha256={digest},{len(data)}")
    files[f"{dist}/RECORD"] = "\n".join(record + [f"{dist}/RECORD,,"]) + "\n"
    wheel = out / f"{NAME}-{VERSION}-py3-none-any.whl"
    with zipfile.ZipFile(wheel, "w") as z:
        for name, text in files.items():
            z.writestr(name, text)
    return wheel


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The example distribution installed by pip into a folder of its own."""
    wheel = _build_wheel(tmp_path_factory.mktemp("dist"))
    target = tmp_path_factory.mktemp("site")
    cp = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--no-index", "--quiet",
                         "--disable-pip-version-check", "--target", str(target), str(wheel)],
                        capture_output=True, text=True, timeout=300)
    assert cp.returncode == 0, cp.stderr
    return target


def _quadopt(site: Path, *argv: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(site)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return subprocess.run([sys.executable, "-m", "quadopt", *argv], capture_output=True, text=True, env=env,
                          timeout=300, cwd=cwd)


@pytest.mark.parametrize("command, name", [("planners", "roadmap"), ("trajectories", "cubic"),
                                           ("controllers", "pd")])
def test_listed_by_the_cli(site, command, name):
    cp = _quadopt(site, command, "--json")
    assert cp.returncode == 0, cp.stderr
    listed = {p["name"]: p for p in json.loads(cp.stdout)[command]}
    assert name in listed and listed[name]["params"]
    if command == "planners":
        assert "astar" in listed and "test-broken" not in listed and "test-nospec" not in listed
        assert "'test-broken'" in cp.stderr and "qtp_broken needs a library" in cp.stderr
        assert "'test-nospec'" in cp.stderr and "no 'spec' attribute" in cp.stderr


def test_flown_from_the_cli(site):
    cp = _quadopt(site, "plan", "--planner", "roadmap", "--param", "samples=2000", "--json")
    assert cp.returncode == 0, cp.stderr
    d = json.loads(cp.stdout)
    assert d["status"] == "solved" and d["planner"] == "roadmap" and d["n_waypoints"] >= 3
    cp = _quadopt(site, "fly", "--planner", "roadmap", "--trajectory", "cubic", "--controller", "pd",
                  "--controller-param", "kp=8", "--json")
    assert cp.returncode == 0, cp.stderr
    d = json.loads(cp.stdout)
    assert (d["status"], d["planner"], d["trajectory"], d["controller"]) == ("success", "roadmap", "cubic", "pd")
    assert d["controller_params"] == {"kp": 8.0, "kd": 5.0} and d["max_position_error_m"] < 0.1
    assert d["controller_solve_time_median_s"] > 0  # a Python-path controller is timed
    cp = _quadopt(site, "plan", "--planner", "test-broken")
    assert cp.returncode == 2 and "failed to load" in cp.stderr and "Traceback" not in cp.stderr


def test_pass_the_property_suite_in_process(site, monkeypatch):
    monkeypatch.syspath_prepend(str(site))
    plugin.clear_cache()
    try:
        with pytest.warns(RuntimeWarning) as caught:
            assert "roadmap" in plugin.names(plugin.PLANNERS)
        assert "'test-broken'" in " ".join(str(w.message) for w in caught)
        check_planner("roadmap")
        check_generator("cubic")
        check_controller("pd")
    finally:
        monkeypatch.undo()
        plugin.clear_cache()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            assert "roadmap" not in plugin.names(plugin.PLANNERS)


def test_a_users_own_planners_py_does_not_shadow_quadopts(site, tmp_path):
    """A notebook folder holding planners.py, trajectories.py and studies.py: quadopt's plugins
    are quadopt.planners etc., so neither the CLI nor the API is affected."""
    for name in ("planners", "trajectories", "studies", "controllers"):
        (tmp_path / f"{name}.py").write_text("raise ImportError('a user module, not quadopt')\n")
    cp = _quadopt(site, "fly", "--json", cwd=tmp_path)
    assert cp.returncode == 0, cp.stderr
    assert json.loads(cp.stdout)["status"] == "success"
    code = ("import quadopt, sys; sys.path.insert(0, '.'); "
            "r = quadopt.fly(quadopt.FlyConfig(trajectory='bangbang')); print(r.status.value)")
    cp = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert cp.returncode == 0 and cp.stdout.strip() == "success", cp.stderr


def test_the_controller_pages_studies_are_accepted(site, tmp_path):
    """The studies quadopt/controllers/README.md shows for its pd example pass ``study run --dry-run``."""
    text = (REPO / "quadopt/controllers/README.md").read_text(encoding="utf-8")
    specs = re.findall(r"```toml\n# study: (\S+)\n(.*?)```", text, flags=re.S)
    assert [name for name, _ in specs] == ["compare", "sweep"]
    for name, body in specs:
        path = tmp_path / f"{name}.toml"
        path.write_text(body, encoding="utf-8")
        cp = _quadopt(site, "study", "run", str(path), "--dry-run", "--json")
        assert cp.returncode == 0, cp.stderr
        assert json.loads(cp.stdout)["n_runs"] == 2  # two controllers, or two gains
