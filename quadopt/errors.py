"""Exceptions raised at quadopt's public boundaries.

Each subclasses a built-in (``ValueError`` or ``RuntimeError``) so callers may catch
either the quadopt type or the familiar built-in. Expected outcomes of a computation
(no path, an infeasible QP, a crash in simulation) are statuses on result objects,
not exceptions; these are for input that cannot be used.
"""

from __future__ import annotations

from typing import Any


class QuadoptError(Exception):
    """Base class of every quadopt exception."""


class WorldError(QuadoptError, ValueError):
    """A world file or world description is malformed or inconsistent."""


class ParameterError(QuadoptError, ValueError):
    """A parameter (vehicle, plant, gains, CLI option, study key) is unknown or out of range."""


class PlanningError(QuadoptError, ValueError):
    """A planning query cannot be posed: start or goal outside the bounds or in an obstacle."""


class TrajectoryError(QuadoptError, ValueError):
    """Waypoints or trajectory options cannot be used (too few points, NaN, bad times)."""


class InfeasibleExportError(TrajectoryError):
    """A trajectory is not written for the hardware: as the file holds it, it exceeds the
    vehicle's flyable limits (thrust, tilt, body rate, speed), so the vehicle would not fly it as
    planned.

    Args:
        message: the whole sentence, the file named.
        reason: why it is refused, without the file's name (default ``message``).
    """

    def __init__(self, message: str, reason: str = ""):
        super().__init__(message)
        self.reason = reason or message


class PluginError(QuadoptError, LookupError):
    """A planner, trajectory generator or controller name is not registered, or its plugin is broken."""


class ControllerError(QuadoptError, RuntimeError):
    """A controller cannot produce a command (its solver failed beyond recovery); the flight ends
    with a status, never a traceback."""


class OutputError(QuadoptError, OSError):
    """An output cannot be written: its folder is missing or read-only, a file stands where a
    folder is expected (or the reverse), or the disk is full."""


class ResourceLimitError(QuadoptError, MemoryError):
    """A grid, a search, a flight log or a sweep would need more memory than the limit
    (:mod:`quadopt.resources`); refused before it is allocated, with the estimate."""


class StudyError(QuadoptError, ValueError):
    """A study specification is malformed: unknown keys, bad values or an empty sweep."""


class WorldChangedError(StudyError):
    """A world's content is not the one its runs' ids were made from (the file was edited during
    the sweep): its runs are not flown, so no record holds a flight of other content than its id says."""


def expect_type(value: object, kind: type | tuple[type, ...], name: str,
                error: type[QuadoptError] | None = None) -> None:
    """Refuse ``value`` unless it is a ``kind`` (a public function's argument of the wrong type).

    Raises:
        ``error`` (default :class:`ParameterError`): naming ``name``, the type wanted and the one given.
    """
    if not isinstance(value, kind):
        kinds = kind if isinstance(kind, tuple) else (kind,)
        wanted = " or ".join(k.__name__ for k in kinds)
        article = "an" if wanted[0] in "AEIOU" else "a"
        raise (error or ParameterError)(f"{name} must be {article} {wanted}, got {type(value).__name__} "
                                        f"{value!r:.60}")


def as_floats(value: object, name: str, error: type[QuadoptError] | None = None) -> Any:
    """``value`` as a float numpy array (a number gives a 0-d array), or ``error`` (default
    :class:`ParameterError`) naming ``name``: text, ``None``, complex numbers or anything else that is
    not real numbers."""
    import numpy as np  # here, so that importing the errors costs nothing

    if value is None or isinstance(value, (str, bytes)):
        raise (error or ParameterError)(f"{name} must be numbers, got {type(value).__name__} {value!r:.60}")
    try:
        # complex: a cast would drop the imaginary part, with only a warning
        if np.iscomplexobj(value):  # type: ignore[arg-type]
            raise ValueError("complex")
        raw = np.asarray(value)
        if raw.dtype.kind in "USV":  # text (numpy would read "1" as 1.0) or raw bytes
            raise ValueError("text")
        return raw.astype(float, copy=False)
    except (TypeError, ValueError):
        raise (error or ParameterError)(f"{name} must be numbers, got {type(value).__name__} "
                                        f"{value!r:.60}") from None


def expect_number(value: object, name: str, error: type[QuadoptError] | None = None) -> None:
    """Refuse ``value`` unless it is a real number (a numpy scalar counts; a bool does not).

    Raises:
        ``error`` (default :class:`ParameterError`): naming ``name`` and what was given.
    """
    import numbers

    if getattr(value, "shape", None) == () and getattr(getattr(value, "dtype", None), "kind", "") in ("i", "u", "f"):
        return  # a 0-d numpy array of a real number
    if isinstance(value, bool) or not isinstance(value, numbers.Real):  # numpy's bool is not a Real either
        raise (error or ParameterError)(f"{name} must be a number, got {type(value).__name__} {value!r:.60}")
