"""Keep stdout for one result: whatever native libraries print goes to stderr.

Compiled solvers and planners write to the process's file descriptor 1 at the C level
(``printf``, ``std::cout``), beyond the reach of ``sys.stdout``; OSQP 1.1.3, for one, prints
"Polishing not needed" whatever its verbosity. A command whose stdout is a machine-readable
object (``--json``) runs inside :func:`reserved_stdout`: descriptor 1 points at stderr for the
duration, the C library's buffers are flushed before it is restored, and ``sys.stdout`` is
a stream on the real stdout, so Python code writing its result there (``sys.stdout.write``,
``print``) still reaches it. Python-level chatter from extension modules is the libraries'
callers' to route (:func:`quadopt.trajectories._corridor_qp.solve_qp` logs OSQP's).

The redirection is process-wide (descriptor 1 is shared by every thread and every child
process started inside the block); it is meant for a command-line process, not a library
call.
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import logging
import os
import sys
from collections.abc import Iterator

__all__ = ["reserved_stdout"]

logger = logging.getLogger(__name__)


def _flush_c_stdio() -> None:
    """``fflush(NULL)``: write out the C library's buffered output (printf) before the switch."""
    try:
        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError):  # no C library with fflush (not POSIX): nothing buffered to lose
        pass


def _flush_python() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (AttributeError, OSError, ValueError):  # a closed or missing stream
            pass


@contextlib.contextmanager
def reserved_stdout(enabled: bool = True) -> Iterator[None]:
    """Within the block, descriptor 1 (native output) goes to stderr; ``sys.stdout`` stays the real stdout.

    Args:
        enabled: False makes the block a no-op (a command without ``--json``).

    When descriptor 1 or 2 cannot be duplicated (closed), the block runs unprotected.
    """
    if not enabled:
        yield
        return
    _flush_python()
    _flush_c_stdio()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    try:
        os.dup2(2, 1)
    except OSError:
        os.close(saved)
        yield
        return
    old_stdout = sys.stdout
    try:
        uses_fd1 = old_stdout is not None and old_stdout.fileno() == 1
    except (AttributeError, OSError, ValueError, io.UnsupportedOperation):
        uses_fd1 = False  # already redirected in Python (a test's capture): it does not use descriptor 1
    if uses_fd1:
        sys.stdout = io.TextIOWrapper(os.fdopen(os.dup(saved), "wb"), encoding=old_stdout.encoding,
                                      errors=old_stdout.errors, line_buffering=True)
    try:
        yield
    finally:
        _flush_python()
        _flush_c_stdio()
        if uses_fd1:
            stream, sys.stdout = sys.stdout, old_stdout
            try:
                stream.close()
            except OSError:
                pass
        os.dup2(saved, 1)
        os.close(saved)
