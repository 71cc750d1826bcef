"""Resource guards: memory estimated before the work that would need it, refused over a limit.

A grid, an A* search, a flight log, a trajectory's verification samples and a sweep are sized
before they are allocated; one that would take more than the memory limit is refused with a
:class:`ResourceLimitError` that states the estimate and how to get under it, rather than
running for minutes and gigabytes (and then failing, or taking the machine down).

The limit is :data:`DEFAULT_MEMORY_LIMIT_GB` (2 GB), or the environment variable
``QUADOPT_MEMORY_LIMIT_GB`` (``quadopt --memory-limit GB`` sets it for a command and the
worker processes it starts).
"""

from __future__ import annotations

import math
import os

from quadopt.errors import ResourceLimitError

__all__ = ["DEFAULT_MEMORY_LIMIT_GB", "MEMORY_LIMIT_ENV", "ResourceLimitError", "memory_limit_bytes",
           "check_memory"]

#: The memory a single allocation of quadopt's may take unless raised, GB.
DEFAULT_MEMORY_LIMIT_GB = 2.0
#: The environment variable that raises (or lowers) it, in GB.
MEMORY_LIMIT_ENV = "QUADOPT_MEMORY_LIMIT_GB"


def memory_limit_bytes() -> float:
    """The memory limit, bytes: ``$QUADOPT_MEMORY_LIMIT_GB`` GB, else :data:`DEFAULT_MEMORY_LIMIT_GB`.

    Raises:
        ResourceLimitError: the variable is not a positive number.
    """
    text = os.environ.get(MEMORY_LIMIT_ENV)
    if text is None:
        return DEFAULT_MEMORY_LIMIT_GB * 1e9
    try:
        gb = float(text)
    except ValueError:
        gb = math.nan
    if not (math.isfinite(gb) and gb > 0):
        raise ResourceLimitError(f"{MEMORY_LIMIT_ENV} must be a positive number of GB, got {text!r}")
    return gb * 1e9


def check_memory(what: str, estimate_bytes: float, advice: str) -> None:
    """Refuse ``what`` when its estimated memory ``estimate_bytes`` exceeds the limit.

    Args:
        what: the thing sized, for the message (``"the occupancy grid of 3.2e+09 voxels"``).
        estimate_bytes: its estimated memory, bytes.
        advice: how to get under the limit (``"choose a coarser --resolution"``).
    Raises:
        ResourceLimitError: naming ``what``, the estimate, the limit and ``advice``.
    """
    limit = memory_limit_bytes()
    if not estimate_bytes <= limit:  # NaN or inf count as over
        raise ResourceLimitError(f"{what} would need about {_size(estimate_bytes)}, more than the "
                                 f"{_size(limit)} limit; {advice}, or raise the limit with --memory-limit GB "
                                 f"(or {MEMORY_LIMIT_ENV})")


def _size(n_bytes: float) -> str:
    """``n_bytes`` in the unit that reads best (``8 kB``, ``3.2 MB``, ``25 GB``)."""
    for unit, scale in (("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes:.3g} bytes"
