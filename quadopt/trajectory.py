"""The one trajectory type: a piecewise polynomial in time for x, y, z (m) and yaw (rad).

Every generator (bang-bang, minimum snap, hover and step references) returns a
:class:`Trajectory`. It wraps a :class:`scipy.interpolate.PPoly` with four outputs
``(x, y, z, yaw)`` and evaluates like one: ``traj(t, nu=k)`` is the k-th time derivative.
Outside ``[t_start, t_end]`` the trajectory holds its end value and its derivatives are zero.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly

from quadopt.errors import TrajectoryError, as_floats, expect_number

__all__ = ["Trajectory", "ReferenceSamples", "hover", "step", "line"]


@dataclass(frozen=True, slots=True)
class ReferenceSamples:
    """A trajectory's flat outputs sampled at times ``t``.

    Attributes:
        t: sample times, s, shape (N,).
        position: m, shape (N, 3).
        velocity: m/s, shape (N, 3).
        acceleration: m/s^2, shape (N, 3).
        jerk: m/s^3, shape (N, 3).
        snap: m/s^4, shape (N, 3).
        yaw: rad, shape (N,).
        yaw_rate: rad/s, shape (N,).
    """

    t: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    snap: np.ndarray
    yaw: np.ndarray
    yaw_rate: np.ndarray


def _order(nu: object, least: int) -> int:
    """``nu`` as a derivative order, a whole number >= ``least``.

    Raises:
        TrajectoryError: a fraction, a bool, text or a number below ``least``.
    """
    if not isinstance(nu, (bool, np.bool_)):
        try:
            v = float(nu)  # type: ignore[arg-type]  # an int, a float such as 2.0, a 0-d array
        except (TypeError, ValueError):
            v = math.nan
        if v.is_integer() and v >= least:
            return int(v)
    raise TrajectoryError(f"a derivative order must be a whole number >= {least}, got {nu!r:.40}")


class Trajectory:
    """Piecewise polynomial x, y, z (m) and yaw (rad) in time t (s).

    Args:
        ppoly: a PPoly with 4 outputs (``ppoly.c`` of shape (k+1, n, 4)), x in seconds.
        waypoints: the waypoints it passes, m, shape (w, 3), if known.
        name: the generator that made it.
    """

    def __init__(self, ppoly: PPoly, waypoints: np.ndarray | None = None, name: str = ""):
        c = np.asarray(ppoly.c)
        if c.ndim != 3 or c.shape[2] != 4:
            raise TrajectoryError(f"ppoly must have 4 outputs (x, y, z, yaw), got coefficients of shape {c.shape}")
        if not np.all(np.isfinite(c)) or not np.all(np.isfinite(ppoly.x)):
            raise TrajectoryError("trajectory coefficients or breakpoints are not finite")
        self.ppoly = ppoly
        self.waypoints = None if waypoints is None else np.asarray(waypoints, dtype=float)
        self.name = name

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_local_coefficients(cls, durations: Sequence[float] | np.ndarray, coeffs: np.ndarray, t_start: float = 0.0,
                                waypoints: np.ndarray | None = None, name: str = "") -> Trajectory:
        """Build from per-piece coefficients in ascending powers of local time.

        Args:
            durations: piece durations, s, shape (n,), all > 0.
            coeffs: ``coeffs[i, p, d]`` multiplies ``(t - t_i)**p`` for output d of piece i,
                shape (n, k+1, 4) with outputs (x, y, z, yaw).
            t_start: time of the first breakpoint, s.
        """
        durations = np.asarray(durations, dtype=float)
        coeffs = np.asarray(coeffs, dtype=float)
        if durations.ndim != 1 or durations.size == 0 or np.any(~(durations > 0)):
            raise TrajectoryError(f"durations must be a non-empty list of positive times, got {durations}")
        if coeffs.ndim != 3 or coeffs.shape[0] != durations.size or coeffs.shape[2] != 4:
            raise TrajectoryError(f"coeffs must have shape (n, k+1, 4) with n = {durations.size}, got {coeffs.shape}")
        breaks = t_start + np.concatenate([[0.0], np.cumsum(durations)])
        c = np.transpose(coeffs[:, ::-1, :], (1, 0, 2))  # PPoly: highest power first
        return cls(PPoly(np.ascontiguousarray(c), breaks, extrapolate=False), waypoints=waypoints, name=name)

    def local_coefficients(self) -> np.ndarray:
        """Coefficients in ascending powers of local time, shape (n, k+1, 4)."""
        return np.ascontiguousarray(np.transpose(self.ppoly.c, (1, 0, 2))[:, ::-1, :])

    # ------------------------------------------------------------------ properties
    @property
    def breaks(self) -> np.ndarray:
        """Breakpoints, s, shape (n+1,)."""
        return self.ppoly.x

    @property
    def durations(self) -> np.ndarray:
        """Piece durations, s, shape (n,)."""
        return np.diff(self.ppoly.x)

    @property
    def t_start(self) -> float:
        """Time of the first breakpoint, s."""
        return float(self.ppoly.x[0])

    @property
    def t_end(self) -> float:
        """Time of the last breakpoint, s."""
        return float(self.ppoly.x[-1])

    @property
    def duration(self) -> float:
        """``t_end - t_start``, s."""
        return self.t_end - self.t_start

    @property
    def n_segments(self) -> int:
        """Number of polynomial pieces."""
        return int(self.ppoly.c.shape[1])

    @property
    def degree(self) -> int:
        """Polynomial degree of the pieces."""
        return int(self.ppoly.c.shape[0] - 1)

    # ------------------------------------------------------------------ evaluation
    def __call__(self, t: float | np.ndarray, nu: int = 0) -> np.ndarray:
        """The ``nu``-th derivative of (x, y, z, yaw) at times ``t``, shape ``np.shape(t) + (4,)``.

        Before ``t_start`` and after ``t_end`` the trajectory holds its end values; derivatives are zero.
        """
        t = as_floats(t, f"trajectory {self.name!r}: t", TrajectoryError)
        if np.isnan(t).any():  # (before and after the trajectory, +-inf too, it holds its end values)
            raise TrajectoryError(f"trajectory {self.name!r}: the times t must be numbers of seconds, got NaN")
        nu = _order(nu, 0)
        tc = np.clip(t, self.t_start, self.t_end)
        out = self.ppoly(tc.ravel(), nu=nu).reshape(t.shape + (4,)) if nu <= self.degree else \
            np.zeros(t.shape + (4,))
        if nu > 0:
            outside = (t < self.t_start) | (t > self.t_end)
            out[outside] = 0.0
        return out

    def position(self, t: float | np.ndarray, nu: int = 0) -> np.ndarray:
        """The ``nu``-th derivative of position, m/s^nu, shape ``np.shape(t) + (3,)``."""
        return self(t, nu)[..., :3]

    def yaw(self, t: float | np.ndarray, nu: int = 0) -> np.ndarray:
        """The ``nu``-th derivative of yaw, rad/s^nu, shape ``np.shape(t)``."""
        return self(t, nu)[..., 3]

    def peak_norm(self, nu: int, samples_per_piece: int = 24, refine: int = 8) -> float:
        """Largest Euclidean norm of the ``nu``-th position derivative over the trajectory, m/s^nu.

        Samples every piece (both ends included, from the inside), then zooms twice (33 points
        over the two sample intervals around the best sample) into the ``refine`` best pieces:
        the result is within about ``1e-6`` (relative) below the true maximum.

        Args:
            nu: derivative order (1: speed, 2: acceleration, ...).
            samples_per_piece: first-pass samples per piece.
            refine: how many of the best pieces are zoomed into.
        """
        nu = _order(nu, 1)
        c = self.local_coefficients()[:, :, :3]
        dur = self.durations
        n = dur.size
        s = np.linspace(0.0, 1.0, samples_per_piece + 1)
        piece = np.repeat(np.arange(n), s.size)
        val = np.linalg.norm(_piece_derivative(c, piece, np.tile(s, n) * dur[piece], nu), axis=1)
        val = val.reshape(n, s.size)
        best = float(val.max())
        top = np.argsort(val.max(axis=1))[::-1][:refine]
        centre = s[np.argmax(val[top], axis=1)]  # normalised time of each top piece's best sample
        half = 1.0 / samples_per_piece
        zoom = np.linspace(-1.0, 1.0, 33)
        for _ in range(2):
            x = np.clip(centre[:, None] + half * zoom[None, :], 0.0, 1.0)  # (K, 33)
            pk = np.repeat(top, zoom.size)
            v = np.linalg.norm(_piece_derivative(c, pk, x.ravel() * dur[pk], nu), axis=1).reshape(x.shape)
            best = max(best, float(v.max()))
            centre = x[np.arange(top.size), np.argmax(v, axis=1)]
            half = half / 16.0
        return best

    def sample(self, t: np.ndarray) -> ReferenceSamples:
        """Flat outputs and their derivatives up to snap at times ``t`` (s), shape (N,)."""
        t = as_floats(t, f"trajectory {self.name!r}: t", TrajectoryError).ravel()
        d = [self(t, nu) for nu in range(5)]
        return ReferenceSamples(t=t, position=d[0][:, :3], velocity=d[1][:, :3], acceleration=d[2][:, :3],
                                jerk=d[3][:, :3], snap=d[4][:, :3], yaw=d[0][:, 3], yaw_rate=d[1][:, 3])

    def time_scaled(self, factor: float) -> Trajectory:
        """The same path flown ``factor`` times slower (``factor > 1``) from the same start time."""
        expect_number(factor, "time scale factor", TrajectoryError)
        if not factor > 0 or not np.isfinite(factor):
            raise TrajectoryError(f"time scale factor must be positive and finite, got {factor}")
        coeffs = self.local_coefficients()
        powers = np.arange(coeffs.shape[1])
        scaled = coeffs / factor ** powers[None, :, None]
        return Trajectory.from_local_coefficients(self.durations * factor, scaled, self.t_start,
                                                  waypoints=self.waypoints, name=self.name)

    def __repr__(self) -> str:
        return (f"Trajectory(name={self.name!r}, n_segments={self.n_segments}, degree={self.degree}, "
                f"duration={self.duration:.3f} s)")


def _piece_derivative(coeffs: np.ndarray, piece: np.ndarray, tau: np.ndarray, nu: int) -> np.ndarray:
    """The ``nu``-th derivative of pieces ``piece`` at local times ``tau`` (s), exact on both
    sides of a breakpoint. ``coeffs`` ascending local-time coefficients, (n, k+1, d) -> (M, d)."""
    k1 = coeffs.shape[1]
    if nu >= k1:
        return np.zeros((piece.size, coeffs.shape[2]))
    p = np.arange(nu, k1)
    fall = np.array([math.prod(range(j - nu + 1, j + 1)) for j in p], dtype=float)
    c = coeffs[piece][:, nu:, :] * fall[None, :, None]
    powers = tau[:, None] ** np.arange(k1 - nu)[None, :]
    return np.einsum("mp,mpd->md", powers, c)


def _point(name: str, p: np.ndarray | list[float]) -> np.ndarray:
    a = np.asarray(p, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise TrajectoryError(f"{name} must be three finite numbers (x, y, z in m), got {p!r}")
    return a


def _positive(name: str, x: float) -> float:
    if not (np.isfinite(x) and x > 0):
        raise TrajectoryError(f"{name} must be a positive number of seconds, got {x!r}")
    return float(x)


def hover(position: np.ndarray | list[float], duration: float, yaw: float = 0.0) -> Trajectory:
    """Hold ``position`` (m) and ``yaw`` (rad) for ``duration`` (s)."""
    p = _point("position", position)
    c = np.zeros((1, 1, 4))
    c[0, 0, :3] = p
    c[0, 0, 3] = yaw
    return Trajectory.from_local_coefficients([_positive("duration", duration)], c, name="hover")


def step(start: np.ndarray | list[float], end: np.ndarray | list[float], duration: float,
         t_step: float = 0.0, yaw: float = 0.0) -> Trajectory:
    """A step reference: ``start`` until ``t_step`` (s), then ``end`` until ``duration`` (s), at
    heading ``yaw`` (rad).

    With ``t_step = 0`` the reference is ``end`` throughout, so a vehicle starting at
    ``start`` sees a step at time zero.
    """
    a, b = _point("start", start), _point("end", end)
    duration = _positive("duration", duration)
    if not 0 <= t_step < duration:
        raise TrajectoryError(f"t_step must lie in [0, duration), got {t_step} with duration {duration}")
    pieces = [(t_step, a), (duration - t_step, b)] if t_step > 0 else [(duration, b)]
    c = np.zeros((len(pieces), 1, 4))
    for i, (_, p) in enumerate(pieces):
        c[i, 0, :3] = p
        c[i, 0, 3] = yaw
    return Trajectory.from_local_coefficients([d for d, _ in pieces], c, waypoints=np.array([a, b]), name="step")


def line(start: np.ndarray | list[float], end: np.ndarray | list[float], duration: float,
         yaw: float = 0.0) -> Trajectory:
    """Constant velocity from ``start`` to ``end`` (m) in ``duration`` (s), at heading ``yaw`` (rad)."""
    a, b = _point("start", start), _point("end", end)
    duration = _positive("duration", duration)
    c = np.zeros((1, 2, 4))
    c[0, 0, :3] = a
    c[0, 1, :3] = (b - a) / duration
    c[0, 0, 3] = yaw
    return Trajectory.from_local_coefficients([duration], c, waypoints=np.array([a, b]), name="line")
