"""``quadopt report``, reduced to one maze and two margins: report.md, its figures, Table 1's shape."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import pytest

from quadopt.studies.hardware import HARDWARE_PLANT
from quadopt.studies.lab_report import REPORT_TABLE1, LabReportOptions, write_lab_report

OPTS = LabReportOptions(mazes=("maze1",), margins=(0.3, 0.15), repeats=1, workers=0, progress=False)


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return write_lab_report(out, OPTS)


def _links(md: str) -> list[str]:
    return re.findall(r"\]\(([^)]+)\)", md)


def test_report_md_links_existing_figures(report) -> None:
    md = report.markdown_path.read_text(encoding="utf-8")
    links = _links(md)
    images = [l for l in links if l.endswith(".png")]
    assert len(images) >= 7  # step, and for maze1: 3D, position, velocity, orientation, angular velocity, ...
    for link in links:
        assert (report.out_dir / link).is_file(), link
    for fig in report.figures:
        assert fig.stat().st_size > 5_000 and f"figures/{fig.name}" in md
    for needle in ("Figure 1", "Figure 2", "Figure 3", "Table 1", "7.99 %", "248.63 %", "The claim tested",
                   "hardware-like"):
        assert needle in md, needle


def test_table1_is_finite_and_z_dominates(report) -> None:
    t = report.table1
    assert set(t) == {"x", "y", "z"}
    for pos, vel in t.values():
        assert math.isfinite(pos) and math.isfinite(vel) and pos >= 0 and vel >= 0
    assert t["z"][0] > 3 * max(t["x"][0], t["y"][0])  # as in the report: the altitude offset dominates
    assert t["z"][1] > max(t["x"][1], t["y"][1])
    for a, (rp, rv) in REPORT_TABLE1.items():
        assert f"{rp:.2f} %" in report.table1_text and f"{rv:.2f} %" in report.table1_text


def test_hardware_plant_gives_the_reported_altitude_offset(report) -> None:
    assert 0.10 <= HARDWARE_PLANT.altitude_offset_m() <= 0.15
    hz = report.step["hardware-like z"]
    assert hz.steady_state_error_m == pytest.approx(HARDWARE_PLANT.altitude_offset_m(), rel=0.05)


def test_margin_study_rows(report) -> None:
    rows = {r.margin_m: r for r in report.margins}
    assert set(rows) == {0.3, 0.15}
    assert rows[0.15].pruned_length_m < rows[0.3].pruned_length_m
    assert rows[0.15].flight_time_s < rows[0.3].flight_time_s
    assert all(r.n_success == r.n == 1 for r in rows.values())
    assert (report.out_dir / "margin_study" / "summary.md").is_file()


def test_cli_report_command(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "quadopt", "report", "--out", str(tmp_path), "--mazes", "maze2",
                        "--margins", "0.3", "0.2", "--repeats", "1", "--workers", "0"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "| Z | 18.84 %" in r.stdout and (tmp_path / "report.md").is_file()
    assert (tmp_path / "figures" / "fig04_maze2_3d.png").is_file()


def test_a_reused_folder_reports_only_the_runs_asked_for(tmp_path: Path) -> None:
    """Records left by an earlier ``quadopt report`` with more repeats are not counted again."""
    from dataclasses import replace

    from quadopt.studies.lab_report import _margin_study

    more, _ = _margin_study(replace(OPTS, repeats=2), tmp_path)
    assert all(r.n == 2 for r in more)
    fewer, _ = _margin_study(OPTS, tmp_path)
    assert all(r.n == r.n_success == 1 for r in fewer) and len(fewer) == len(OPTS.margins)


@pytest.mark.parametrize("kw, needle", [
    (dict(mazes=()), "at least one maze"),
    (dict(margins=(0.3, 0.3)), "distinct"),
    (dict(margins=(-0.1,)), ">= 0"),
    (dict(repeats=0), "repeats"),
    (dict(workers=-1), "workers"),
])
def test_bad_options_are_refused_before_any_flight(kw, needle) -> None:
    from dataclasses import replace

    from quadopt.errors import StudyError

    with pytest.raises(StudyError, match=needle):
        replace(OPTS, **kw)
