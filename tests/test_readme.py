"""The README states what the code does: its Python example runs and prints what it says, its
tables list every JSON metric key, exit code and command there is."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from quadopt import cli
from quadopt.metrics import METRIC_KEYS

README = Path(__file__).resolve().parents[1] / "README.md"
TEXT = README.read_text(encoding="utf-8")


def _section(title: str) -> str:
    return TEXT.split(f"## {title}\n", 1)[1].split("\n## ", 1)[0]


def test_the_python_example_runs_and_prints_what_the_readme_says(tmp_path: Path) -> None:
    section = _section("Python API")
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    claimed = re.search(r"prints `(.*?)` and `(.*?)`", section.replace("\n", " ")).groups()
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1"}  # IPOPT's linear algebra, pinned
    r = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                       env=env)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == list(claimed)
    assert (tmp_path / "positions.png").stat().st_size > 5_000


def test_the_json_table_lists_every_metric_key_in_order() -> None:
    rows = re.findall(r"^\| `(\w+)` \|", _section("Commands"), re.M)
    assert tuple(rows) == METRIC_KEYS


def test_the_exit_code_table_has_every_code_the_cli_returns() -> None:
    codes = {int(c) for c in re.findall(r"^\| (\d+) \|", _section("Commands"), re.M)}
    exits = {v for k, v in vars(cli).items() if k.startswith("EXIT_")}  # every code the CLI names
    assert len(exits) >= 6 and codes == exits | {130}  # 130: KeyboardInterrupt's, returned as a literal


def test_the_command_table_names_every_command_and_only_those() -> None:
    parser = cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    table = _section("Commands").split("**Exit codes**")[0]
    named = set(re.findall(r"`quadopt (\w+)", table)) | set(re.findall(r" / `(\w+)`", table))
    assert named == set(sub.choices)


def test_every_shipped_study_has_its_readme_entry() -> None:
    from quadopt.studies.spec import shipped_specs

    entries = re.findall(r"^\| `(\w+)` \(\d+", _section("Shipped studies"), re.M)
    assert sorted(entries) == sorted(shipped_specs())


def test_the_study_spec_example_is_a_valid_spec() -> None:
    """The README's study-spec block passes the spec checks (its own world file swapped for a shipped one)."""
    import tomllib

    from quadopt.studies.spec import spec_from_mapping

    text = README.read_text(encoding="utf-8")
    block = text.split("**A study spec**")[1].split("```toml")[1].split("```")[0]
    spec = spec_from_mapping(tomllib.loads(block.replace("my_world.json", "maze2")), source="<README>")
    assert spec.n_runs == 2 * 2 * 2 * 2 * 2 * 2 * 3
    swept = {"margin", "accel", "plant.mocap_latency_s", "controller_params.feedforward"}
    assert swept <= set(spec.swept_keys)
