"""Worlds: axis-aligned boxes inside axis-aligned bounds (SI units, world frame, z up).

The file layout is the one RotorPy and the course use::

    {"bounds": {"extents": [xmin, xmax, ymin, ymax, zmin, zmax]},
     "blocks": [{"extents": [xmin, xmax, ymin, ymax, zmin, zmax], "color": [r, g, b]}],
     "start": [x, y, z], "goal": [x, y, z], "resolution": 0.125 or [rx, ry, rz], "margin": 0.3}

``start``, ``goal``, ``resolution`` and ``margin`` are optional; other keys are ignored.
Every problem with a file raises :class:`~quadopt.errors.WorldError` naming the file and
the field.
"""

from __future__ import annotations

import difflib
import hashlib
import json
import logging
import math
import weakref
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numba
import numpy as np

from quadopt.errors import ParameterError, WorldError, as_floats, expect_type
from quadopt.jsonable import read_json
from quadopt.outputs import write_text

__all__ = ["World", "load_world", "shipped_worlds", "world_digest"]

logger = logging.getLogger(__name__)

_WORLD_PACKAGE = "quadopt.worlds"
# World.clearance: points per chunk (the blocks are visited nearest the chunk's box first).
_CLEARANCE_CHUNK = 64


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class World:
    """A known map: the flight volume and the box obstacles in it.

    Attributes:
        bounds_lower: lower corner of the flight volume, m, shape (3,).
        bounds_upper: upper corner of the flight volume, m, shape (3,).
        blocks_lower: lower corners of the obstacles, m, shape (n, 3).
        blocks_upper: upper corners of the obstacles, m, shape (n, 3).
        colors: RGB colour of each obstacle in [0, 1], or None where the file gives none.
        start: optional start position, m, shape (3,).
        goal: optional goal position, m, shape (3,).
        resolution: optional planning grid resolution per axis, m, shape (3,).
        margin: optional safety margin, m.
        name: a label (the shipped name or the file stem).
        extra: the file's keys that quadopt does not read, kept when the world is written.
    """

    bounds_lower: np.ndarray
    bounds_upper: np.ndarray
    blocks_lower: np.ndarray
    blocks_upper: np.ndarray
    colors: tuple[tuple[float, float, float] | None, ...] = ()
    start: np.ndarray | None = None
    goal: np.ndarray | None = None
    resolution: np.ndarray | None = None
    margin: float | None = None
    name: str = "world"
    extra: dict[str, Any] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        """Check a world built directly as :meth:`from_dict` checks a file's: the corners as
        float arrays of the right shapes, finite, every lower corner at or below its upper.

        Raises:
            WorldError: naming the field.
        """
        arrays = {}
        for name, shape in (("bounds_lower", (3,)), ("bounds_upper", (3,)), ("blocks_lower", (-1, 3)),
                            ("blocks_upper", (-1, 3))):
            value = getattr(self, name)
            try:
                a = np.asarray(value, dtype=float)
            except (TypeError, ValueError):
                a = np.zeros(0)
            if shape == (-1, 3) and a.size == 0:
                a = a.reshape(0, 3)  # no blocks
            if a.shape != shape and not (shape == (-1, 3) and a.ndim == 2 and a.shape[1] == 3):
                raise WorldError(f"world {self.name!r}: {name} must be {'3' if shape == (3,) else '(n, 3)'} "
                                 f"numbers, m, got {value!r:.60}")
            if not np.all(np.isfinite(a)):
                raise WorldError(f"world {self.name!r}: {name} must be finite, got {a.tolist()!r:.60}")
            if a is not value or a.flags.writeable:  # our own read-only copy: the caller's array stays theirs
                a = _readonly(np.array(a, dtype=float))
                object.__setattr__(self, name, a)
            arrays[name] = a
        if not np.all(arrays["bounds_lower"] < arrays["bounds_upper"]):
            raise WorldError(f"world {self.name!r}: the bounds' lower corner {arrays['bounds_lower'].tolist()} "
                             f"must lie below their upper corner {arrays['bounds_upper'].tolist()} on every axis")
        if arrays["blocks_lower"].shape != arrays["blocks_upper"].shape:
            raise WorldError(f"world {self.name!r}: {len(arrays['blocks_lower'])} lower and "
                             f"{len(arrays['blocks_upper'])} upper block corners; give one of each per block")
        inverted = np.any(arrays["blocks_lower"] > arrays["blocks_upper"], axis=1)
        if inverted.any():
            k = int(np.argmax(inverted))
            raise WorldError(f"world {self.name!r}: block {k}'s lower corner {arrays['blocks_lower'][k].tolist()} lies "
                             f"above its upper corner {arrays['blocks_upper'][k].tolist()}")
        if self.margin is not None and not (isinstance(self.margin, (int, float)) and math.isfinite(self.margin)
                                            and self.margin >= 0):
            raise WorldError(f"world {self.name!r}: margin must be a number >= 0 (m), got {self.margin!r}")
        if self.resolution is not None:
            r = np.asarray(self.resolution, dtype=float)
            if r.shape != (3,) or not np.all(np.isfinite(r) & (r > 0)):
                raise WorldError(f"world {self.name!r}: resolution must be 3 numbers > 0 (m), got {self.resolution!r}")
        for label in ("start", "goal"):
            p = getattr(self, label)
            if p is None:
                continue
            q = np.asarray(p, dtype=float)
            if q.shape != (3,) or not np.all(np.isfinite(q)):
                raise WorldError(f"world {self.name!r}: {label} must be 3 finite numbers (m), got {p!r}")
            if np.any(q < arrays["bounds_lower"]) or np.any(q > arrays["bounds_upper"]):
                raise WorldError(f"world {self.name!r}: {label} {q.tolist()} lies outside the bounds "
                                 f"{arrays['bounds_lower'].tolist()} - {arrays['bounds_upper'].tolist()}")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_dict(cls, data: Any, source: str = "<dict>", name: str | None = None) -> World:
        """Build a world from the parsed JSON layout, validating every field.

        Args:
            data: the parsed JSON object.
            source: where it came from, used in error messages (a path or ``<dict>``).
            name: label for the world; defaults to the stem of ``source``.
        Raises:
            WorldError: naming ``source`` and the offending field.
        """
        v = _Validator(source)
        if not isinstance(data, dict):
            v.fail("top level", f"must be a JSON object, got {type(data).__name__}")
        bounds = data.get("bounds")
        if bounds is None:
            v.fail("bounds", "is missing")
        if not isinstance(bounds, dict) or "extents" not in bounds:
            v.fail("bounds", 'must be an object {"extents": [xmin, xmax, ymin, ymax, zmin, zmax]}')
        blo, bhi = v.extents("bounds.extents", bounds["extents"], strict=True)

        blocks = data.get("blocks", [])
        if blocks is None:
            blocks = []
        if not isinstance(blocks, list):
            v.fail("blocks", f"must be a list, got {type(blocks).__name__}")
        lows, highs, colors = [], [], []
        for i, block in enumerate(blocks):
            where = f"blocks[{i}]"
            if not isinstance(block, dict) or "extents" not in block:
                v.fail(where, 'must be an object with "extents"')
            lo, hi = v.extents(f"{where}.extents", block["extents"], strict=False)
            lows.append(lo)
            highs.append(hi)
            colors.append(v.color(f"{where}.color", block.get("color")))
            if np.any(hi <= blo) or np.any(lo >= bhi):
                logger.warning("world: %s: %s lies wholly outside the bounds", source, where)

        start = v.point("start", data.get("start"), blo, bhi)
        goal = v.point("goal", data.get("goal"), blo, bhi)
        resolution = v.resolution("resolution", data.get("resolution"))
        margin = v.nonnegative("margin", data.get("margin"))

        lows_a = np.array(lows, dtype=float).reshape(-1, 3)
        highs_a = np.array(highs, dtype=float).reshape(-1, 3)
        for label, p in (("start", start), ("goal", goal)):
            if p is None:
                continue
            inside = np.all((p > lows_a) & (p < highs_a), axis=1)
            if inside.any():
                k = int(np.argmax(inside))
                v.fail(label, f"{p.tolist()} lies inside blocks[{k}] with extents "
                       f"{_extents_list(lows_a[k], highs_a[k])}")
        known = {"bounds", "blocks", "start", "goal", "resolution", "margin"}
        extra = {k: val for k, val in data.items() if k not in known}
        for k in extra:  # other tools' keys are kept; one that looks like a misspelt key of ours is said
            close = difflib.get_close_matches(str(k), sorted(known), n=1, cutoff=0.75)
            if close:
                logger.warning("world: %s: the key %r is not read (did you mean %r?); its value is ignored",
                               source, k, close[0])
        if name is None:
            name = Path(source).stem if source != "<dict>" else "world"
        return cls(
            bounds_lower=_readonly(blo), bounds_upper=_readonly(bhi),
            blocks_lower=_readonly(lows_a), blocks_upper=_readonly(highs_a),
            colors=tuple(colors), start=None if start is None else _readonly(start),
            goal=None if goal is None else _readonly(goal),
            resolution=None if resolution is None else _readonly(resolution),
            margin=margin, name=name, extra=extra,
        )

    @classmethod
    def from_file(cls, path: str | Path, name: str | None = None) -> World:
        """Read a world JSON file.

        Raises:
            WorldError: the file is missing, is not JSON, or has a bad field.
        """
        path = Path(path)
        data = read_json(path, "world file", WorldError)
        return cls.from_dict(data, source=str(path), name=name)

    @classmethod
    def empty(cls, extents: list[float] | np.ndarray, name: str = "empty") -> World:
        """A world with bounds ``[xmin, xmax, ymin, ymax, zmin, zmax]`` (m) and no obstacles."""
        e = as_floats(extents, "World.empty: extents", WorldError)
        if e.shape != (6,):
            raise WorldError(f"World.empty: extents must be six numbers [xmin, xmax, ymin, ymax, zmin, zmax] (m), "
                             f"got {extents!r:.60}")
        return cls.from_dict({"bounds": {"extents": e.tolist()}}, name=name)

    # ------------------------------------------------------------------ output
    def to_dict(self) -> dict[str, Any]:
        """The world in the JSON layout (extra keys of the source file are kept)."""
        blocks = []
        for lo, hi, c in zip(self.blocks_lower, self.blocks_upper, self.colors):
            b: dict[str, Any] = {"extents": _extents_list(lo, hi)}
            if c is not None:
                b["color"] = list(c)
            blocks.append(b)
        out: dict[str, Any] = dict(self.extra)
        out["bounds"] = {"extents": _extents_list(self.bounds_lower, self.bounds_upper)}
        out["blocks"] = blocks
        if self.start is not None:
            out["start"] = self.start.tolist()
        if self.goal is not None:
            out["goal"] = self.goal.tolist()
        if self.resolution is not None:
            r = self.resolution
            out["resolution"] = float(r[0]) if np.all(r == r[0]) else r.tolist()
        if self.margin is not None:
            out["margin"] = self.margin
        return out

    def save(self, path: str | Path) -> None:
        """Write the world as JSON to ``path``."""
        write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")

    # ------------------------------------------------------------------ geometry
    @property
    def n_blocks(self) -> int:
        """Number of obstacles."""
        return int(self.blocks_lower.shape[0])

    @property
    def extents(self) -> np.ndarray:
        """Bounds as ``[xmin, xmax, ymin, ymax, zmin, zmax]``, m."""
        return np.array(_extents_list(self.bounds_lower, self.bounds_upper))

    def with_query(self, start: np.ndarray | None = None, goal: np.ndarray | None = None) -> World:
        """A copy of this world with another start and/or goal, validated like a file's."""
        d = self.to_dict()
        if start is not None:
            d["start"] = as_floats(start, "with_query: start", WorldError).tolist()
        if goal is not None:
            d["goal"] = as_floats(goal, "with_query: goal", WorldError).tolist()
        return World.from_dict(d, source=f"<{self.name}>", name=self.name)

    def clearance(self, points: np.ndarray, bounds: bool = True) -> np.ndarray:
        """Signed distance from each point to the nearest obstacle surface or bound face, m.

        Positive in free space, zero on a surface, negative inside a block or outside
        the bounds (minus the penetration depth). Shape of ``points``: (..., 3). With
        ``bounds=False`` only the blocks count (inf in a world without blocks).

        Compiled; memory stays small and time near-linear whatever the number of blocks: points
        go in chunks, and each chunk visits the blocks nearest its bounding box first, stopping
        where no block can be nearer (exact, not sampled). A NaN point gives NaN.
        """
        p = as_floats(points, "clearance: points")
        if p.ndim == 0 or p.shape[-1] != 3:
            raise ParameterError(f"clearance: points must have shape (..., 3) (x, y, z in m), got shape {p.shape}")
        q = np.ascontiguousarray(p.reshape(-1, 3))
        out = np.minimum(q - self.bounds_lower, self.bounds_upper - q).min(axis=-1) if bounds else \
            np.where(np.isfinite(q).all(axis=1), np.inf, np.nan)
        finite = np.isfinite(q).all(axis=1)
        if self.n_blocks and finite.any():
            rows = q if finite.all() else np.ascontiguousarray(q[finite])
            near = out if finite.all() else out[finite]
            _clearance_to_blocks(rows, np.asarray(self.blocks_lower), np.asarray(self.blocks_upper), _CLEARANCE_CHUNK,
                                 near)
            out[finite] = near
        return out.reshape(p.shape[:-1])

    def in_collision(self, points: np.ndarray) -> np.ndarray:
        """True where one of ``points`` (..., 3), m, is strictly inside a block or outside the bounds.

        Raises:
            ParameterError: a point that is not three finite numbers (NaN is nowhere, so neither
                free nor in collision).
        """
        d = self.clearance(points)
        if np.isnan(d).any():
            raise ParameterError("in_collision: every point must be three finite numbers (x, y, z in m)")
        return d < 0.0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _visit_block(q, s, e, lo, hi, k, out):  # pragma: no cover - compiled
    """``out[i] = min(out[i], signed distance from q[i] to box k)`` for i in s .. e - 1; returns the
    largest ``out[i]`` after. Outside a box the distance is Euclidean; inside it is minus the depth."""
    worst = -np.inf
    for i in range(s, e):
        o0 = max(max(lo[k, 0] - q[i, 0], q[i, 0] - hi[k, 0]), 0.0)
        o1 = max(max(lo[k, 1] - q[i, 1], q[i, 1] - hi[k, 1]), 0.0)
        o2 = max(max(lo[k, 2] - q[i, 2], q[i, 2] - hi[k, 2]), 0.0)
        depth = min(min(min(q[i, 0] - lo[k, 0], hi[k, 0] - q[i, 0]), min(q[i, 1] - lo[k, 1], hi[k, 1] - q[i, 1])),
                    min(q[i, 2] - lo[k, 2], hi[k, 2] - q[i, 2]))
        d = -depth if depth > 0.0 else math.sqrt(o0 * o0 + o1 * o1 + o2 * o2)
        if d < out[i]:
            out[i] = d
        worst = max(worst, out[i])
    return worst


