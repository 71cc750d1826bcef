"""Where a trajectory first meets its world: exact, not only at samples.

The flyable region is the closed box of the world's bounds minus the blocks' closed boxes: a
trajectory may touch a bound face (the course worlds start on one) but not leave the bounds,
and may not touch a block. :func:`first_contact` checks both between samples too:

- bounds per coordinate, exactly: each piece's extreme values along x, y and z are at its ends or
  at the real roots of its derivative (:meth:`scipy.interpolate.PPoly.roots`);
- blocks by the clearance's Lipschitz bound: the obstacle clearance ``c`` (:meth:`World.clearance`)
  changes no faster than the speed, so between samples at ``t_a`` and ``t_b`` the path keeps clear
  when ``c_a + c_b`` exceeds an upper bound of the arc length between them. Intervals that this
  does not prove clear are halved until it does or the interval's arc is below
  :data:`CONTACT_RESOLUTION_M`; such a short unproven interval is where the path enters a block,
  touches one or passes within that distance of one, and counts as meeting it. The time found is
  the first contact to within that arc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PPoly

from quadopt.errors import ParameterError
from quadopt.resources import check_memory
from quadopt.trajectory import Trajectory
from quadopt.world import World

__all__ = ["WORLD_CHECK_STEP_M", "BOUNDS_TOLERANCE_M", "CONTACT_RESOLUTION_M", "Contact", "first_contact"]

#: Arc length between the first samples of the block check, m (intervals are halved from there).
WORLD_CHECK_STEP_M = 0.005
#: How far outside a bound face a trajectory may go and still count as on it, m (float rounding
#: of a start or goal placed on the face).
BOUNDS_TOLERANCE_M = 1e-6
#: Smallest arc the block check halves to, m: closer than this to a block counts as meeting it.
CONTACT_RESOLUTION_M = 1e-7
#: Relative margin on the arc-length bound (it uses a sampled peak acceleration).
_ARC_SAFETY = 1e-3
_MAX_HALVINGS = 60


@dataclass(frozen=True, slots=True)
class Contact:
    """Where a trajectory first meets its world.

    Attributes:
        t: time, s.
        position: position (x, y, z), m, world frame.
        leaves_bounds: True when it leaves the bounds, False when it meets a block.
        clearance_m: for the bounds, the signed distance at the coordinate's extreme outside
            them; for a block, negative when the path enters it there (the clearance just after
            ``t``), else at most :data:`CONTACT_RESOLUTION_M`: the path touches a block or passes
            within that distance of one, m.
    """

    t: float
    position: np.ndarray
    leaves_bounds: bool
    clearance_m: float

    def describe(self, world: World) -> str:
        """One phrase: what the trajectory meets, where and when.

        Args:
            world: the world checked (named in the phrase).
        """
        where = f"near {np.round(self.position, 3).tolist()} at t = {self.t:.2f} s"
        if self.leaves_bounds:
            return f"leaves the bounds of world {world.name!r} {where}"
        touch = "enters a block" if self.clearance_m < 0 else "touches a block (or passes within 0.1 µm)"
        return f"{touch} of world {world.name!r} {where}"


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
    if not (isinstance(step_m, (int, float)) and math.isfinite(step_m) and step_m > 0):
        raise ParameterError(f"first_contact: step_m must be a positive number of metres, got {step_m!r}")
    hits = [h for h in (_bounds_contact(traj, world), _block_contact(traj, world, float(step_m))) if h is not None]
    return min(hits, key=lambda h: h.t) if hits else None


def _bounds_contact(traj: Trajectory, world: World) -> Contact | None:
    """The earliest extreme of a coordinate outside the bounds by more than the tolerance."""
    c, x = traj.ppoly.c, traj.ppoly.x
    worst: tuple[float, float] | None = None  # (t, signed distance)
    for axis in range(3):
        poly = PPoly(c[:, :, axis], x, extrapolate=False)
        t = np.concatenate([x, poly.derivative().roots(extrapolate=False)]) if c.shape[0] > 1 else x
        t = t[np.isfinite(t)]
        v = poly(t)
        d = np.minimum(v - world.bounds_lower[axis], world.bounds_upper[axis] - v)
        out = np.flatnonzero(d < -BOUNDS_TOLERANCE_M)
        if out.size:
            k = out[np.argmin(t[out])]
            if worst is None or t[k] < worst[0]:
                worst = (float(t[k]), float(d[k]))
    if worst is None:
        return None
    # the extreme found is outside; the first time the coordinate crosses the face is earlier or equal
    return Contact(worst[0], traj.position(worst[0]), True, worst[1])


def _block_contact(traj: Trajectory, world: World, step_m: float) -> Contact | None:
    """The earliest sample inside or unprovably near a block (module docstring)."""
    if world.n_blocks == 0:
        return None
    grow = 1.0 + _ARC_SAFETY
    speed = traj.peak_norm(1) * grow
    accel = traj.peak_norm(2) * grow
    n = max(2, int(math.ceil(speed * traj.duration / step_m)) + 1)
    check_memory(f"the world check of {n} samples of a trajectory", n * 160, "check a shorter trajectory")
    t = np.linspace(traj.t_start, traj.t_end, n)
    first: Contact | None = None
    ta, tb = t[:-1], t[1:]
    ca, cb, va, vb = _probe(traj, world, ta, tb)
    for _ in range(_MAX_HALVINGS):
        dt = tb - ta
        # |v(s)| <= min(|v_a| + A (s - t_a), |v_b| + A (t_b - s)) <= (|v_a| + |v_b| + A dt) / 2
        arc = np.minimum(speed, 0.5 * (va + vb + accel * dt)) * dt * grow
        open_ = ~((ca > 0) & (cb > 0) & (ca + cb > arc))  # not proven clear
        # an open interval that starts inside a block, or is too short to halve, is a contact at its start
        met = open_ & ((ca <= 0) | (arc < CONTACT_RESOLUTION_M))
        if met.any():
            k = int(np.flatnonzero(met)[np.argmin(ta[met])])
            if first is None or ta[k] < first.t:
                first = Contact(float(ta[k]), traj.position(ta[k]), False, float(min(ca[k], cb[k])))
        split = open_ & ~met
        if first is not None:
            split &= ta < first.t  # nothing later can come first
        if not split.any():
            return first
        lo, hi = ta[split], tb[split]
        mid = 0.5 * (lo + hi)
        cm, _, vm, _ = _probe(traj, world, mid, mid[:0])
        ta, tb = np.concatenate([lo, mid]), np.concatenate([mid, hi])
        ca, cb = np.concatenate([ca[split], cm]), np.concatenate([cm, cb[split]])
        va, vb = np.concatenate([va[split], vm]), np.concatenate([vm, vb[split]])
    return first if first is not None else Contact(float(ta[0]), traj.position(ta[0]), False, float(ca[0]))


def _probe(traj: Trajectory, world: World, ta: np.ndarray,
           tb: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Block clearance (m) and speed (m/s) at the times ``ta`` and ``tb``."""
    t = np.concatenate([ta, tb])
    c = world.clearance(traj.position(t), bounds=False)
    v = np.linalg.norm(traj.position(t, 1), axis=-1)
    return c[:ta.size], c[ta.size:], v[:ta.size], v[ta.size:]
