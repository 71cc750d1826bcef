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

__all__ = ["to_jsonable", "read_json", "read_bytes_limited"]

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
        error: the file cannot be read, is a folder, is not UTF-8, is not valid JSON, holds a key
            twice, or is nested too deeply to parse; the message names ``path`` and the problem.
        ResourceLimitError: parsing it would exceed the memory limit (standard input, a pipe or
            a device is read only up to that).
    """
    label = "standard input" if str(path) == "-" else str(path)
    try:
        if str(path) == "-":
            raw = _read_limited(sys.stdin.buffer, label)
        else:
            p = Path(path)
            if p.is_dir():
                raise error(f"{label}: {what} is a folder; name a JSON file")
            raw = read_bytes_limited(p, label)
        text = raw.decode("utf-8-sig")  # a byte-order mark is tolerated
    except OSError as exc:
        raise error(f"{label}: cannot read {what}: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise error(f"{label}: {what} is not a UTF-8 text file (byte {exc.start}: {exc.reason})") from None
    try:
        return json.loads(text, object_pairs_hook=_unique_keys)
    except _DuplicateKey as exc:
        raise error(f"{label}: {what} holds the key {exc.args[0]!r} twice in one object; which one is meant "
                    "is not clear") from None
    except json.JSONDecodeError as exc:
        raise error(f"{label}: {what} is malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise error(f"{label}: {what} is nested too deeply to parse (thousands of levels); "
                    "no valid input nests like that") from None
    except ValueError:  # an integer of more digits than Python converts (sys.get_int_max_str_digits)
        raise error(f"{label}: {what} holds a number Python cannot read (an integer of more than "
                    f"{sys.get_int_max_str_digits()} digits)") from None


class _DuplicateKey(ValueError):
    pass


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in pairs:
        if k in out:
            raise _DuplicateKey(k)
        out[k] = v
    return out


#: Standard input, a pipe or a device is read in pieces of this many bytes, the memory checked after each.
_READ_CHUNK = 1 << 20


def read_bytes_limited(path: Path, label: str) -> bytes:
    """The bytes of the file ``path`` (``label`` names it in messages), refused before it is read
    when parsing it (JSON or TOML, :data:`BYTES_PER_JSON_BYTE` per byte) would exceed the memory
    limit; a pipe (``<(quadopt plan --json)``) or a device, whose size is unknown, is read only up
    to that.

    Raises:
        ResourceLimitError: the file is too large for the memory limit.
        OSError: it cannot be read.
    """
    if path.exists() and not path.is_file():
        with path.open("rb") as stream:
            return _read_limited(stream, label)
    size = path.stat().st_size
    check_memory(f"reading {label} ({size / 1e6:.3g} MB)", size * BYTES_PER_JSON_BYTE, "give a smaller file")
    return path.read_bytes()


def _read_limited(stream: Any, label: str) -> bytes:
    """All of ``stream``, refused (ResourceLimitError) as soon as parsing what was read would exceed
    the memory limit: an endless or huge input is not read to the end."""
    parts: list[bytes] = []
    n = 0
    while chunk := stream.read(_READ_CHUNK):
        parts.append(chunk)
        n += len(chunk)
        check_memory(f"reading {label} (over {n / 1e6:.3g} MB of JSON so far)", n * BYTES_PER_JSON_BYTE,
                     "give a smaller input")
    return b"".join(parts)
