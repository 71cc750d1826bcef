"""Pieces shared by the subcommands: option groups, KEY=VALUE parsing, JSON output, output checks."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import math
import signal
import sys
from collections.abc import Iterator, Sequence
from contextvars import ContextVar
from pathlib import Path
from typing import Any

from quadopt.errors import OutputError, ParameterError
from quadopt.jsonable import to_jsonable
from quadopt.outputs import FIGURE_FORMATS, check_output_dir, check_output_file
from quadopt.planning import REPORT_MARGIN_M, REPORT_RESOLUTION_M

__all__ = ["print_json", "collecting_warnings", "with_logged_warnings", "MAX_LOGGED_WARNINGS", "parse_params",
           "check_figure_file", "check_output_dir", "add_plant_option",
           "add_world_options", "add_controller_options", "resolution_arg"]


#: Most distinct logged warnings a command's JSON object repeats; the rest are counted.
MAX_LOGGED_WARNINGS = 20


class _LoggedWarnings(logging.Handler):
    """The first :data:`MAX_LOGGED_WARNINGS` distinct messages logged at WARNING or above while a
    command runs, and how many more were logged after them (memory stays bounded)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.messages: dict[str, None] = {}
        self.n_more = 0

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            if text in self.messages:
                return
            if len(self.messages) < MAX_LOGGED_WARNINGS:
                self.messages[text] = None
            else:
                self.n_more += 1
        except Exception:  # noqa: BLE001 - a malformed log call must not break the command
            self.handleError(record)


_COLLECTOR: ContextVar[_LoggedWarnings | None] = ContextVar("quadopt_logged_warnings", default=None)


@contextlib.contextmanager
def collecting_warnings() -> Iterator[None]:
    """Collect what is logged at WARNING or above in this process (it still goes to stderr) so that
    :func:`print_json` repeats it in the object's ``warnings``: under ``--json`` a warning is
    never only on stderr. What pool or Dask workers log stays on their stderr."""
    handler = _LoggedWarnings()
    root = logging.getLogger()
    root.addHandler(handler)
    token = _COLLECTOR.set(handler)
    try:
        yield
    finally:
        _COLLECTOR.reset(token)
        root.removeHandler(handler)


def with_logged_warnings(obj: dict[str, Any]) -> dict[str, Any]:
    """``obj`` with the warnings logged so far (inside :func:`collecting_warnings`) appended to its
    ``warnings`` list, each once; ``obj`` itself when none were logged."""
    handler = _COLLECTOR.get()
    if handler is None or not handler.messages:
        return obj
    own = list(obj.get("warnings") or [])
    own += [m for m in handler.messages if m not in own]
    if handler.n_more:
        own.append(f"... and {handler.n_more} more logged warnings (on stderr)")
    return {**obj, "warnings": own}


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout; a mapping gets the logged warnings
    (:func:`with_logged_warnings`)."""
    if isinstance(obj, dict):
        obj = with_logged_warnings(obj)
    sys.stdout.write(json.dumps(to_jsonable(obj)) + "\n")


def parse_params(items: list[str] | None, option: str = "--param") -> dict[str, Any]:
    """Parse ``items``, ``KEY=VALUE`` parameters of ``option``; values are JSON (numbers,
    true/false, lists), else strings.

    Raises:
        ParameterError: an item without ``=``, or a key given twice (no silent last-wins).
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ParameterError(f"{option} takes KEY=VALUE, got {item!r}")
        if key in out:
            raise ParameterError(f"{option}: {key} is given twice ({key}={json.dumps(out[key])} and {item}); "
                                 "give it once")
        try:
            out[key] = json.loads(text.lower() if text.lower() in ("true", "false") else text)
        except json.JSONDecodeError:
            out[key] = text
    return out


