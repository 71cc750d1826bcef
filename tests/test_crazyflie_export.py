"""Crazyflie (Crazyswarm / uav_trajectories) CSV export: header, round trip, the firmware's 31-piece limit
(refusal, refit verified on the CSV read back), atomic writes, output checks before the work."""

from __future__ import annotations

import errno
import json
import math
import os
import resource
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
from _trajectory_checks import end_derivative, jumps, start_derivative

from quadopt import plugin
from quadopt.contact import BOUNDS_TOLERANCE_M, CONTACT_RESOLUTION_M, first_contact
from quadopt.crazyflie import (
    HEADER,
    MAX_PIECES,
    ExportError,
    check_export_path,
    export_crazyflie,
    read_crazyflie_csv,
    refit_pieces,
    write_crazyflie_csv,
)
from quadopt.crazyflie import crazyflie_rows as to_rows
from quadopt.crazyflie import read_crazyflie_csv as read_csv
from quadopt.crazyflie import write_crazyflie_csv as write_csv
from quadopt.errors import ParameterError, TrajectoryError
from quadopt.trajectories.synthetic import random_walk
from quadopt.trajectory import Trajectory, hover
from quadopt.world import World

EXPECTED_HEADER = ("Duration,x^0,x^1,x^2,x^3,x^4,x^5,x^6,x^7,y^0,y^1,y^2,y^3,y^4,y^5,y^6,y^7,"
                   "z^0,z^1,z^2,z^3,z^4,z^5,z^6,z^7,yaw^0,yaw^1,yaw^2,yaw^3,yaw^4,yaw^5,yaw^6,yaw^7")


def test_header_and_limits():
    assert HEADER == EXPECTED_HEADER
    assert MAX_PIECES == 31  # 4096 bytes / 132 bytes a piece


