"""The ``quadopt`` command line: a thin argparse shell over library calls.

Each built-in subcommand lives in its own public module of this package and exposes
``register(subparsers)``, which adds its parser and sets ``func``; modules are found
with :mod:`pkgutil`, in alphabetical order. Other distributions
add subcommands through the entry-point group ``quadopt.commands`` (a callable taking the
subparsers object). Exit codes: 0 success, 2 bad input or an output that cannot be written
(one line on stderr; under ``--json`` also ``{"status": "error", "exit_code", "command",
"message"}`` on stdout), 3 no path, 4 a flight, step or generation that failed (collision,
divergence, missed goal, controller failure, infeasible), 1 an internal error (a bug: one line
on stderr, the traceback with ``-vv``), 130 interrupted, 141 stdout's reader left (``| head``).
"""

from __future__ import annotations

import argparse
import errno
import importlib
import json
import logging
import os
import pkgutil
import select
import sys
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from quadopt.cli._common import collecting_warnings, terminate_as_interrupt, with_logged_warnings
from quadopt.errors import QuadoptError
from quadopt.native_output import reserved_stdout
from quadopt.resources import MEMORY_LIMIT_ENV

__all__ = ["main", "UsageError"]

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_NO_PATH = 3
EXIT_FAILED = 4
EXIT_BROKEN_PIPE = 141  # 128 + SIGPIPE, as a shell reports a command killed by it


class UsageError(Exception):
    """The command line cannot be parsed (an unknown option, a value of the wrong type); its text
    is the one-line message. :func:`main` reports it with exit code 2."""


class _Parser(argparse.ArgumentParser):
    """argparse whose errors are a :class:`UsageError` (one line), not an exit from inside parsing."""

    def error(self, message: str) -> None:  # type: ignore[override]
        raise UsageError(f"{self.prog}: error: {message}")


