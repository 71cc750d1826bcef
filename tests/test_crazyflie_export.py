"""Crazyflie (Crazyswarm / uav_trajectories) CSV export: header, round trip, memory warning."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from quadopt import plugin
from quadopt.crazyflie import read_crazyflie_csv, write_crazyflie_csv
from quadopt.errors import TrajectoryError
from quadopt.trajectory import Trajectory
from quadopt.crazyflie import HEADER, MAX_PIECES
from quadopt.crazyflie import crazyflie_rows as to_rows
from quadopt.crazyflie import read_crazyflie_csv as read_csv
from quadopt.crazyflie import write_crazyflie_csv as write_csv
from quadopt.trajectories.synthetic import random_walk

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


def test_warns_beyond_firmware_memory(tmp_path):
    small = plugin.create(plugin.TRAJECTORIES, "minsnap").generate(random_walk(MAX_PIECES, seed=1)).trajectory
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        write_crazyflie_csv(small, tmp_path / "ok.csv")
    big = plugin.create(plugin.TRAJECTORIES, "minsnap").generate(random_walk(MAX_PIECES + 1, seed=1)).trajectory
    with pytest.warns(UserWarning, match="4096-byte"):
        write_crazyflie_csv(big, tmp_path / "big.csv")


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
