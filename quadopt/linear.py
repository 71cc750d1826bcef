"""Linearised closed-loop models of the geometric controller, a second method beside the simulator.

About hover, one horizontal axis of the position loop with the attitude loop inside obeys::

    x'' = g theta,   theta'' + K_w theta' + K_R theta = K_R theta_des,
    g theta_des = -K_d x' - K_p (x - x_ref)

(the attitude gains multiply the inertia, so the inner loop is independent of it). With an
ideal attitude loop (theta = theta_des) this is the critically damped second-order system
``s^2 + K_d s + K_p`` of the report's eq. 7. The vertical axis has no inner loop.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

__all__ = ["ideal_step", "attitude_coupled_step", "closed_loop_poles"]


def _den(kp: float, kd: float, k_r: float | None, k_w: float | None) -> tuple[np.ndarray, np.ndarray]:
    if k_r is None or k_w is None:
        return np.array([kp]), np.array([1.0, kd, kp])
    inner = np.array([1.0, k_w, k_r])
    den = np.polyadd(np.polymul([1.0, 0.0, 0.0], inner), k_r * np.array([kd, kp]))
    return np.array([kp * k_r]), den


def closed_loop_poles(kp: float, kd: float, k_r: float | None = None, k_w: float | None = None) -> np.ndarray:
    """Poles of the linearised position loop with gains ``kp`` (1/s^2) and ``kd`` (1/s), rad/s; with
    the attitude loop inside when its gains ``k_r`` (1/s^2) and ``k_w`` (1/s) are given."""
    return np.roots(_den(kp, kd, k_r, k_w)[1])


def _step(num: np.ndarray, den: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Unit step response of ``num / den`` at times ``t`` (s); zero without position gain (a zero
    numerator, which scipy would warn of as badly conditioned)."""
    t = np.asarray(t, dtype=float)
    if not np.any(num):
        return np.zeros(t.shape)
    return signal.step(signal.lti(num, den), T=t)[1]


def ideal_step(kp: float, kd: float, t: np.ndarray) -> np.ndarray:
    """Unit step response of ``s^2 + kd s + kp`` (perfect attitude tracking) at times ``t`` (s)."""
    return _step(*_den(kp, kd, None, None), t)


def attitude_coupled_step(kp: float, kd: float, k_r: float, k_w: float, t: np.ndarray) -> np.ndarray:
    """Unit step response of a horizontal axis (gains ``kp`` 1/s^2, ``kd`` 1/s) with the attitude
    loop (``k_r`` 1/s^2, ``k_w`` 1/s) inside, at times ``t`` (s)."""
    return _step(*_den(kp, kd, k_r, k_w), t)