@numba.njit(cache=True, nogil=True, error_model="numpy")
def _clearance_to_blocks(q, lo, hi, chunk, out):  # pragma: no cover - compiled
    """``out[i] = min(out[i], signed distance from q[i] (m) to the nearest box [lo[k], hi[k]])``.

    Per chunk of points: each box's distance to the chunk's bounding box is a lower bound of its
    distance to every point of the chunk. The nearest box by that bound is measured first; then
    the boxes that meet the chunk's box (bound 0: a point may lie deeper inside one) and those
    whose bound is under the largest distance found, nearest first, until the bound passes it:
    exact.
    """
    nb = lo.shape[0]
    gap = np.empty(nb)
    cmin = np.empty(3)
    cmax = np.empty(3)
    for s in range(0, q.shape[0], chunk):
        e = min(s + chunk, q.shape[0])
        for a in range(3):
            cmin[a] = q[s, a]
            cmax[a] = q[s, a]
        for i in range(s + 1, e):
            for a in range(3):
                cmin[a] = min(cmin[a], q[i, a])
                cmax[a] = max(cmax[a], q[i, a])
        first = 0
        for k in range(nb):
            d2 = 0.0
            for a in range(3):
                g = max(max(lo[k, a] - cmax[a], cmin[a] - hi[k, a]), 0.0)
                d2 += g * g
            gap[k] = math.sqrt(d2)
            if gap[k] < gap[first]:
                first = k
        worst = _visit_block(q, s, e, lo, hi, first, out)
        # a block the chunk's box meets (gap 0) may hold a point deeper than any found so far
        cand = np.flatnonzero(gap <= max(worst, 0.0))
        for k in cand[np.argsort(gap[cand])]:
            if gap[k] > 0.0 and gap[k] >= worst:
                break
            if k != first:
                worst = _visit_block(q, s, e, lo, hi, k, out)


