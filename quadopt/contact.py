"""Where a trajectory first meets its world: exact, not only at samples.

The flyable region is the closed box of the world's bounds minus the blocks' closed boxes: a
trajectory may touch a bound face (the course worlds start on one) but not leave the bounds,
and may not touch a block. :func:`first_contact` checks both between samples too, piece by piece
(each piece's own polynomial at both of its ends, so a jump in position or velocity at a
breakpoint is seen from both sides):

- bounds per coordinate, exactly: a piece's extreme values along x, y and z are at its ends or at
  the real roots of its derivative; the time reported is the first crossing of the face
  (:meth:`scipy.interpolate.PPoly.solve`);
- blocks by the clearance's Lipschitz bound: the obstacle clearance ``c`` (:meth:`World.clearance`)
  changes no faster than the path moves, so within a piece the path between samples at ``t_a``
  and ``t_b`` keeps clear when ``c_a + c_b`` exceeds an upper bound of the arc length between
  them. That bound is ``(|v_a| + |v_b| + A dt) dt / 2`` with ``A`` an upper bound of the piece's
  acceleration (exact per axis: at the piece's ends or the roots of its jerk). Intervals it does
  not prove clear are halved, earliest first and a bounded number at a time, until it does or the
  interval's arc is below :data:`CONTACT_RESOLUTION_M`: such a short unproven interval is where
  the path enters a block, touches one or passes within that distance of one, and counts as
  meeting it. A path that would need more than :data:`MAX_PROBES` clearance evaluations is
  reported as not proven clear where the halving stopped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly

from quadopt.errors import ParameterError
from quadopt.resources import check_memory
from quadopt.trajectory import Trajectory, _piece_derivative
from quadopt.world import World

__all__ = ["WORLD_CHECK_STEP_M", "BOUNDS_TOLERANCE_M", "CONTACT_RESOLUTION_M", "MAX_PROBES", "Contact",
           "first_contact"]

#: Arc length between the first samples of the block check, m (intervals are halved from there).
WORLD_CHECK_STEP_M = 0.005
#: How far outside a bound face a trajectory may go and still count as on it, m (float rounding
#: of a start or goal placed on the face).
BOUNDS_TOLERANCE_M = 1e-6
#: Smallest arc the block check halves to, m: closer than this to a block counts as meeting it.
CONTACT_RESOLUTION_M = 1e-7
#: Most clearance evaluations of the halving (seconds of work, bounded memory): a path that runs
#: along a block's face closer than a few micrometres for metres needs more.
MAX_PROBES = 2_000_000
#: Open intervals halved per round (bounded memory whatever the path).
_CHUNK = 4096
#: Relative margin on the arc-length bound (float rounding of the clearance and the speeds).
_ARC_SAFETY = 1e-6


@dataclass(frozen=True, slots=True)
class Contact:
    """Where a trajectory first meets its world.

    Attributes:
        t: time, s.
        position: position (x, y, z), m, world frame.
        leaves_bounds: True when it leaves the bounds, False when it meets a block.
        clearance_m: for the bounds, the signed distance at the coordinate's extreme outside
            them; for a block, negative when the path is inside it at the end of the short
            interval found, else at most :data:`CONTACT_RESOLUTION_M` (it touches or enters a
            block there, or passes within that distance of one), m.
        proven: False when the halving stopped at :data:`MAX_PROBES` before it could tell
            (the path is not proven clear from here).
    """

    t: float
    position: np.ndarray
    leaves_bounds: bool
    clearance_m: float
    proven: bool = True

    def describe(self, world: World) -> str:
        """One phrase: what the trajectory meets, where and when.

        Args:
            world: the world checked (named in the phrase).
        """
        where = f"near {np.round(self.position, 3).tolist()} at t = {self.t:.2f} s"
        if self.leaves_bounds:
            return f"leaves the bounds of world {world.name!r} {where}"
        if not self.proven:
            what = (f"is not proven clear of the blocks (it runs within micrometres of a face for longer "
                    f"than {MAX_PROBES:,} checks cover)")
        elif self.clearance_m < 0:
            what = "enters a block"
        else:
            what = "meets a block (touches or enters it, or passes within 0.1 µm)"
        return f"{what} of world {world.name!r} {where}"


def first_contact(traj: Trajectory, world: World, step_m: float = WORLD_CHECK_STEP_M) -> Contact | None:
    """The earliest time ``traj`` leaves ``world``'s bounds or meets one of its (un-inflated)
    blocks, or None when it keeps inside and clear everywhere (module docstring: how, exactly).

    Args:
        traj: the trajectory (positions in m, world frame).
        world: its world.
        step_m: arc length between the first samples of the block check, m.

    Raises:
        ParameterError: ``step_m`` is not a positive finite number.
    """
    if isinstance(step_m, bool) or not (isinstance(step_m, (int, float)) and math.isfinite(step_m) and step_m > 0):
        raise ParameterError(f"first_contact: step_m must be a positive number of metres, got {step_m!r}")
    coeffs = traj.local_coefficients()[:, :, :3]
    hits = [h for h in (_bounds_contact(traj, coeffs, world), _block_contact(traj, coeffs, world, float(step_m)))
            if h is not None]
    return min(hits, key=lambda h: h.t) if hits else None


def _ends(coeffs: np.ndarray, durations: np.ndarray, nu: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``nu``-th derivative at the start and at the end of every piece, each (n, 3)."""
    n = durations.size
    piece = np.arange(n)
    return (_piece_derivative(coeffs, piece, np.zeros(n), nu), _piece_derivative(coeffs, piece, durations, nu))


