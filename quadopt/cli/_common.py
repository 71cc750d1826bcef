"""Pieces shared by the subcommands: option groups, JSON output, world resolution."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from pathlib import Path
from typing import Any


from quadopt.errors import ParameterError
from quadopt.jsonable import to_jsonable


def print_json(obj: Any) -> None:
    """Print one JSON object on stdout."""
    sys.stdout.write(json.dumps(to_jsonable(obj)) + "\n")


def parse_params(items: list[str] | None, option: str = "--param") -> dict[str, Any]:
    """Parse ``items``, ``KEY=VALUE`` plugin parameters of ``option``; values are JSON (numbers,
    true/false, lists), else strings.

    Raises:
        ParameterError: an item without ``=``.
    """
    out: dict[str, Any] = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ParameterError(f"{option} takes KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(text.lower() if text.lower() in ("true", "false") else text)
        except json.JSONDecodeError:
            out[key] = text
    return out


def check_output_file(path: str | None, option: str = "--plot") -> None:
    """Refuse, before any work, a figure file ``path`` that cannot be written.

    Args:
        path: the file named on the command line, or None (nothing to check).
        option: the option's name for the message.
    Raises:
        ParameterError: its folder is missing or not writable, or matplotlib lacks its format.
    """
    if path is None:
        return
    from matplotlib.backend_bases import FigureCanvasBase

    folder = Path(path).resolve().parent
    if not folder.is_dir() or not os.access(folder, os.W_OK):
        raise ParameterError(f"{option} {path}: folder {folder} does not exist or is not writable")
    fmt = Path(path).suffix[1:].lower()
    formats = FigureCanvasBase.get_supported_filetypes()
    if fmt and fmt not in formats:
        raise ParameterError(f"{option} {path}: unknown figure format {fmt!r}; use one of {', '.join(sorted(formats))}")


def add_export_refit_option(p: argparse.ArgumentParser) -> None:
    """Add ``--export-crazyflie-refit TOL`` to ``p`` (beside its ``--export-crazyflie FILE``)."""
    p.add_argument("--export-crazyflie-refit", type=float, metavar="TOL",
                   help="a trajectory of more than 31 pieces (the Crazyflie's memory) is refit into at most 31 "
                        "degree-7 pieces within TOL m of its positions, checked on the written CSV; without it, "
                        "such a trajectory is refused (exit 2). Keep TOL well inside the safety margin")


def check_export_options(args: argparse.Namespace) -> None:
    """Refuse, before any work, an ``--export-crazyflie`` file that cannot be written (missing
    folder, a folder, a read-only folder) and a bad ``--export-crazyflie-refit``.

    Raises:
        ParameterError: one line naming the option, the path and the problem.
    """
    from quadopt.crazyflie import ExportError, check_export_path

    path = getattr(args, "export_crazyflie", None)
    tol = getattr(args, "export_crazyflie_refit", None)
    if tol is not None:
        if path is None:
            raise ParameterError("--export-crazyflie-refit needs --export-crazyflie FILE")
        if not (math.isfinite(tol) and tol > 0):
            raise ParameterError(f"--export-crazyflie-refit must be a positive number of metres, got {tol!r}")
    if path is not None:
        try:
            check_export_path(path)
        except ExportError as exc:
            raise ParameterError(f"--export-crazyflie {exc}") from None


def write_export(traj: Any, args: argparse.Namespace) -> dict[str, Any]:
    """Write ``traj`` to ``--export-crazyflie`` (refit under ``--export-crazyflie-refit``); the
    fields it adds to the command's JSON.

    Raises:
        TrajectoryError: too many pieces for the firmware without (or beyond) the refit.
        ExportError: the file could not be written (nothing was).
    """
    from quadopt.crazyflie import ExportError, export_crazyflie

    try:
        res = export_crazyflie(traj, args.export_crazyflie, refit_tolerance_m=getattr(args, "export_crazyflie_refit", None))
    except ExportError as exc:
        raise ExportError(f"--export-crazyflie {exc}") from None
    return {"export_crazyflie": str(res.path), "export_crazyflie_pieces": res.n_pieces,
            "export_crazyflie_refit": res.refit, "export_crazyflie_max_deviation_m": res.max_deviation_m}


def export_line(fields: dict[str, Any]) -> str:
    """One line of text on what :func:`write_export` wrote, from its ``fields``."""
    return (f"exported {fields['export_crazyflie_pieces']} pieces to {fields['export_crazyflie']}"
            + (f" (refit, largest position deviation {fields['export_crazyflie_max_deviation_m']:.4f} m)"
               if fields["export_crazyflie_refit"] else "") + "\n")


def add_plant_option(p: argparse.ArgumentParser) -> None:
    """Add ``--plant KEY=VALUE ...`` to the parser ``p``."""
    from quadopt.vehicle import PLANT_KEYS

    p.add_argument("--plant", nargs="+", metavar="KEY=VALUE", default=[],
                   help="plant differs from the controller's model: " + ", ".join(PLANT_KEYS))


def resolution_arg(values: list[float] | None) -> float | list[float] | None:
    """The parsed ``values`` of ``--resolution R`` or ``--resolution RX RY RZ``, m (None: not given)."""
    if values is None:
        return None
    if len(values) not in (1, 3):
        raise ParameterError(f"--resolution takes one value or three, got {len(values)}")
    return values[0] if len(values) == 1 else values


def add_world_options(p: argparse.ArgumentParser, default_world: str | None = "maze1") -> None:
    """Add ``--world`` (default ``default_world``) ``--resolution --margin --start --goal`` to ``p``."""
    p.add_argument("--world", default=default_world, help="shipped world name or JSON file "
                   f"(default: {default_world}; `quadopt worlds` lists them)")
    p.add_argument("--resolution", type=float, nargs="+", metavar="R",
                   help="grid resolution, m: one value or three (default: world file, else 0.125)")
    p.add_argument("--margin", type=float, help="safety margin, m (default: world file, else 0.3)")
    p.add_argument("--start", type=float, nargs=3, metavar=("X", "Y", "Z"), help="start, m (default: world's)")
    p.add_argument("--goal", type=float, nargs=3, metavar=("X", "Y", "Z"), help="goal, m (default: world's)")