def _extents_list(lo: np.ndarray, hi: np.ndarray) -> list[float]:
    return [float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1]), float(lo[2]), float(hi[2])]


class _Validator:
    """Field checks that raise WorldError naming the source and the field."""

    def __init__(self, source: str):
        self.source = source

    def fail(self, fieldname: str, rule: str) -> None:
        raise WorldError(f"{self.source}: field '{fieldname}' {rule}")

    def numbers(self, fieldname: str, value: Any, n: int) -> np.ndarray:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            got = f"{len(value)} values" if isinstance(value, (list, tuple)) else repr(value)
            self.fail(fieldname, f"must be a list of {n} numbers, got {got}")
        out = []
        for x in value:
            if isinstance(x, bool) or not isinstance(x, (int, float)):
                self.fail(fieldname, f"must hold numbers only, got {x!r}")
            try:
                xf = float(x)  # a JSON integer beyond the float range overflows here
            except OverflowError:
                xf = math.inf
            if not math.isfinite(xf):
                self.fail(fieldname, f"must be finite, got {x if isinstance(x, float) else 'a huge integer'}")
            out.append(xf)
        return np.array(out)

    def extents(self, fieldname: str, value: Any, strict: bool) -> tuple[np.ndarray, np.ndarray]:
        e = self.numbers(fieldname, value, 6)
        lo, hi = e[0::2].copy(), e[1::2].copy()
        for axis, (a, b) in enumerate(zip(lo, hi)):
            if a > b or (strict and a == b):
                rel = ">=" if strict and a == b else ">"
                self.fail(fieldname, f"has {'xyz'[axis]}min {rel} {'xyz'[axis]}max ({a} {rel} {b})")
            with np.errstate(over="ignore"):
                if not math.isfinite(b - a):
                    self.fail(fieldname, f"spans more than the largest float along {'xyz'[axis]} ({a} to {b})")
        return lo, hi

    def color(self, fieldname: str, value: Any) -> tuple[float, float, float] | None:
        if value is None:
            return None
        c = self.numbers(fieldname, value, 3) if not (isinstance(value, list) and len(value) == 4) \
            else self.numbers(fieldname, value, 4)[:3]
        if np.any(c < 0) or np.any(c > 1):
            self.fail(fieldname, f"must hold values in [0, 1], got {list(value)}")
        return (float(c[0]), float(c[1]), float(c[2]))

    def point(self, fieldname: str, value: Any, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
        if value is None:
            return None
        p = self.numbers(fieldname, value, 3)
        if np.any(p < lo) or np.any(p > hi):
            self.fail(fieldname, f"{p.tolist()} lies outside the bounds "
                      f"{_extents_list(lo, hi)}")
        return p

    def resolution(self, fieldname: str, value: Any) -> np.ndarray | None:
        if value is None:
            return None
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            r = self.numbers(fieldname, [value], 1).repeat(3)
        else:
            r = self.numbers(fieldname, value, 3)
        if np.any(r <= 0):
            self.fail(fieldname, f"must be positive, got {value!r}")
        return r

    def nonnegative(self, fieldname: str, value: Any) -> float | None:
        if value is None:
            return None
        x = float(self.numbers(fieldname, [value], 1)[0])
        if x < 0:
            self.fail(fieldname, f"must be >= 0, got {value!r}")
        return x


def world_digest(world: World) -> str:
    """A digest of ``world``'s content (bounds, blocks, start, goal, resolution, margin; not its
    name): equal for equal worlds, different when a file is edited in place. Cached per object."""
    cached = _DIGESTS.get(world)
    if cached is not None:
        return cached
    d = world.to_dict()
    content = {k: d[k] for k in ("bounds", "blocks", "start", "goal", "resolution", "margin") if k in d}
    for b in content.get("blocks", []):
        b.pop("color", None)
    digest = hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]
    _DIGESTS[world] = digest
    return digest


