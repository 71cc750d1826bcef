"""Crazyflie export: the piecewise-polynomial CSV of Crazyswarm and uav_trajectories.

It lives in the core because it reads and writes the one
:class:`~quadopt.trajectory.Trajectory` type whatever generator made it (``quadopt fly``
and ``quadopt trajectory`` use it).

One row per piece: ``Duration,x^0,...,x^7,y^0,...,y^7,z^0,...,z^7,yaw^0,...,yaw^7`` with
ascending powers of the piece's local time (s), positions in m and yaw in rad, the format
``uploadTrajectory`` of Crazyswarm reads and the Crazyflie firmware's ``poly4d`` stores.
Pieces of lower degree (bang-bang's quadratics) are zero-padded; degrees above 7 cannot be
exported. The firmware keeps trajectories in 4096 bytes of memory at 132 bytes a piece
(8 x 4 coefficients and a duration as 32-bit floats), so at most 31 pieces fit: the writer
refuses more (:class:`~quadopt.errors.TrajectoryError`), and :func:`refit_pieces` fits a
longer trajectory into at most 31 degree-7 pieces within a position tolerance. The file is
written at full double precision (the upload rounds to float32, about 1e-7 relative).

Files are written whole or not at all: into a temporary file in the same folder, flushed
to disk, read back and checked, then moved over the target with :func:`os.replace`; a full
disk or a failed check leaves no partial file and an existing file unchanged.
:func:`check_export_path` refuses a target that cannot be written before any long work.
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from quadopt.contact import first_contact
from quadopt.errors import InfeasibleExportError, OutputError, TrajectoryError
from quadopt.flatness import SAMPLES_PER_PIECE, FeasibilityLimits, check_feasibility
from quadopt.outputs import atomic_write, check_output_file
from quadopt.trajectory import Trajectory

if TYPE_CHECKING:
    from quadopt.world import World

__all__ = ["HEADER", "FIRMWARE_MEMORY_BYTES", "BYTES_PER_PIECE", "MAX_PIECES", "ExportError", "RefitStatus",
           "RefitResult", "CrazyflieExport", "write_crazyflie_csv", "read_crazyflie_csv", "crazyflie_rows",
           "refit_pieces", "export_crazyflie", "check_export_path", "max_position_deviation"]

logger = logging.getLogger(__name__)

HEADER = "Duration," + ",".join(f"{axis}^{p}" for axis in ("x", "y", "z", "yaw") for p in range(8))
#: Trajectory memory of the Crazyflie firmware, bytes.
FIRMWARE_MEMORY_BYTES = 4096
#: One poly4d piece: 4 x 8 float32 coefficients and a float32 duration.
BYTES_PER_PIECE = 132
#: Pieces that fit in the firmware's trajectory memory.
MAX_PIECES = FIRMWARE_MEMORY_BYTES // BYTES_PER_PIECE
#: Largest position difference, m, between a trajectory and the CSV written from it (both
#: evaluated in double precision; times the largest coefficient when above 1): the file
#: holds the coefficients exactly (``repr``), so only the breakpoints' rounding remains.
ROUND_TRIP_TOL_M = 1e-9


#: The export's error is the one of every output (a missing or read-only folder, a full disk).
ExportError = OutputError


def crazyflie_rows(traj: Trajectory) -> np.ndarray:
    """The CSV rows of ``traj``: shape (n_pieces, 33), duration then 4 x 8 coefficients.

    Raises:
        TrajectoryError: a degree above 7, or a value the firmware's float32 cannot hold.
    """
    if traj.degree > 7:
        raise TrajectoryError(f"crazyflie export: pieces of degree {traj.degree} cannot be exported; "
                              f"the Crazyflie format holds degree 7 at most")
    c = traj.local_coefficients()  # (n, k+1, 4)
    padded = np.zeros((c.shape[0], 8, 4))
    padded[:, : c.shape[1], :] = c
    rows = np.hstack([traj.durations[:, None], padded.transpose(0, 2, 1).reshape(c.shape[0], 32)])
    with np.errstate(over="ignore"):
        fits = np.isfinite(rows.astype(np.float32))
    if not fits.all():
        piece, col = np.argwhere(~fits)[0]
        what = "duration" if col == 0 else f"{'xyzw'[(col - 1) // 8]} coefficient {(col - 1) % 8}".replace("w ", "yaw ")
        raise TrajectoryError(f"crazyflie export: piece {piece}'s {what} ({rows[piece, col]:.3g}) overflows the "
                              "firmware's 32-bit floats")
    return rows


def _too_many(n: int, max_pieces: int) -> str:
    return (f"crazyflie export: the trajectory has {n} pieces ({n * BYTES_PER_PIECE} bytes), more than the "
            f"{max_pieces} that fit in the firmware's {FIRMWARE_MEMORY_BYTES}-byte trajectory memory; get under the "
            f"limit with fewer waypoints (a coarser plan), by splitting the flight, or by refitting it into at most "
            f"{max_pieces} pieces within a position tolerance (refit_pieces; quadopt's --export-crazyflie-refit TOL)")


def check_export_path(path: str | Path) -> Path:
    """Refuse, before any work, an export target ``path`` that cannot be written; returns it as a Path.

    Raises:
        OutputError: one sentence naming the path and the problem (:func:`quadopt.outputs.check_output_file`).
    """
    return check_output_file(path, "export")


def _write_atomic(path: Path, text: str, check: Callable[[Path], None] | None = None) -> None:
    """Write ``text`` to ``path`` whole or not at all (:func:`quadopt.outputs.atomic_write`); ``check``
    examines the written temporary file (raising to abandon it) before it replaces ``path``."""
    with atomic_write(path, check=check) as fh:
        fh.write(text)


def _csv_text(rows: np.ndarray) -> str:
    return HEADER + "\n" + "".join(",".join(repr(float(v)) for v in row) + "\n" for row in rows)


def _dense_times(a: Trajectory, b: Trajectory, samples_per_piece: int = 64) -> np.ndarray:
    """``samples_per_piece`` uniform samples of every piece of ``a`` and of ``b``, and every breakpoint, sorted."""
    times = [np.linspace(lo, hi, samples_per_piece + 1) for tr in (a, b)
             for lo, hi in zip(tr.breaks[:-1], tr.breaks[1:])]
    return np.unique(np.concatenate(times))


def max_position_deviation(a: Trajectory, b: Trajectory, samples_per_piece: int = 64) -> float:
    """Largest distance between the positions of ``a`` and ``b``, m: ``samples_per_piece``
    uniform samples of every piece of either and every breakpoint of both, then 64 finer
    samples around each of the 16 largest (so a peak between samples is not missed)."""
    t = _dense_times(a, b, samples_per_piece)
    err = np.linalg.norm(a.position(t) - b.position(t), axis=1)
    top = np.argsort(err)[-16:]
    lo, hi = t[np.maximum(top - 1, 0)], t[np.minimum(top + 1, t.size - 1)]
    fine = (lo[:, None] + (hi - lo)[:, None] * np.linspace(0.0, 1.0, 65)[None, :]).ravel()
    err_fine = np.linalg.norm(a.position(fine) - b.position(fine), axis=1)
    return float(max(err.max(), err_fine.max()))


def _float32_deviation(traj: Trajectory, rows: np.ndarray, samples_per_piece: int = 64) -> float:
    """Largest distance between ``traj`` and the pieces in ``rows`` evaluated as the firmware
    does, in float32 (coefficients, local time and Horner's rule), m."""
    r32 = rows.astype(np.float32)
    coeffs = r32[:, 1:].reshape(-1, 4, 8)[:, :3, :]  # (n, xyz, power)
    dur = rows[:, 0]
    start = traj.t_start + np.concatenate([[0.0], np.cumsum(dur)[:-1]])
    s = np.linspace(0.0, 1.0, samples_per_piece + 1)
    worst = 0.0
    for i in range(rows.shape[0]):
        tau = (s * dur[i]).astype(np.float32)
        acc = np.zeros((tau.size, 3), np.float32)
        for pw in range(7, -1, -1):
            acc = acc * tau[:, None] + coeffs[i, :, pw][None, :]
        ref = traj.position(np.minimum(start[i] + s * dur[i], traj.t_end))
        worst = max(worst, float(np.max(np.linalg.norm(acc.astype(float) - ref, axis=1))))
    return worst


def write_crazyflie_csv(traj: Trajectory, path: str | Path, max_pieces: int | None = MAX_PIECES) -> Path:
    """Write ``traj`` to ``path`` in the Crazyswarm CSV format, atomically; returns the path.

    The written file is read back and must reproduce ``traj`` (within 1e-9 m, times the
    largest coefficient when that exceeds 1) before it replaces ``path``. A trajectory not starting
    at t = 0 is written as is: pieces carry durations only.

    Args:
        traj: pieces of degree 7 at most.
        path: the CSV file.
        max_pieces: refuse more pieces than this (default :data:`MAX_PIECES`, the firmware's
            memory); None writes any number (for another consumer than the firmware).
    Raises:
        TrajectoryError: a degree above 7, or more than ``max_pieces`` pieces (saying how to
            get under the limit).
        ExportError: the file cannot be written (nothing was written).
    """
    rows = crazyflie_rows(traj)
    if max_pieces is not None and rows.shape[0] > max_pieces:
        raise TrajectoryError(_too_many(rows.shape[0], max_pieces))
    p = Path(path)

    def same(tmp: Path) -> None:
        dev = max_position_deviation(read_crazyflie_csv(tmp, t_start=traj.t_start), traj)
        if not dev <= ROUND_TRIP_TOL_M * max(1.0, float(np.abs(traj.local_coefficients()).max())):
            raise TrajectoryError(f"crazyflie export {p}: the file read back is {dev:.3g} m off; not written")

    _write_atomic(p, _csv_text(rows), same)
    return p


def read_crazyflie_csv(path: str | Path, t_start: float = 0.0) -> Trajectory:
    """Read the Crazyswarm / uav_trajectories CSV ``path`` back into a :class:`Trajectory` of
    degree 7 whose first piece starts at ``t_start`` (s).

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


# ---------------------------------------------------------------------------- refit
class RefitStatus(enum.Enum):
    """Outcome of :func:`refit_pieces`."""

    FITTED = "fitted"
    """At most ``max_pieces`` pieces within the position tolerance (or no refit was needed)."""
    TOLERANCE_NOT_MET = "tolerance_not_met"
    """The best fit with ``max_pieces`` pieces deviates more than the tolerance."""


@dataclass(frozen=True, eq=False)
class RefitResult:
    """What :func:`refit_pieces` returns.

    Attributes:
        status: fitted or tolerance not met.
        message: a sentence on the outcome.
        trajectory: the refit (degree 7, C3, at rest at both ends), the input itself when it
            already had few enough pieces, None when the tolerance was not met.
        n_pieces: pieces of the best fit found.
        max_deviation_m: largest position distance of the best fit from the input, m
            (:func:`max_position_deviation`).
        tolerance_m: the tolerance asked for, m.
    """

    status: RefitStatus
    message: str
    trajectory: Trajectory | None
    n_pieces: int
    max_deviation_m: float
    tolerance_m: float

    @property
    def success(self) -> bool:
        """True when the fit meets the tolerance."""
        return self.status is RefitStatus.FITTED


def _hermite_inverse() -> np.ndarray:
    """Boundary values -> coefficients of a degree-7 polynomial in s on [0, 1], shape (8, 8).

    Boundary values are the s-derivatives 0..3 at s = 0, then at s = 1.
    """
    a = np.zeros((8, 8))
    for k in range(4):
        a[k, k] = math.factorial(k)
        for j in range(k, 8):
            a[4 + k, j] = math.factorial(j) / math.factorial(j - k)
    return np.linalg.inv(a)


_HERMITE_INV = _hermite_inverse()


def _fit(traj: Trajectory, knots: np.ndarray, samples_per_piece: int = 32) -> Trajectory:
    """The degree-7 spline on ``knots`` (s), continuous up to jerk, closest to ``traj`` in
    least squares on uniform samples (``samples_per_piece`` a refit piece, 8 an input
    piece), meeting ``traj`` at both ends at rest (velocity, acceleration, jerk zero).

    A degree-7 piece is fixed by its derivatives 0..3 at both ends (Hermite form), so the
    unknowns are derivatives 0..3 at the interior knots, shared by the pieces meeting there
    (continuity by construction), each scaled by the knot's time scale to order one; the
    linear least squares is solved through its banded normal equations.
    """
    m = knots.size - 1
    dur = np.diff(knots)
    tau = np.empty(m + 1)
    tau[0], tau[-1] = dur[0], dur[-1]
    tau[1:-1] = np.sqrt(dur[:-1] * dur[1:])
    k = np.arange(4)
    # s-derivative k of piece j at a knot = (T_j / tau_knot)^k * the knot's scaled value
    ratio = np.concatenate([(dur / tau[:-1])[:, None] ** k, (dur / tau[1:])[:, None] ** k], axis=1)  # (m, 8)
    ts = [np.linspace(a, b, samples_per_piece + 1) for a, b in zip(knots[:-1], knots[1:])]
    ts += [np.linspace(a, b, 9) for a, b in zip(traj.breaks[:-1], traj.breaks[1:])]
    t = np.unique(np.concatenate(ts))
    piece = np.clip(np.searchsorted(knots, t, side="right") - 1, 0, m - 1)
    s = (t - knots[piece]) / dur[piece]
    weights = (s[:, None] ** np.arange(8)[None, :]) @ _HERMITE_INV * ratio[piece]  # (N, 8) on the piece's values
    col = piece[:, None] * 4 + np.arange(8)[None, :]  # global value index: knot * 4 + derivative
    fixed = np.zeros((4 * (m + 1), 4))
    fixed[0] = traj(traj.t_start)  # rest: derivatives 1..3 stay zero at both ends
    fixed[4 * m] = traj(traj.t_end)
    is_free = np.ones(4 * (m + 1), dtype=bool)
    is_free[:4] = False
    is_free[4 * m:] = False
    free_index = np.cumsum(is_free) - 1
    n_free = int(is_free.sum())
    target = traj(t) - np.einsum("nb,nba->na", weights, fixed[col])
    rows = np.broadcast_to(np.arange(t.size)[:, None], col.shape)
    keep = is_free[col]
    a = sp.csr_matrix((weights[keep], (rows[keep], free_index[col][keep])), shape=(t.size, n_free))
    z = fixed.copy()
    if n_free:
        # normal equations: banded (a sample sees the 8 values of its piece's two knots), with
        # one step of iterative refinement; a sparse LU, no dense least squares
        lu = sp.linalg.splu((a.T @ a).tocsc())
        x = lu.solve(a.T @ target)
        x = x + lu.solve(a.T @ (target - a @ x))
        z[is_free] = x
    q = np.concatenate([z[:-4].reshape(m, 4, 4), z[4:].reshape(m, 4, 4)], axis=1) * ratio[:, :, None]
    coef_s = np.einsum("pq,mqa->mpa", _HERMITE_INV, q)
    coef_t = coef_s / dur[:, None, None] ** np.arange(8)[None, :, None]
    return Trajectory.from_local_coefficients(dur, coef_t, t_start=traj.t_start, name=f"{traj.name} refit".strip())


def _piece_errors(fit: Trajectory, traj: Trajectory) -> np.ndarray:
    """Largest position distance on each piece of ``fit``, m, on the samples of
    :func:`max_position_deviation` (so the largest is that deviation)."""
    t = _dense_times(fit, traj)
    err = np.linalg.norm(fit.position(t) - traj.position(t), axis=1)
    piece = np.clip(np.searchsorted(fit.breaks, t, side="right") - 1, 0, fit.n_segments - 1)
    out = np.zeros(fit.n_segments)
    np.maximum.at(out, piece, err)
    return out


def refit_pieces(traj: Trajectory, max_pieces: int = MAX_PIECES, tolerance_m: float = 0.01) -> RefitResult:
    """Fit ``traj`` with at most ``max_pieces`` degree-7 pieces within ``tolerance_m`` of its positions.

    The fit is continuous up to jerk (hence acceleration), meets ``traj`` at both ends and
    rests there (velocity, acceleration and jerk zero). Pieces are added one at a time by
    splitting the piece that deviates most (at the input breakpoint nearest its middle, or
    at its middle), each time refitting all pieces in least squares, until the deviation is
    within ``tolerance_m`` or ``max_pieces`` is reached. The deviation is measured by
    :func:`max_position_deviation` (64 samples a piece of either trajectory, every
    breakpoint, and finer samples around the largest). A trajectory that already
    has at most ``max_pieces`` pieces is returned as is.

    Args:
        traj: any degree.
        max_pieces: most pieces allowed (default 31, the Crazyflie's memory), >= 1.
        tolerance_m: largest position deviation allowed, m, > 0.
    Returns:
        A :class:`RefitResult`; not meeting the tolerance is a status, not an exception.
    Raises:
        TrajectoryError: ``max_pieces`` or ``tolerance_m`` out of range.
    """
    if isinstance(max_pieces, bool) or not isinstance(max_pieces, (int, np.integer)) or max_pieces < 1:
        raise TrajectoryError(f"refit_pieces: max_pieces must be an integer >= 1, got {max_pieces!r}")
    tol = float(tolerance_m)
    if not np.isfinite(tol) or tol <= 0:
        raise TrajectoryError(f"refit_pieces: tolerance_m must be a positive number of metres, got {tolerance_m!r}")
    if traj.n_segments <= max_pieces:
        return RefitResult(RefitStatus.FITTED, f"{traj.n_segments} pieces: no refit needed", traj,
                           traj.n_segments, 0.0, tol)
    knots = np.array([traj.t_start, traj.t_end])
    inner = traj.breaks[1:-1]
    best: tuple[float, Trajectory] | None = None
    while True:
        fit = _fit(traj, knots)
        err = _piece_errors(fit, traj)
        dev = max(float(err.max()), max_position_deviation(fit, traj)) if err.max() <= tol else float(err.max())
        if best is None or dev < best[0]:
            best = (dev, fit)
        if dev <= tol or knots.size - 1 >= max_pieces:
            break
        i = int(np.argmax(err))
        a, b = knots[i], knots[i + 1]
        mid = 0.5 * (a + b)
        cand = inner[(inner > a + 0.25 * (b - a)) & (inner < b - 0.25 * (b - a))]
        cut = float(cand[np.argmin(np.abs(cand - mid))]) if cand.size else mid
        knots = np.sort(np.append(knots, cut))
    dev, fit = best
    if dev <= tol:
        msg = (f"refit {traj.n_segments} pieces into {fit.n_segments} (degree 7, continuous up to jerk, at rest at "
               f"the ends), largest position deviation {dev:.4g} m <= {tol:g} m")
        logger.info("crazyflie: %s", msg)
        return RefitResult(RefitStatus.FITTED, msg, fit, fit.n_segments, dev, tol)
    msg = (f"the best refit of {traj.n_segments} pieces into {fit.n_segments} deviates {dev:.4g} m from the "
           f"trajectory, more than the tolerance {tol:g} m; allow a larger tolerance, or use fewer waypoints "
           "(a coarser plan)")
    return RefitResult(RefitStatus.TOLERANCE_NOT_MET, msg, None, fit.n_segments, dev, tol)


# ---------------------------------------------------------------------------- export
@dataclass(frozen=True, slots=True)
class CrazyflieExport:
    """What :func:`export_crazyflie` wrote.

    Attributes:
        path: the CSV file.
        n_pieces: pieces written.
        refit: the trajectory was refit to fit the firmware's memory.
        max_deviation_m: largest position distance between the CSV read back and the input
            trajectory, m (dense sample; about 0 without a refit).
        float32_deviation_m: the same with the pieces evaluated in float32 as the firmware
            does, m.
        tolerance_m: the refit tolerance, m (None: no refit allowed).
    """

    path: Path
    n_pieces: int
    refit: bool
    max_deviation_m: float
    float32_deviation_m: float
    tolerance_m: float | None


def export_crazyflie(traj: Trajectory, path: str | Path, refit_tolerance_m: float | None = None,
                     max_pieces: int = MAX_PIECES, limits: FeasibilityLimits | None = None,
                     world: World | None = None) -> CrazyflieExport:
    """Write ``traj`` as a Crazyswarm CSV the firmware can hold, verified by reading the file back.

    With more than ``max_pieces`` pieces, ``traj`` is refit (:func:`refit_pieces`) when
    ``refit_tolerance_m`` is given, else refused. The written file is read back and
    evaluated on a dense sample before it replaces ``path``: within ``refit_tolerance_m`` of
    ``traj`` (refit) or 1e-9 m (as is), and inside the flyable ``limits`` (default
    :class:`~quadopt.flatness.FeasibilityLimits`, the Crazyflie's: checked on what the file
    holds, a refit included, at the generators' :data:`~quadopt.flatness.SAMPLES_PER_PIECE`), and,
    with ``world``, clear of its obstacles and bounds (:func:`first_contact`: a refit with a loose
    tolerance can cut through a wall), else nothing is written.

    Raises:
        TrajectoryError: too many pieces without a tolerance, a refit that misses the
            tolerance, degree above 7 (each message says how to get under the limit).
        InfeasibleExportError: the file's trajectory exceeds the flyable limits or meets ``world``.
        ExportError: the file cannot be written (nothing was written).
    """
    rows = crazyflie_rows(traj)
    out, refit = traj, False
    if rows.shape[0] > max_pieces:
        if refit_tolerance_m is None:
            raise TrajectoryError(_too_many(rows.shape[0], max_pieces))
        fit = refit_pieces(traj, max_pieces, refit_tolerance_m)
        if not fit.success:
            raise TrajectoryError(f"crazyflie export: {traj.n_segments} pieces do not fit in the firmware's "
                                  f"{max_pieces}: {fit.message}")
        assert fit.trajectory is not None  # a successful refit holds its trajectory
        out, refit = fit.trajectory, True
        rows = crazyflie_rows(out)
    p = Path(path)
    scale = max(1.0, float(np.abs(traj.local_coefficients()).max()))
    if refit:
        assert refit_tolerance_m is not None  # a refit is only made with a tolerance (above)
        tol = float(refit_tolerance_m)
    else:
        tol = ROUND_TRIP_TOL_M * scale
    measured: dict[str, float] = {}

    def verify(tmp: Path) -> None:
        back = read_crazyflie_csv(tmp, t_start=traj.t_start)
        if back.n_segments > max_pieces:
            raise TrajectoryError(f"crazyflie export {p}: the file read back has {back.n_segments} pieces; not written")
        dev = max_position_deviation(back, traj)
        if not dev <= tol:
            raise TrajectoryError(f"crazyflie export {p}: the file read back deviates {dev:.4g} m from the "
                                  f"trajectory (tolerance {tol:g} m); not written")
        over = check_feasibility(back, limits=limits, samples_per_piece=SAMPLES_PER_PIECE).violations
        if over:
            remedy = ("a looser refit tolerance will not help, fewer pieces will (fewer waypoints, fewer pieces "
                      "per segment)" if refit else
                      "a lower acceleration, or a generator that keeps to the limits such as timeopt")
            raise InfeasibleExportError(
                f"crazyflie export {p}: the trajectory{' as refit' if refit else ''} exceeds the vehicle's flyable "
                f"limits ({'; '.join(over)}), so a Crazyflie would not fly it as planned; not written ({remedy})",
                reason=f"the trajectory{' as refit' if refit else ''} exceeds the vehicle's flyable limits "
                       f"({'; '.join(over)}); {remedy}")
        hit = None if world is None else first_contact(back, world)
        if world is not None and hit is not None:
            hint = " (a tighter --export-crazyflie-refit tolerance keeps it nearer the original)" if refit else ""
            where = f"the trajectory{' as refit' if refit else ''} {hit.describe(world)}{hint}"
            raise InfeasibleExportError(f"crazyflie export {p}: {where}; not written", reason=where)
        measured["dev"] = dev

    _write_atomic(p, _csv_text(rows), verify)
    dev32 = _float32_deviation(traj, rows)
    if dev32 > max(tol, 1e-4):
        logger.warning("crazyflie: %s evaluated in float32, as the firmware does, deviates %.3g m", p, dev32)
    return CrazyflieExport(p, int(rows.shape[0]), refit, measured["dev"], dev32,
                           float(refit_tolerance_m) if refit_tolerance_m is not None else None)