def _axis_poly(traj: Trajectory, axis: int) -> PPoly:
    """The position along ``axis`` (0 x, 1 y, 2 z) as a one-output PPoly, m."""
    return PPoly(traj.ppoly.c[:, :, axis], traj.breaks, extrapolate=False)


def _roots_in_pieces(poly: PPoly, breaks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Real roots of ``poly`` (finite ones) and the piece each lies in."""
    r = poly.roots(discontinuity=False, extrapolate=False)
    r = r[np.isfinite(r)]
    piece = np.clip(np.searchsorted(breaks, r, side="right") - 1, 0, breaks.size - 2)
    return r, piece


def _bounds_contact(traj: Trajectory, coeffs: np.ndarray, world: World) -> Contact | None:
    """The first crossing of a bound face by more than the tolerance (both sides of every breakpoint)."""
    breaks, dur = traj.breaks, traj.durations
    start, end = _ends(coeffs, dur, 0)
    first: tuple[float, float] | None = None  # (t, signed distance at the worst extreme)
    for axis in range(3):
        poly = _axis_poly(traj, axis)
        t = [breaks[:-1], breaks[1:]]
        v = [start[:, axis], end[:, axis]]
        if coeffs.shape[1] > 2:
            r, piece = _roots_in_pieces(poly.derivative(), breaks)
            t.append(r)
            v.append(_piece_derivative(coeffs, piece, r - breaks[piece], 0)[:, axis])
        tt, vv = np.concatenate(t), np.concatenate(v)
        lo, hi = world.bounds_lower[axis] - BOUNDS_TOLERANCE_M, world.bounds_upper[axis] + BOUNDS_TOLERANCE_M
        out = (vv < lo) | (vv > hi)
        if not out.any():
            continue
        worst = float(np.min(np.minimum(vv[out] - world.bounds_lower[axis], world.bounds_upper[axis] - vv[out])))
        t_out = float(tt[out].min())  # an extreme outside; the first crossing of a level is no later
        if lo <= start[0, axis] <= hi:
            for level in (lo, hi):
                x = poly.solve(level, discontinuity=True, extrapolate=False)
                x = x[np.isfinite(x) & (x <= t_out)]
                if x.size:
                    t_out = float(x.min())
        else:
            t_out = float(breaks[0])
        if first is None or t_out < first[0]:
            first = (t_out, worst)
    if first is None:
        return None
    return Contact(first[0], traj.position(first[0]), True, first[1])


def _piece_accel_bound(traj: Trajectory, coeffs: np.ndarray) -> np.ndarray:
    """Per piece, an upper bound of the acceleration's norm, m/s^2: per axis the exact largest
    magnitude (at the piece's ends or the roots of its jerk), combined as a Euclidean norm."""
    breaks, dur = traj.breaks, traj.durations
    a0, a1 = _ends(coeffs, dur, 2)
    peak = np.maximum(np.abs(a0), np.abs(a1))  # (n, 3)
    if coeffs.shape[1] > 4:  # the jerk has roots only from degree 4 on
        for axis in range(3):
            r, piece = _roots_in_pieces(_axis_poly(traj, axis).derivative(3), breaks)
            if r.size:
                a = np.abs(_piece_derivative(coeffs, piece, r - breaks[piece], 2)[:, axis])
                np.maximum.at(peak[:, axis], piece, a)
    return np.linalg.norm(peak, axis=1)


def _block_contact(traj: Trajectory, coeffs: np.ndarray, world: World, step_m: float) -> Contact | None:
    """The earliest short interval inside or unprovably near a block (module docstring)."""
    if world.n_blocks == 0:
        return None
    dur, t0 = traj.durations, traj.breaks[:-1]
    accel = _piece_accel_bound(traj, coeffs) * (1.0 + _ARC_SAFETY)
    v0, v1 = (np.linalg.norm(v, axis=1) for v in _ends(coeffs, dur, 1))
    speed = 0.5 * (v0 + v1 + accel * dur)  # bounds the speed over each piece
    with np.errstate(over="ignore", invalid="ignore"):
        want = np.ceil(speed * dur / step_m)
    if not np.all(np.isfinite(want)):
        raise ParameterError("first_contact: the trajectory's coefficients are not finite")
    counts = np.maximum(want, 1.0)
    total = float(counts.sum())
    check_memory(f"the world check of {total:.0f} intervals of a trajectory", total * 120,
                 "check a shorter trajectory")
    counts = counts.astype(np.int64)
    piece = np.repeat(np.arange(dur.size), counts)
    j = np.arange(piece.size) - np.repeat(np.cumsum(counts) - counts, counts)
    width = dur[piece] / counts[piece]
    ta, tb = j * width, np.minimum((j + 1) * width, dur[piece])  # local times within the piece
    ca, va = _probe(coeffs, world, piece, ta)
    cb, vb = _probe(coeffs, world, piece, tb)
    probes = 2 * piece.size
    first: Contact | None = None

    def earliest(i: int, proven: bool = True) -> Contact:
        """The contact at open interval ``i``, or the one found before when that is no later."""
        t = float(t0[piece[i]] + ta[i])
        if first is not None and first.t <= t:
            return first
        pos = _piece_derivative(coeffs, piece[i:i + 1], ta[i:i + 1], 0)[0]
        return Contact(t, pos, False, float(min(ca[i], cb[i])), proven)

    while True:
        dt = tb - ta
        arc = 0.5 * (va + vb + accel[piece] * dt) * dt * (1.0 + _ARC_SAFETY)
        keep = ~((ca > 0) & (cb > 0) & (ca + cb > arc))  # not proven clear
        piece, ta, tb, ca, cb, va, vb, arc = (x[keep] for x in (piece, ta, tb, ca, cb, va, vb, arc))
        if first is not None:  # nothing later can come first
            early = t0[piece] + ta < first.t
            piece, ta, tb, ca, cb, va, vb, arc = (x[early] for x in (piece, ta, tb, ca, cb, va, vb, arc))
        if not piece.size:
            return first
        head = slice(0, min(_CHUNK, piece.size))  # the earliest open intervals (kept in time order)
        met = (ca[head] <= 0) | (arc[head] < CONTACT_RESOLUTION_M)
        if met.any():
            first = earliest(int(np.flatnonzero(met)[0]))  # the first met: they are in time order
        if probes >= MAX_PROBES:
            return earliest(0, proven=False)
        split = np.flatnonzero(~met)
        rest = slice(head.stop, None)
        p, lo, hi = piece[head][split], ta[head][split], tb[head][split]
        mid = 0.5 * (lo + hi)
        cm, vm = _probe(coeffs, world, p, mid)
        probes += mid.size
        cl, clh, vl, vlh = ca[head][split], cb[head][split], va[head][split], vb[head][split]
        # halves in time order: (lo, mid) then (mid, hi) for each interval, then the later rest
        piece = _interleave(p, p, piece[rest])
        ta, tb = _interleave(lo, mid, ta[rest]), _interleave(mid, hi, tb[rest])
        ca, cb = _interleave(cl, cm, ca[rest]), _interleave(cm, clh, cb[rest])
        va, vb = _interleave(vl, vm, va[rest]), _interleave(vm, vlh, vb[rest])


def _interleave(first_halves: np.ndarray, second_halves: np.ndarray, tail: np.ndarray) -> np.ndarray:
    """``first_halves[0], second_halves[0], first_halves[1], ...`` followed by ``tail``."""
    return np.concatenate([np.column_stack([first_halves, second_halves]).ravel(), tail])


def _probe(coeffs: np.ndarray, world: World, piece: np.ndarray, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Block clearance (m) and speed (m/s) of pieces ``piece`` at local times ``tau`` (s)."""
    c = world.clearance(_piece_derivative(coeffs, piece, tau, 0), bounds=False)
    v = np.linalg.norm(_piece_derivative(coeffs, piece, tau, 1), axis=1)
    return c, v
