"""Crazyflie export: the piecewise-polynomial CSV of Crazyswarm and uav_trajectories.

It lives in the core because it reads and writes the one
:class:`~quadopt.trajectory.Trajectory` type whatever generator made it (``quadopt fly``
and ``quadopt trajectory`` use it).

One row per piece: ``Duration,x^0,...,x^7,y^0,...,y^7,z^0,...,z^7,yaw^0,...,yaw^7`` with
ascending powers of the piece's local time (s), positions in m and yaw in rad, the format
``uploadTrajectory`` of Crazyswarm reads and the Crazyflie firmware's ``poly4d`` stores.
Pieces of lower degree (bang-bang's quadratics) are zero-padded; degrees above 7 cannot be
exported. The firmware keeps trajectories in 4096 bytes of memory at 132 bytes a piece
(8 x 4 coefficients and a duration as 32-bit floats), so at most 31 pieces fit; the writer
warns beyond that. The file is written at full double precision (the upload rounds to
float32, about 1e-7 relative).
"""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np

from quadopt.errors import TrajectoryError
from quadopt.trajectory import Trajectory

__all__ = ["HEADER", "FIRMWARE_MEMORY_BYTES", "BYTES_PER_PIECE", "MAX_PIECES", "write_crazyflie_csv",
           "read_crazyflie_csv", "crazyflie_rows"]

logger = logging.getLogger(__name__)

HEADER = "Duration," + ",".join(f"{axis}^{p}" for axis in ("x", "y", "z", "yaw") for p in range(8))
#: Trajectory memory of the Crazyflie firmware, bytes.
FIRMWARE_MEMORY_BYTES = 4096
#: One poly4d piece: 4 x 8 float32 coefficients and a float32 duration.
BYTES_PER_PIECE = 132
#: Pieces that fit in the firmware's trajectory memory.
MAX_PIECES = FIRMWARE_MEMORY_BYTES // BYTES_PER_PIECE


def crazyflie_rows(traj: Trajectory) -> np.ndarray:
    """The CSV rows of ``traj``: shape (n_pieces, 33), duration then 4 x 8 coefficients.

    Raises:
        TrajectoryError: a degree above 7.
    """
    if traj.degree > 7:
        raise TrajectoryError(f"crazyflie export: pieces of degree {traj.degree} cannot be exported; "
                              f"the Crazyflie format holds degree 7 at most")
    c = traj.local_coefficients()  # (n, k+1, 4)
    padded = np.zeros((c.shape[0], 8, 4))
    padded[:, : c.shape[1], :] = c
    return np.hstack([traj.durations[:, None], padded.transpose(0, 2, 1).reshape(c.shape[0], 32)])


def write_crazyflie_csv(traj: Trajectory, path: str | Path) -> Path:
    """Write ``traj`` to ``path`` in the Crazyswarm CSV format; returns the path.

    Warns (``UserWarning`` and the log) when it has more than :data:`MAX_PIECES` pieces.
    A trajectory not starting at t = 0 is written as is: pieces carry durations only.
    """
    rows = crazyflie_rows(traj)
    if rows.shape[0] > MAX_PIECES:
        msg = (f"crazyflie export: {rows.shape[0]} pieces need {rows.shape[0] * BYTES_PER_PIECE} bytes, more "
               f"than the firmware's {FIRMWARE_MEMORY_BYTES}-byte trajectory memory ({MAX_PIECES} pieces); "
               f"split the flight or upload it in parts")
        logger.warning(msg)
        warnings.warn(msg, UserWarning, stacklevel=2)
    p = Path(path)
    with p.open("w", encoding="utf-8") as fh:
        fh.write(HEADER + "\n")
        for row in rows:
            fh.write(",".join(repr(float(v)) for v in row) + "\n")
    return p


def read_crazyflie_csv(path: str | Path, t_start: float = 0.0) -> Trajectory:
    """Read the Crazyswarm / uav_trajectories CSV ``path`` back into a :class:`Trajectory` of degree 7
    starting at ``t_start`` (s).

    Accepts the header with or without a leading ``#`` and in either case, and a trailing comma.

    Raises:
        TrajectoryError: missing file, a header that is not the format's, a malformed row
            or a non-positive duration (naming the line).
    """
    p = Path(path)
    try:
        lines = p.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise TrajectoryError(f"crazyflie csv {p}: cannot read: {exc.strerror or exc}") from None
    lines = [ln for ln in lines if ln.strip()]
    if not lines:
        raise TrajectoryError(f"crazyflie csv {p}: empty file")
    head = lines[0].lstrip("#").strip().rstrip(",").replace(" ", "")
    if head.lower() != HEADER.lower():
        raise TrajectoryError(f"crazyflie csv {p}: line 1 must be the header {HEADER!r}, got {lines[0][:80]!r}")
    rows = []
    for i, ln in enumerate(lines[1:], start=2):
        fields = [f for f in ln.strip().rstrip(",").split(",")]
        try:
            vals = [float(f) for f in fields]
        except ValueError:
            raise TrajectoryError(f"crazyflie csv {p}: line {i} has a field that is not a number") from None
        if len(vals) != 33 or not all(np.isfinite(vals)):
            raise TrajectoryError(f"crazyflie csv {p}: line {i} needs 33 finite numbers, got {len(vals)}")
        if not vals[0] > 0:
            raise TrajectoryError(f"crazyflie csv {p}: line {i} has duration {vals[0]!r}; it must be positive")
        rows.append(vals)
    if not rows:
        raise TrajectoryError(f"crazyflie csv {p}: no pieces after the header")
    data = np.array(rows)
    coeffs = data[:, 1:].reshape(-1, 4, 8).transpose(0, 2, 1)
    return Trajectory.from_local_coefficients(data[:, 0], coeffs, t_start=t_start, name=f"crazyflie:{p.name}")