_DIGESTS: weakref.WeakKeyDictionary[World, str] = weakref.WeakKeyDictionary()


def shipped_worlds() -> list[str]:
    """Names of the worlds shipped as package data, sorted."""
    root = resources.files(_WORLD_PACKAGE)
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def load_world(world: str | Path | World) -> World:
    """Resolve a world given as a :class:`World`, a file path, or a shipped name.

    Raises:
        WorldError: the path does not exist and the name is not shipped, or the file is bad.
    """
    if isinstance(world, World):
        return world
    expect_type(world, (str, Path), "load_world: world", WorldError)
    if not str(world).strip():
        raise WorldError(f"world: empty name; name a JSON file or a shipped world ({', '.join(shipped_worlds())})")
    path = Path(world)
    try:
        exists = path.exists()
    except OSError as exc:  # a name too long for the file system, say
        raise WorldError(f"{str(world):.80}: cannot be a world file ({exc.strerror or exc}), and is not a shipped "
                         f"world ({', '.join(shipped_worlds())})") from None
    if exists and not path.is_dir():  # a file, or a pipe such as <(...)
        return World.from_file(path)
    name = str(world)
    if name in shipped_worlds():
        ref = resources.files(_WORLD_PACKAGE).joinpath(f"{name}.json")
        with resources.as_file(ref) as p:
            return World.from_file(p, name=name)
    if path.is_dir():
        raise WorldError(f"{name}: is a folder, not a world file; name a JSON file or a shipped world "
                         f"({', '.join(shipped_worlds())})")
    raise WorldError(f"{name}: no such world file, and not a shipped world "
                     f"(shipped: {', '.join(shipped_worlds())})")
