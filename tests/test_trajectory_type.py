"""The core Trajectory type: construction, continuity read off coefficients, time scaling, holds."""

from __future__ import annotations

import numpy as np
import pytest
from _trajectory_checks import jumps

from quadopt.errors import TrajectoryError
from quadopt.trajectory import Trajectory, hover, line, step


def random_pieces(rng: np.random.Generator, n: int = 5, k: int = 7) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(0.2, 2.0, n), rng.normal(size=(n, k + 1, 4))


def test_local_coefficients_round_trip_and_evaluation():
    rng = np.random.default_rng(0)
    dur, c = random_pieces(rng)
    tr = Trajectory.from_local_coefficients(dur, c, t_start=1.5)
    np.testing.assert_array_equal(tr.local_coefficients(), c)
    assert tr.t_start == 1.5 and tr.n_segments == 5 and tr.degree == 7
    np.testing.assert_allclose(tr.duration, dur.sum())
    # inside piece 2 at local time tau, the value is the ascending polynomial
    i, tau = 2, 0.3 * dur[2]
    t = tr.breaks[i] + tau
    expected = np.einsum("p,pd->d", tau ** np.arange(8), c[i])
    np.testing.assert_allclose(tr(t), expected, rtol=1e-12)
    # derivative from the coefficients
    d1 = np.einsum("p,pd->d", np.arange(1, 8) * tau ** np.arange(7), c[i, 1:])
    np.testing.assert_allclose(tr(t, 1), d1, rtol=1e-12)
    assert tr(np.zeros((2, 3)) + t).shape == (2, 3, 4)


def test_continuity_read_off_coefficients_detects_jumps():
    # C1 by construction: piece 2 starts where piece 1 ends with the same slope, not curvature
    c = np.zeros((2, 3, 4))
    c[0, :, 0] = [0.0, 1.0, 0.5]  # x = t + t^2/2 on [0, 1]: ends at 1.5, slope 2, x'' = 1
    c[1, :, 0] = [1.5, 2.0, -1.0]
    tr = Trajectory.from_local_coefficients([1.0, 1.0], c)
    assert jumps(tr, 0).max() == 0 and jumps(tr, 1).max() == 0
    np.testing.assert_allclose(jumps(tr, 2)[0, 0], 3.0)  # 1 - (-2)


def test_time_scaled_scales_derivatives():
    rng = np.random.default_rng(1)
    dur, c = random_pieces(rng)
    tr = Trajectory.from_local_coefficients(dur, c)
    k = 1.7
    slow = tr.time_scaled(k)
    np.testing.assert_allclose(slow.duration, k * tr.duration)
    t = np.linspace(0, tr.duration, 57)
    for nu in range(5):
        np.testing.assert_allclose(slow(k * t, nu), tr(t, nu) / k**nu, rtol=1e-9, atol=1e-9)
    with pytest.raises(TrajectoryError):
        tr.time_scaled(0.0)
    with pytest.raises(TrajectoryError):
        tr.time_scaled(float("nan"))


def test_hold_beyond_the_ends():
    rng = np.random.default_rng(2)
    dur, c = random_pieces(rng)
    tr = Trajectory.from_local_coefficients(dur, c, t_start=1.0)
    before, after = tr(0.0), tr(tr.t_end + 5.0)
    np.testing.assert_allclose(before, tr(tr.t_start))
    np.testing.assert_allclose(after, tr(tr.t_end))
    for nu in (1, 2, 3, 4):
        assert np.all(tr(np.array([0.0, tr.t_end + 1.0]), nu) == 0.0)
    assert np.all(tr(1.0, 9) == 0.0)  # above the degree


def test_invalid_construction_raises():
    with pytest.raises(TrajectoryError):
        Trajectory.from_local_coefficients([1.0, 0.0], np.zeros((2, 2, 4)))
    with pytest.raises(TrajectoryError):
        Trajectory.from_local_coefficients([1.0], np.zeros((1, 2, 3)))
    c = np.zeros((1, 2, 4))
    c[0, 0, 0] = np.nan
    with pytest.raises(TrajectoryError):
        Trajectory.from_local_coefficients([1.0], c)


def test_reference_helpers():
    h = hover([1, 2, 3], 2.0, yaw=0.5)
    np.testing.assert_allclose(h(1.0), [1, 2, 3, 0.5])
    s = step([0, 0, 1], [1, 0, 1], 4.0, t_step=1.0)
    np.testing.assert_allclose(s(0.5)[:3], [0, 0, 1])
    np.testing.assert_allclose(s(2.0)[:3], [1, 0, 1])
    ln = line([0, 0, 0], [2, 0, 0], 2.0)
    np.testing.assert_allclose(ln(1.0, 1)[:3], [1, 0, 0])
    samples = ln.sample(np.linspace(0, 2, 5))
    assert samples.position.shape == (5, 3) and samples.snap.shape == (5, 3)