@pytest.mark.parametrize("name", ["bangbang", "minsnap", "minjerk"])
def test_round_trip(tmp_path, name):
    w = random_walk(6, seed=4)
    traj = plugin.create(plugin.TRAJECTORIES, name).generate(w, yaw=0.25).trajectory
    path = write_csv(traj, tmp_path / f"{name}.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == EXPECTED_HEADER and len(lines) == traj.n_segments + 1
    back = read_csv(path)
    assert back.degree == 7 and back.n_segments == traj.n_segments
    t = np.linspace(0, traj.duration, 3001)
    for nu in range(3):
        assert np.abs(back(t, nu) - traj(t, nu)).max() < 1e-6
    np.testing.assert_allclose(back.durations, traj.durations, rtol=1e-15)


def test_rows_are_zero_padded_ascending_powers():
    w = np.array([[0, 0, 1.0], [1.0, 0, 1.0]])
    traj = plugin.create(plugin.TRAJECTORIES, "bangbang").generate(w).trajectory
    rows = to_rows(traj)
    assert rows.shape == (2, 33)
    # first piece: x = 0 + 0 t + (a/2) t^2, nothing above t^2; z = 1
    np.testing.assert_allclose(rows[0, 1:9], [0, 0, 0.75, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(rows[0, 17:25], [1, 0, 0, 0, 0, 0, 0, 0])


def test_refuses_beyond_firmware_memory(tmp_path):
    small = plugin.create(plugin.TRAJECTORIES, "minsnap").generate(random_walk(MAX_PIECES, seed=1)).trajectory
    assert small.n_segments == MAX_PIECES
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_crazyflie_csv(small, tmp_path / "ok.csv")
    assert read_csv(tmp_path / "ok.csv").n_segments == MAX_PIECES
    big = plugin.create(plugin.TRAJECTORIES, "minsnap").generate(random_walk(MAX_PIECES + 1, seed=1)).trajectory
    for write in (write_crazyflie_csv, export_crazyflie):
        with pytest.raises(TrajectoryError, match=r"32 pieces .* 31 .*fewer waypoints.*refit"):
            write(big, tmp_path / "big.csv")
        assert not (tmp_path / "big.csv").exists()
    assert read_csv(write_crazyflie_csv(big, tmp_path / "any.csv", max_pieces=None)).n_segments == 32
    assert sorted(p.name for p in tmp_path.iterdir()) == ["any.csv", "ok.csv"]  # no temporary files left


def test_degree_above_seven_is_refused(tmp_path):
    traj = Trajectory.from_local_coefficients([1.0], np.zeros((1, 9, 4)))
    with pytest.raises(TrajectoryError, match="degree 8"):
        write_crazyflie_csv(traj, tmp_path / "x.csv")


def test_reader_accepts_uav_trajectories_style_and_rejects_garbage(tmp_path):
    p = tmp_path / "u.csv"
    p.write_text("# duration," + EXPECTED_HEADER.split(",", 1)[1] + ",\n" + ",".join(["1.5"] + ["0"] * 32) + ",\n")
    tr = read_crazyflie_csv(p)
    assert tr.duration == 1.5
    bad = tmp_path / "bad.csv"
    bad.write_text("time,x\n1,2\n")
    with pytest.raises(TrajectoryError, match="header"):
        read_crazyflie_csv(bad)
    bad.write_text(EXPECTED_HEADER + "\n" + ",".join(["0"] * 33) + "\n")
    with pytest.raises(TrajectoryError, match="duration"):
        read_crazyflie_csv(bad)
    bad.write_text(EXPECTED_HEADER + "\n1,2,3\n")
    with pytest.raises(TrajectoryError, match="33"):
        read_crazyflie_csv(bad)
    with pytest.raises(TrajectoryError, match="cannot read"):
        read_crazyflie_csv(tmp_path / "missing.csv")


# ---------------------------------------------------------------------------- refit
def dense_deviation(a: Trajectory, b: Trajectory) -> float:
    """Independent of the library's sampling: 200001 uniform times and every breakpoint of both, m."""
    t = np.unique(np.concatenate([np.linspace(a.t_start, a.t_end, 200001), a.breaks, b.breaks]))
    return float(np.max(np.linalg.norm(a.position(t) - b.position(t), axis=1)))


@pytest.mark.parametrize("name, n, tol", [("minsnap", 45, 0.03), ("bangbang", 32, 0.05)])
def test_refit_fits_the_memory_within_tolerance_checked_on_the_csv(tmp_path, name, n, tol):
    traj = plugin.create(plugin.TRAJECTORIES, name).generate(random_walk(n, seed=1)).trajectory
    assert traj.n_segments > MAX_PIECES
    res = export_crazyflie(traj, tmp_path / "cf.csv", refit_tolerance_m=tol)
    back = read_csv(tmp_path / "cf.csv")
    assert res.refit and back.n_segments == res.n_pieces <= MAX_PIECES and back.degree == 7
    assert back.duration == pytest.approx(traj.duration, rel=1e-12)
    dev = dense_deviation(back, traj)
    assert dev <= tol
    assert res.max_deviation_m == pytest.approx(dev, rel=1e-3)  # the library measured what the file holds
    assert res.float32_deviation_m <= tol + 1e-4
    scale = np.abs(back.local_coefficients()).max()
    for nu in range(4):  # continuous up to jerk, read off the coefficients
        assert jumps(back, nu)[:, :3].max() < 1e-9 * max(1.0, scale), nu
    for nu in (1, 2, 3):  # at rest at both ends
        assert np.abs(start_derivative(back, nu)[:3]).max() < 1e-9
        assert np.abs(end_derivative(back, nu)[:3]).max() < 1e-9
    np.testing.assert_allclose(back.position(np.array([0.0, back.duration])), traj.position(traj.breaks[[0, -1]]),
                               atol=1e-9)


def test_refit_that_cannot_meet_the_tolerance_is_refused(tmp_path):
    traj = plugin.create(plugin.TRAJECTORIES, "minsnap").generate(random_walk(45, seed=1)).trajectory
    fit = refit_pieces(traj, MAX_PIECES, 1e-4)
    assert not fit.success and fit.trajectory is None and fit.max_deviation_m > 1e-4 and fit.n_pieces == MAX_PIECES
    with pytest.raises(TrajectoryError, match="tolerance"):
        export_crazyflie(traj, tmp_path / "cf.csv", refit_tolerance_m=1e-4)
    assert list(tmp_path.iterdir()) == []
    assert refit_pieces(traj, 60, 1e-4).trajectory is traj  # few enough pieces: unchanged
    with pytest.raises(TrajectoryError, match="tolerance_m"):
        refit_pieces(traj, 31, 0.0)


# ---------------------------------------------------------------------------- atomic writes
@pytest.fixture
def walk_traj():
    return plugin.create(plugin.TRAJECTORIES, "minsnap").generate(random_walk(5, seed=2)).trajectory


def test_full_disk_leaves_the_old_file_and_no_partial_one(tmp_path, walk_traj, monkeypatch):
    target = tmp_path / "cf.csv"
    target.write_text("previous flight\n")

    def full(fd):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "fsync", full)
    with pytest.raises(ExportError, match="No space left"):
        export_crazyflie(walk_traj, target)
    assert target.read_text() == "previous flight\n"
    assert [p.name for p in tmp_path.iterdir()] == ["cf.csv"]
    monkeypatch.undo()
    export_crazyflie(walk_traj, target)
    assert read_csv(target).n_segments == walk_traj.n_segments


def test_file_size_limit_in_the_real_cli_writes_nothing(tmp_path):
    """A write that fails half-way (RLIMIT_FSIZE: EFBIG after 2000 bytes, as a full disk would):
    exit 2, one line, no file, no temporary file."""
    w = tmp_path / "w.json"
    w.write_text(json.dumps(random_walk(8, seed=3).tolist()))
    out = tmp_path / "out" / "cf.csv"
    out.parent.mkdir()

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (2000, 2000))

    warm = subprocess.run([sys.executable, "-m", "quadopt", "trajectory", "--waypoints", str(w), "--export-crazyflie",
                           str(tmp_path / "warm.csv")], capture_output=True, text=True, timeout=300)
    assert warm.returncode == 0, warm.stderr  # numba's cache written (the limit would stop its writes too)
    (tmp_path / "warm.csv").unlink()

    res = subprocess.run([sys.executable, "-m", "quadopt", "trajectory", "--waypoints", str(w),
                          "--export-crazyflie", str(out)], capture_output=True, text=True, preexec_fn=limit,
                         timeout=120)
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and str(out) in res.stderr and "File too large" in res.stderr
    assert list(out.parent.iterdir()) == []


# ---------------------------------------------------------------------------- output checks before the work
@pytest.fixture
def read_only_dir(tmp_path):
    """A folder nobody may create files in (:func:`conftest.read_only`)."""
    from conftest import read_only

    d = tmp_path / "ro"
    d.mkdir()
    with read_only(d):
        yield d


@pytest.fixture
def no_work(monkeypatch):
    """Fail the test if planning, flying or generation starts."""
    import quadopt.pipeline

    def forbidden(*args, **kwargs):
        raise AssertionError("the work started before the output path was checked")

    monkeypatch.setattr(quadopt.pipeline, "fly", forbidden)
    monkeypatch.setattr(plugin, "create", forbidden)


@pytest.mark.parametrize("command", ["fly", "trajectory"])
@pytest.mark.parametrize("case", ["missing folder", "a folder", "read-only folder"])
def test_unwritable_export_path_exits_2_before_the_work(tmp_path, capsys, no_work, request, command, case):
    from quadopt.cli import main

    target = {"missing folder": lambda: tmp_path / "nowhere" / "cf.csv",
              "a folder": lambda: tmp_path,
              "read-only folder": lambda: request.getfixturevalue("read_only_dir") / "cf.csv"}[case]()
    problem = {"missing folder": "does not exist", "a folder": "is a folder", "read-only folder": "not writable"}[case]
    w = tmp_path / "w.json"
    w.write_text(json.dumps([[0, 0, 1], [1, 0, 1]]))
    args = ["fly"] if command == "fly" else ["trajectory", "--waypoints", str(w)]
    assert main(args + ["--export-crazyflie", str(target)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--export-crazyflie {target}" in err and problem in err, err


def test_an_output_that_is_the_commands_input_is_refused_before_the_work(tmp_path, capsys, no_work):
    """--export-crazyflie (and plan's --plot) naming the world or waypoints file, directly or through
    a link: exit 2, the input left as it was."""
    import quadopt
    from quadopt.cli import main

    world = tmp_path / "w.json"
    world.write_text((Path(quadopt.__file__).parent / "worlds" / "maze1.json").read_text())
    wps = tmp_path / "wp.json"
    wps.write_text(json.dumps([[0, 0, 1], [1, 0, 1]]))
    link = tmp_path / "link.json"
    link.symlink_to(world)
    before = {p: p.read_bytes() for p in (world, wps)}
    for argv, target in ((["fly", "--world", str(world), "--export-crazyflie"], world),
                         (["fly", "--world", str(world), "--export-crazyflie"], link),
                         (["trajectory", "--waypoints", str(wps), "--export-crazyflie"], wps)):
        assert main([*argv, str(target)]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "is the input file" in err, err
    assert main(["plan", "--world", str(world), "--plot", str(link)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert {p: p.read_bytes() for p in (world, wps)} == before


def test_check_export_path_accepts_a_new_or_existing_file(tmp_path):
    assert check_export_path(tmp_path / "new.csv") == tmp_path / "new.csv"
    (tmp_path / "old.csv").write_text("x")
    assert check_export_path(tmp_path / "old.csv") == tmp_path / "old.csv"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["old.csv"]  # the probe is gone


def test_cli_refuses_then_refits(tmp_path, capsys):
    from quadopt.cli import main

    w = tmp_path / "w.json"
    w.write_text(json.dumps(random_walk(45, seed=1).tolist()))
    csv = tmp_path / "cf.csv"
    args = ["trajectory", "--waypoints", str(w), "--export-crazyflie", str(csv)]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "45 pieces" in err and "--export-crazyflie-refit" in err
    assert not csv.exists()
    assert main(args + ["--export-crazyflie-refit", "0.03", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["export_crazyflie_refit"] is True and out["export_crazyflie_pieces"] <= MAX_PIECES
    assert math.isfinite(out["export_crazyflie_max_deviation_m"]) and out["export_crazyflie_max_deviation_m"] <= 0.03
    assert read_csv(csv).n_segments == out["export_crazyflie_pieces"]
    assert main(["trajectory", "--waypoints", str(w), "--export-crazyflie-refit", "0.03"]) == 2
    assert "needs --export-crazyflie" in capsys.readouterr().err


def test_a_device_or_fifo_is_refused_and_a_symlink_written_through(tmp_path, capsys, walk_traj):
    """os.replace would put a regular file where /dev/full or a FIFO was: refused; a link keeps being a link."""
    from quadopt.cli import main
    from quadopt.outputs import write_text

    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    for target in (fifo, Path("/dev/full"), Path("/dev/null")):
        if not target.exists():
            continue
        assert main(["fly", "--export-crazyflie", str(target)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "not a regular file" in err, err
        assert not target.is_file()  # still the device or the FIFO
    real = tmp_path / "real.csv"
    real.write_text("old")
    link = tmp_path / "link.csv"
    link.symlink_to(real)
    write_text(link, "new")
    assert link.is_symlink() and real.read_text() == "new"


def test_first_contact_finds_a_thin_wall_between_samples_and_passes_a_near_miss() -> None:
    """Analytic geometry: a straight flight along x at y = 1 through a zero-thickness wall at
    x = 2.0015 (between two first-pass samples 5 mm apart) is caught at the wall; the same
    flight beside a wall ending 1 cm short of its path is not."""
    line = Trajectory.from_local_coefficients(np.array([4.0]), np.array([[[0.0, 1.0, 1.0, 0.0], [1.0, 0.0, 0.0, 0.0]]]))
    wall = World.from_dict({"bounds": {"extents": [-1, 5, -1, 3, 0, 2]},
                            "blocks": [{"extents": [2.0015, 2.0015, 0, 3, 0, 2]}]})
    hit = first_contact(line, wall)
    assert hit is not None and not hit.leaves_bounds
    assert hit.position[0] == pytest.approx(2.0015, abs=1e-6) and hit.t == pytest.approx(hit.position[0])
    assert 0 <= hit.clearance_m <= CONTACT_RESOLUTION_M and "meets a block" in hit.describe(wall)
    beside = World.from_dict({"bounds": {"extents": [-1, 5, -1, 3, 0, 2]},
                              "blocks": [{"extents": [2.0, 2.1, 1.01, 3, 0, 2]}]})
    assert first_contact(line, beside) is None


def _rest_to_rest(start: list[float], end: list[float], duration: float) -> Trajectory:
    """The quintic minimum-jerk move, at rest at both ends: p = a + (b - a)(10 s^3 - 15 s^4 + 6 s^5)."""
    a, d = np.array(start), np.array(end) - np.array(start)
    c = np.zeros((1, 6, 4))
    c[0, 0, :3] = a
    for k, w in ((3, 10.0), (4, -15.0), (5, 6.0)):
        c[0, k, :3] = w * d / duration ** k
    return Trajectory.from_local_coefficients(np.array([duration]), c)


def test_first_contact_lets_a_flight_start_and_end_on_a_bound_face() -> None:
    """The course worlds start on a bound face: a flight from rest on x = 0 (the lower bound) to
    rest on the upper face z = 2 keeps inside the closed bounds, past a block 5 cm off its line,
    so it is clear; the same flight with the block on its line meets it."""
    move = _rest_to_rest([0.0, 1.0, 1.0], [3.0, 1.0, 2.0], 4.0)
    bounds = {"extents": [0, 3, 0, 2, 0, 2]}
    aside = World.from_dict({"bounds": bounds, "blocks": [{"extents": [1.0, 1.2, 1.05, 2, 0, 2]}]})
    assert first_contact(move, aside) is None
    across = World.from_dict({"bounds": bounds, "blocks": [{"extents": [1.0, 1.2, 0.9, 2, 0, 2]}]})
    hit = first_contact(move, across)
    assert hit is not None and not hit.leaves_bounds and hit.position[0] == pytest.approx(1.0, abs=1e-6)
    assert hit.clearance_m < 0 and "enters a block" in hit.describe(across)


def test_first_contact_finds_a_bound_left_between_samples_exactly() -> None:
    """z(t) = 1 + 4 h t (1 - t) on t in [0, 1] peaks at 1 + h at t = 0.5 (analytic): with h = 1.00001
    it leaves the upper bound z = 2 by 10 µm there (first crossing the face at t < 0.5), which no 5 mm
    sampling need see; with
    h = 0.99999 it stays 10 µm inside and is clear."""
    def arc(h: float) -> Trajectory:
        c = np.zeros((1, 3, 4))
        c[0, 0] = [0.5, 1.0, 1.0, 0.0]
        c[0, 1, 2], c[0, 2, 2] = 4 * h, -4 * h
        return Trajectory.from_local_coefficients(np.array([1.0]), c)
    world = World.from_dict({"bounds": {"extents": [0, 1, 0, 2, 0, 2]}})
    hit = first_contact(arc(1.00001), world)  # crosses the face (by the 1 um tolerance) just before the peak
    assert hit is not None and hit.leaves_bounds and 0.49 < hit.t < 0.5
    assert hit.position[2] == pytest.approx(2 + BOUNDS_TOLERANCE_M, abs=1e-9)
    assert hit.clearance_m == pytest.approx(-1e-5, rel=1e-6) and "leaves the bounds" in hit.describe(world)
    assert first_contact(arc(0.99999), world) is None


def test_first_contact_is_never_later_than_a_dense_sample_finds_and_never_claims_a_clear_path() -> None:
    """Second method, brute force: random quintic flights aimed through or beside random blocks. Where 200,000
    samples find the path inside a block, first_contact reports a contact no later; where it
    reports a block contact, the path is within its resolution of a block then; where it reports
    none, no dense sample is inside a block or out of bounds."""
    rng = np.random.default_rng(7)
    found = clear = 0
    for _ in range(40):
        blocks = []
        for _ in range(2):
            lo = rng.uniform([0.5, 0.5, 0.0], [4.0, 4.0, 1.0])
            blocks.append({"extents": [lo[0], lo[0] + rng.uniform(0.05, 0.4), lo[1], lo[1] + rng.uniform(0.05, 0.4),
                                       lo[2], lo[2] + rng.uniform(0.1, 1.0)]})
        world = World.from_dict({"bounds": {"extents": [0, 5, 0, 5, 0, 2]}, "blocks": blocks})
        start = rng.uniform([0, 0, 0.2], [5, 5, 1.8])
        b = blocks[0]["extents"]
        aim = np.array([(b[0] + b[1]) / 2, (b[2] + b[3]) / 2, (b[4] + b[5]) / 2]) + rng.uniform(-0.4, 0.4, 3)
        end = np.clip(start + 2.0 * (aim - start), [0, 0, 0], [5, 5, 2])  # past a block, through or beside it
        move = _rest_to_rest(list(start), list(end), float(rng.uniform(2.0, 6.0)))
        t = np.linspace(move.t_start, move.t_end, 200_001)
        c = world.clearance(move.position(t))
        hit = first_contact(move, world)
        if hit is None:
            assert (c >= -BOUNDS_TOLERANCE_M).all()
            clear += 1
            continue
        found += 1
        inside = np.flatnonzero(c < -1e-9)
        assert inside.size == 0 or hit.t <= t[inside[0]] + 1e-12
        if not hit.leaves_bounds:  # the contact point is on (within the resolution of) a block
            assert world.clearance(move.position(hit.t), bounds=False) <= CONTACT_RESOLUTION_M * 1.01
    assert found >= 8 and clear >= 8, (found, clear)  # both branches were exercised


def _polyline(points: list[list[float]], durations: list[float]) -> Trajectory:
    """Straight pieces between ``points`` in ``durations``: the velocity jumps at every breakpoint."""
    p = np.asarray(points, dtype=float)
    c = np.zeros((len(durations), 2, 4))
    c[:, 0, :3] = p[:-1]
    c[:, 1, :3] = (p[1:] - p[:-1]) / np.asarray(durations)[:, None]
    return Trajectory.from_local_coefficients(np.asarray(durations, dtype=float), c)


def test_first_contact_sees_a_thin_wall_just_after_a_jump_in_velocity() -> None:
    """1 cm at 1 cm/s, then 1 m at 1 m/s: a 10 um wall just past the breakpoint. A speed bound taken
    across the breakpoint (slow before, fast after) missed it in 194 of 200 cases; checked piece by
    piece it is found every time, no later than 2 million samples find it."""
    for d0 in np.linspace(1.0, 1.01, 25):
        move = _polyline([[0, 0, 0], [0.01, 0, 0], [1.01, 0, 0]], [d0, 1.0])
        x = 0.01 + 0.0012 + 0.001 * (d0 - 1.0) * 100
        world = World.from_dict({"bounds": {"extents": [-1, 2, -1, 1, -1, 1]},
                                 "blocks": [{"extents": [x - 5e-6, x + 5e-6, -0.5, 0.5, -0.5, 0.5]}]})
        hit = first_contact(move, world)
        t = np.linspace(0.0, move.t_end, 2_000_001)
        inside = np.flatnonzero(world.clearance(move.position(t), bounds=False) < 0)
        assert hit is not None and inside.size and hit.t <= t[inside[0]] and hit.position[0] == \
            pytest.approx(x - 5e-6, abs=1e-6), (d0, hit)


def test_first_contact_sees_both_sides_of_a_jump_in_position() -> None:
    """Trajectories may jump at a breakpoint: a hold inside a block between two holds outside it is
    met at its start (clearance -0.25 m, analytic); a piece that leaves the bounds only towards its
    right end (x = 2 t reaches 2, the bound is 1.5) before jumping back is caught where it crosses
    the face, t = 0.75 s."""
    world = World.from_dict({"bounds": {"extents": [-2, 2, -2, 2, 0, 2]},
                             "blocks": [{"extents": [0.5, 1.0, -0.5, 0.5, 0, 1]}]})
    c = np.zeros((3, 1, 4))
    c[:, 0, :3] = [[0, 0, 0.5], [0.75, 0, 0.5], [1.5, 0, 0.5]]
    hit = first_contact(Trajectory.from_local_coefficients([1.0, 1.0, 1.0], c), world)
    assert hit is not None and hit.t == 1.0 and hit.clearance_m == pytest.approx(-0.25)
    c = np.zeros((2, 2, 4))
    c[0, 1, 0], c[1, 0, 0] = 2.0, 0.5
    hit = first_contact(Trajectory.from_local_coefficients([1.0, 1.0], c),
                        World.from_dict({"bounds": {"extents": [-1, 1.5, -1, 1, -1, 1]}}))
    assert hit is not None and hit.leaves_bounds and hit.t == pytest.approx(0.75, abs=1e-6)
    assert hit.clearance_m == pytest.approx(-0.5)


def test_first_contact_reports_where_a_bound_is_crossed_not_where_the_path_peaks() -> None:
    """x = 2 t - t^2 / 3 peaks at 3 m at t = 3 s; with the bound at 1.5 m it crosses the face at
    t = 3 - sqrt(4.5) = 0.879 s (analytic), not at the peak."""
    c = np.zeros((1, 3, 4))
    c[0, 1, 0], c[0, 2, 0] = 2.0, -1.0 / 3.0
    hit = first_contact(Trajectory.from_local_coefficients([6.0], c),
                        World.from_dict({"bounds": {"extents": [-1, 1.5, -1, 1, -1, 1]}}))
    assert hit is not None and hit.leaves_bounds and hit.t == pytest.approx(3 - math.sqrt(4.5), abs=1e-5)
    assert hit.clearance_m == pytest.approx(-1.5)


def test_first_contact_work_is_bounded_along_a_face(monkeypatch) -> None:
    """A line 0.2 um above a block's top for 3 m cannot be proven clear at 0.1 um resolution within
    the probe budget: it is reported as not proven clear (no unbounded halving: 4 GB before), while
    10 um above it is proven clear and a line resting on the face (5.6e-17 m above) meets it."""
    import quadopt.contact as contact
    from quadopt.trajectory import line as straight

    monkeypatch.setattr(contact, "MAX_PROBES", 300_000)
    world = World.from_dict({"bounds": {"extents": [-1, 20, -1, 1, 0, 1]},
                             "blocks": [{"extents": [0, 20, -1, 1, 0, 0.3]}]})
    hit = first_contact(straight([0, 0, 0.3 + 2e-7], [3, 0, 0.3 + 2e-7], 1.5), world)
    assert hit is not None and not hit.proven and "not proven clear" in hit.describe(world)
    assert first_contact(straight([0, 0, 0.3 + 1e-5], [3, 0, 0.3 + 1e-5], 1.5), world) is None
    hit = first_contact(straight([0, 0, 0.1 + 0.2], [3, 0, 0.1 + 0.2], 1.5), world)
    assert hit is not None and hit.proven and hit.t == 0.0


def test_first_contact_of_a_hover_and_a_bad_step() -> None:
    """A hover has no speed: clear outside blocks, met at its start inside one; a step that is not
    a positive number of metres is a ParameterError."""
    world = World.from_dict({"bounds": {"extents": [0, 2, 0, 2, 0, 2]}, "blocks": [{"extents": [1, 2, 1, 2, 0, 2]}]})
    assert first_contact(hover([0.5, 0.5, 1.0], 3.0), world) is None
    hit = first_contact(hover([1.5, 1.5, 1.0], 3.0), world)
    assert hit is not None and hit.t == 0.0 and hit.clearance_m == pytest.approx(-0.5)
    for bad in (0.0, -1.0, float("nan"), "5"):
        with pytest.raises(ParameterError, match="step_m"):
            first_contact(hover([0.5, 0.5, 1.0], 3.0), world, step_m=bad)  # type: ignore[arg-type]
