"""JSON in and out: results to plain JSON values (``--json`` output, study records), and reading a
JSON file (or standard input) with one clear error for every way it can be bad."""

from __future__ import annotations

import json
import math
import sys
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from quadopt.errors import QuadoptError
from quadopt.resources import check_memory

__all__ = ["to_jsonable", "read_json"]

#: Python's objects of a parsed JSON file of numbers take about this many bytes per byte of text.
BYTES_PER_JSON_BYTE = 25


def to_jsonable(obj: Any) -> Any:
    """``obj`` with numpy arrays and scalars, tuples, enums and non-finite floats (to None) converted for JSON."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, Enum):
        return obj.value
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def read_json(path: str | Path, what: str, error: type[QuadoptError]) -> Any:
    """Parse the JSON file ``path`` (``"-"``: standard input).

    Args:
        path: the file, or ``"-"``.
        what: how messages name it (``"world file"``, ``"--waypoints"``).
        error: the exception type to raise.
    Raises:
        error: the file cannot be read, is not UTF-8, is not valid JSON, or is nested too deeply
            to parse; the message names ``path`` and the problem.
    """
    label = "standard input" if str(path) == "-" else str(path)
    try:
        if str(path) == "-":
            raw = sys.stdin.buffer.read()
        else:
            check_memory(f"reading {label} ({Path(path).stat().st_size / 1e6:.3g} MB of JSON)",
                         Path(path).stat().st_size * BYTES_PER_JSON_BYTE, "give a smaller file")
            raw = Path(path).read_bytes()
        text = raw.decode("utf-8-sig")  # a byte-order mark is tolerated
    except OSError as exc:
        raise error(f"{label}: cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{label}: {what} is not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{label}: {what} is malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise error(f"{label}: {what} is nested too deeply to parse (thousands of levels); "
                    "no valid input nests like that") from None
    except ValueError as exc:  # an integer of more digits than Python converts (sys.get_int_max_str_digits)
        raise error(f"{label}: {what} holds a number Python cannot read: {exc}") from None
