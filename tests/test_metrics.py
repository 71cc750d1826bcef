"""Step and tracking metrics against closed-form responses."""

from __future__ import annotations

import numpy as np
import pytest

from quadopt.errors import ParameterError
from quadopt.metrics import step_info, tracking_errors


def test_first_order_step() -> None:
    tau = 0.4
    t = np.linspace(0, 10, 20001)
    y = 2.0 + 3.0 * (1 - np.exp(-t / tau))
    i = step_info(t, y, reference=5.0)
    assert i.rise_time_s == pytest.approx(tau * np.log(9), abs=1e-3)
    assert i.settling_time_s == pytest.approx(tau * np.log(50), abs=1e-3)
    assert i.overshoot_pct < 1e-6  # monotone: only the window mean lies below the peak
    assert i.steady_state_error_m == pytest.approx(0.0, abs=1e-9)


def test_underdamped_overshoot_and_peak() -> None:
    zeta, wn = 0.3, 2.0
    wd = wn * np.sqrt(1 - zeta**2)
    t = np.linspace(0, 30, 60001)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2) * np.sin(wd * t))
    i = step_info(t, y, reference=1.0)
    assert i.overshoot_pct == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)), rel=1e-3)
    assert i.peak_time_s == pytest.approx(np.pi / wd, abs=1e-3)


def test_steady_state_error_sign_and_percent() -> None:
    t = np.linspace(0, 5, 501)
    y = 1.0 - 0.9 * np.exp(-3 * t)  # from 0.1 towards 1.0 while the reference is 1.1
    i = step_info(t, y, reference=1.1, initial=0.1)
    assert i.steady_state_error_m == pytest.approx(0.1, abs=1e-4)
    assert i.steady_state_error_pct == pytest.approx(10.0, abs=1e-2)


def test_negative_step_and_delayed_step() -> None:
    t = np.linspace(0, 6, 6001)
    y = np.where(t < 1, 0.0, -(1 - np.exp(-(t - 1) / 0.5)))
    i = step_info(t, y, reference=-1.0, initial=0.0, t_step=1.0)
    assert i.rise_time_s == pytest.approx(0.5 * np.log(9), abs=2e-3)


def test_undefined_metrics_are_nan() -> None:
    t = np.linspace(0, 5, 100)
    i = step_info(t, np.zeros_like(t), reference=0.0, initial=0.0)
    assert np.isnan(i.rise_time_s) and np.isnan(i.overshoot_pct)
    with pytest.raises(ParameterError):
        step_info(t, np.zeros(3), reference=1.0)


def test_tracking_errors() -> None:
    n = 1000
    t = np.linspace(0, 10, n)
    ref = np.column_stack([np.sin(t), 2 + np.zeros(n), 1 + 0.5 * t])
    err = np.column_stack([0.1 * np.ones(n), -0.2 * np.ones(n), np.zeros(n)])
    e = tracking_errors(ref + err, ref, np.zeros((n, 3)), np.ones((n, 3)))
    assert e.position_rmse_m == pytest.approx(np.sqrt(0.05))
    assert e.max_position_error_m == pytest.approx(np.sqrt(0.05))
    np.testing.assert_allclose(e.mae_m, [0.1, 0.2, 0.0])
    np.testing.assert_allclose(e.mae_pct, [100 * 0.1 / np.abs(np.sin(t)).mean(), 10.0, 0.0])
    np.testing.assert_allclose(e.velocity_mae_m_s, 1.0)
    np.testing.assert_allclose(e.velocity_mae_pct, 100.0)
    e0 = tracking_errors(ref, ref)
    assert np.all(np.isnan(e0.velocity_mae_pct))
    z = np.zeros((n, 3))
    assert np.all(np.isnan(tracking_errors(z + 1, z).mae_pct))