def build_parser() -> argparse.ArgumentParser:
    """The full parser with every built-in and plugin subcommand."""
    parser = _Parser(prog="quadopt", description="Quadrotor planning, trajectories and control "
                     "on a simulated Crazyflie 2.0.")
    import quadopt

    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output (repeatable)")
    parser.add_argument("--version", action="version", version=f"quadopt {quadopt.__version__}")
    parser.add_argument("--memory-limit", type=float, metavar="GB",
                        help="refuse work whose estimated memory exceeds this (default 2 GB, or "
                             "$QUADOPT_MEMORY_LIMIT_GB)")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser, metavar="COMMAND")
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            importlib.import_module(f"{__name__}.{info.name}").register(sub)
    for ep in entry_points(group="quadopt.commands"):
        try:
            ep.load()(sub)
        except Exception as exc:  # a broken plugin command must not break the CLI
            logging.getLogger(__name__).warning("cli: command plugin %s failed to load: %s", ep.name, exc)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI on ``argv`` (default: ``sys.argv[1:]``); returns the exit code. SIGTERM, from the
    first line on, ends it as Ctrl-C does (exit 130, and its JSON object under ``--json``)."""
    words = sys.argv[1:] if argv is None else list(argv)
    with terminate_as_interrupt():
        try:
            return _main(words)
        except KeyboardInterrupt:  # before the command ran (its imports, the parsing) or after it
            _say(sys.stderr, "quadopt: interrupted\n")
            if any(len(w) > 3 and "--json".startswith(w) for w in words):
                _say(sys.stdout, json.dumps({"status": "interrupted", "exit_code": 130, "message": "interrupted"})
                     + "\n")
            return 130


def _main(words: list[str]) -> int:
    """:func:`main` on the words ``words``."""
    if sys.stderr is None:  # closed when the command started: its diagnostics go nowhere, the exit code stays
        sys.stderr = open(os.devnull, "w", encoding="utf-8")  # noqa: SIM115 - for the process's life
    parser = build_parser()
    try:
        args = parser.parse_args(words)
    except UsageError as exc:  # under --json too, stdout holds the one JSON object
        _say(sys.stderr, f"{exc}\n")
        if any(len(w) > 3 and "--json".startswith(w) for w in words):  # argparse takes --js for --json
            _say(sys.stdout, json.dumps({"status": "error", "exit_code": EXIT_BAD_INPUT, "message": str(exc)}) + "\n")
        return EXIT_BAD_INPUT
    if args.memory_limit is not None:  # the CLI's own setting, inherited by the workers it starts
        if not (args.memory_limit > 0 and args.memory_limit < float("inf")):
            return _failed(args, EXIT_BAD_INPUT, f"error: --memory-limit must be a positive number of GB, got "
                           f"{args.memory_limit}")
        os.environ[MEMORY_LIMIT_ENV] = repr(args.memory_limit)
    if sys.stdout is None:  # closed when the command started (>&-): no output could be given
        return _failed(args, EXIT_BAD_INPUT, "error: stdout is closed; redirect it to a file or /dev/null instead")
    level = logging.WARNING - 10 * min(args.verbose, 2)
    # library messages are led by their component's name, so the format adds only the level
    logging.basicConfig(level=level, format="%(levelname)s: %(message)s", stream=sys.stderr)
    with collecting_warnings():  # also around _failed: an error's JSON object has the warnings too
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    """Run the parsed command; every failure becomes its exit code and one message (:func:`_failed`)."""
    try:
        # under --json, stdout holds the one JSON object: native libraries' output goes to stderr
        with reserved_stdout(bool(getattr(args, "json", False))):
            return int(args.func(args) or 0)
    except QuadoptError as exc:
        return _failed(args, EXIT_BAD_INPUT, f"error: {exc}")
    except UsageError as exc:  # a command's own parser.error() after parsing
        return _failed(args, EXIT_BAD_INPUT, str(exc).split(": ", 1)[-1])
    except MemoryError:  # a grid or a flight too large for this machine: bad input, not a crash
        return _failed(args, EXIT_BAD_INPUT, "error: out of memory; choose a coarser resolution, a smaller world or "
                       "a shorter duration")
    except KeyboardInterrupt as exc:  # a command may say what was kept
        return _failed(args, 130, f"interrupted: {exc}" if str(exc) else "interrupted")
    except BrokenPipeError as exc:
        if _reader_left(sys.stdout):  # the reader of stdout left (`| head`): nothing more to say to it
            _silence_stdout()
            return EXIT_BROKEN_PIPE
        # another pipe broke (a plugin's own, or stderr written around quadopt.outputs.safe_stderr): the
        # machine's or the user's setup, as a full disk is
        return _failed(args, EXIT_BAD_INPUT, f"error: a pipe the command wrote to was closed by its reader: {exc}")
    except Exception as exc:
        logging.getLogger(__name__).debug("traceback", exc_info=True)
        if isinstance(exc, OSError) and _machine_error(exc):  # a full disk, a permission, a user's path
            return _failed(args, EXIT_BAD_INPUT, f"error: {exc}")
        return _failed(args, EXIT_INTERNAL, f"internal error: {type(exc).__name__}: {exc} (a bug in quadopt or a "
                       "plugin; -vv prints the traceback)")


def _failed(args: argparse.Namespace, code: int, message: str) -> int:
    """Report a failed command: one line on stderr and, under ``--json``, the one JSON object on stdout."""
    name = command_name(args)
    _say(sys.stderr, f"{name}: {message}\n")
    if getattr(args, "json", False):
        obj = with_logged_warnings({"status": "error" if code != 130 else "interrupted", "exit_code": code,
                                    "command": name, "message": message})
        _say(sys.stdout, json.dumps(obj) + "\n")
    return code


def _say(stream: Any, text: str) -> None:
    """Write ``text`` to ``stream`` if it can take it (a closed, full or missing stream takes nothing:
    the exit code still says what happened)."""
    try:
        stream.write(text)
        stream.flush()
    except BrokenPipeError:
        if stream is sys.stdout:
            _silence_stdout()
    except (AttributeError, OSError, ValueError):  # None (closed at start), /dev/full, closed file
        pass


def _reader_left(stream: Any) -> bool:
    """Whether ``stream`` is a pipe whose reader has closed it (poll reports an error on its write
    end); True when that cannot be told, as a broken pipe is most likely stdout's."""
    try:
        poller = select.poll()
        poller.register(stream.fileno(), select.POLLOUT)
        return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))
    except (AttributeError, OSError, ValueError):  # no poll (Windows), no descriptor, closed
        return True


def _silence_stdout() -> None:
    """Point descriptor 1 at the null device, so the interpreter's flush at exit raises nothing."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.close(devnull)
    except OSError:
        pass


def command_name(args: argparse.Namespace) -> str:
    """The command as typed, subcommand included ("quadopt study run")."""
    subs = [v for k, v in vars(args).items() if k.endswith("_command") and isinstance(v, str)]
    return " ".join(["quadopt", args.command, *subs])


#: errno values that say something about the machine (space, permissions, limits), not about quadopt.
_MACHINE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS, errno.EMFILE, errno.ENFILE,
                   errno.EIO, errno.ENAMETOOLONG, errno.EFBIG}


def _machine_error(exc: OSError) -> bool:
    """Whether ``exc`` is the machine's or the user's (bad input) rather than a bug: a full disk, a
    permission or a limit, or a file named outside quadopt's own package (a user's path)."""
    if exc.errno in _MACHINE_ERRNOS:
        return True
    if exc.filename is None:
        return False
    package = Path(__file__).resolve().parents[1]
    try:
        return not Path(str(exc.filename)).resolve().is_relative_to(package)
    except (OSError, ValueError):
        return True