@contextlib.contextmanager
def terminate_as_interrupt() -> Iterator[None]:
    """While a command runs, SIGTERM (a scheduler's or ``kill``'s stop) ends it as Ctrl-C does:
    exit 130 with its message (and, under ``--json``, its JSON object); a sweep stops its pool and
    keeps every finished run. Off the main thread the signal is left as it is."""
    def stop(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def input_files(args: argparse.Namespace) -> list[str]:
    """The files a command reads, from its parsed ``args`` (``--world``, ``--waypoints``): what no
    output may replace."""
    return [str(v) for k in ("world", "waypoints") if isinstance(v := getattr(args, k, None), str)]


def check_figure_file(path: str | None, option: str = "--plot", inputs: Sequence[str] = ()) -> Path | None:
    """Refuse, before any work, a figure file ``path`` that cannot be written (None: nothing to check).

    Raises:
        OutputError: a folder, a missing or read-only folder, one of ``inputs``, or a suffix
            matplotlib cannot write.
    """
    return None if path is None else check_output_file(path, option, FIGURE_FORMATS, inputs)


def add_export_refit_option(p: argparse.ArgumentParser) -> None:
    """Add ``--export-crazyflie-refit TOL`` to ``p`` (beside its ``--export-crazyflie FILE``)."""
    p.add_argument("--export-crazyflie-refit", type=float, metavar="TOL",
                   help="a trajectory of more than 31 pieces (the Crazyflie's memory) is refit into at most 31 "
                        "degree-7 pieces within TOL m of its positions, checked on the written CSV; without it, "
                        "such a trajectory is refused (exit 2). Keep TOL well inside the safety margin")


def check_export_options(args: argparse.Namespace) -> None:
    """Refuse, before any work, an ``--export-crazyflie`` file that cannot be written (missing
    folder, a folder, a read-only folder, an input file of the command) and a bad
    ``--export-crazyflie-refit``.

    Raises:
        ParameterError: a bad ``--export-crazyflie-refit``. OutputError: the file cannot be written.
    """
    from quadopt.outputs import check_output_file

    path = getattr(args, "export_crazyflie", None)
    tol = getattr(args, "export_crazyflie_refit", None)
    if tol is not None:
        if path is None:
            raise ParameterError("--export-crazyflie-refit needs --export-crazyflie FILE")
        if not (math.isfinite(tol) and tol > 0):
            raise ParameterError(f"--export-crazyflie-refit must be a positive number of metres, got {tol!r}")
    if path is not None:
        check_output_file(path, "--export-crazyflie", inputs=input_files(args))


def write_export(traj: Any, args: argparse.Namespace, world: Any = None) -> tuple[dict[str, Any], str | None]:
    """Write ``traj`` to ``--export-crazyflie`` (refit under ``--export-crazyflie-refit``): the
    fields it adds to the command's JSON, and, when the file's trajectory would exceed the flyable
    limits or meet ``world`` (a :class:`~quadopt.world.World`, when known), why nothing was written
    (a warning; None when the file was written).

    Raises:
        TrajectoryError: too many pieces for the firmware without (or beyond) the refit.
        OutputError: the file could not be written (nothing was).
    """
    from quadopt.crazyflie import export_crazyflie
    from quadopt.errors import InfeasibleExportError

    try:
        res = export_crazyflie(traj, args.export_crazyflie,
                               refit_tolerance_m=getattr(args, "export_crazyflie_refit", None), world=world)
    except OutputError as exc:
        raise OutputError(f"--export-crazyflie {exc}") from None
    except InfeasibleExportError as exc:  # checked on what the file would hold
        return {}, f"not exported to {args.export_crazyflie}: {exc.reason}"
    return {"export_crazyflie": str(res.path), "export_crazyflie_pieces": res.n_pieces,
            "export_crazyflie_refit": res.refit, "export_crazyflie_max_deviation_m": res.max_deviation_m}, None


def export_line(fields: dict[str, Any]) -> str:
    """One line of text on what :func:`write_export` wrote, from its ``fields``."""
    return (f"exported {fields['export_crazyflie_pieces']} pieces to {fields['export_crazyflie']}"
            + (f" (refit, largest position deviation {fields['export_crazyflie_max_deviation_m']:.4f} m)"
               if fields["export_crazyflie_refit"] else "") + "\n")


def add_plant_option(p: argparse.ArgumentParser) -> None:
    """Add ``--plant KEY=VALUE ...`` to the parser ``p``."""
    from quadopt.vehicle import PLANT_KEYS

    p.add_argument("--plant", nargs="+", action="extend", metavar="KEY=VALUE", default=[],
                   help="plant differs from the controller's model: " + ", ".join(PLANT_KEYS))


def add_controller_options(p: argparse.ArgumentParser) -> None:
    """Add ``--controller NAME`` and ``--controller-param KEY=VALUE ...`` to ``p``."""
    from quadopt.pipeline import DEFAULT_CONTROLLER

    p.add_argument("--controller", default=DEFAULT_CONTROLLER,
                   help=f"controller name (default: {DEFAULT_CONTROLLER}, the report's; `quadopt controllers`)")
    p.add_argument("--controller-param", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="controller parameters (`quadopt controllers` lists them), e.g. feedforward=true kp_z=15")


def resolution_arg(values: list[float] | None) -> float | tuple[float, float, float] | None:
    """The parsed ``values`` of ``--resolution R`` or ``--resolution RX RY RZ``, m (None: not given)."""
    if values is None:
        return None
    if len(values) not in (1, 3):
        raise ParameterError(f"--resolution takes one value or three, got {len(values)}")
    return values[0] if len(values) == 1 else (values[0], values[1], values[2])


def add_world_options(p: argparse.ArgumentParser, default_world: str | None = "maze1",
                      query: bool = True) -> None:
    """Add ``--world`` (default ``default_world``), ``--resolution``, ``--margin`` and, with
    ``query``, ``--start --goal`` to ``p``."""
    p.add_argument("--world", default=default_world, help="shipped world name or JSON file "
                   f"(default: {default_world}; `quadopt worlds` lists them)")
    p.add_argument("--resolution", type=float, nargs="+", metavar="R",
                   help=f"grid resolution, m: one value or three (default: world file, else {REPORT_RESOLUTION_M:g})")
    p.add_argument("--margin", type=float,
                   help=f"safety margin, m (default: world file, else {REPORT_MARGIN_M:g})")
    if query:
        p.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "Z"), help="start, m (default: world's)")
        p.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"), help="goal, m (default: world's)")
