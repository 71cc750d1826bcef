"""Pieces shared by the subcommands: option groups, JSON output, world resolution."""

from __future__ import annotations

import argparse
import json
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
