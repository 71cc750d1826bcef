"""Checks shared by the trajectory tests, read off the coefficients (SciPy's check_correctness idea)."""

from __future__ import annotations

import math

import numpy as np

from quadopt.trajectory import Trajectory


def jumps(traj: Trajectory, nu: int) -> np.ndarray:
    """|left - right| of the nu-th derivative at every interior breakpoint, shape (n-1, 4)."""
    c = traj.local_coefficients()
    dur = traj.durations
    p = np.arange(c.shape[1])
    fall = np.array([math.prod(range(j - nu + 1, j + 1)) if j >= nu else 0 for j in p], dtype=float)
    left = np.einsum("p,np,npd->nd", fall, dur[:, None] ** np.maximum(p - nu, 0)[None, :], c)[:-1]
    right = math.factorial(nu) * c[1:, nu, :] if nu < c.shape[1] else np.zeros_like(left)
    return np.abs(left - right)


def end_derivative(traj: Trajectory, nu: int) -> np.ndarray:
    """The nu-th derivative at the end of the last piece, from its coefficients, shape (4,)."""
    c = traj.local_coefficients()[-1]
    t = traj.durations[-1]
    p = np.arange(c.shape[0])
    fall = np.array([math.prod(range(j - nu + 1, j + 1)) if j >= nu else 0 for j in p], dtype=float)
    return np.einsum("p,p,pd->d", fall, t ** np.maximum(p - nu, 0), c)


def start_derivative(traj: Trajectory, nu: int) -> np.ndarray:
    """The nu-th derivative at the start of the first piece, shape (4,)."""
    c = traj.local_coefficients()[0]
    return math.factorial(nu) * c[nu] if nu < c.shape[0] else np.zeros(4)
