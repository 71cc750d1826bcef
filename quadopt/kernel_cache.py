"""Keep numba's on-disk cache of quadopt's compiled kernels in step with their sources.

Numba keys each cached kernel by the time stamp and size of its own source file. A kernel that
calls compiled code from another file (the simulator calls the dynamics, the onboard loop and the
collision test) keeps its old machine code when only that other file changes, so an edited
``quadopt/dynamics.py`` would silently fly the old dynamics. :func:`ensure_fresh` stamps every
source file of quadopt's packages; when the stamp differs from the one recorded beside the
cache, it removes quadopt's cache files (numba compiles the kernels again, once) and records the
new stamp. ``quadopt/__init__.py`` calls it, so it runs before any kernel is loaded; it touches
nothing but those cache files and never raises.
"""

from __future__ import annotations

import hashlib
import importlib.util
import logging
import os
from pathlib import Path

__all__ = ["ensure_fresh", "package_dirs"]

logger = logging.getLogger(__name__)

_STAMP = "quadopt-kernels.stamp"
_SUBPACKAGES = ("quadopt.planners", "quadopt.trajectories", "quadopt.studies")  # may live outside quadopt/
_CACHE_SUFFIXES = (".nbi", ".nbc")


def package_dirs() -> list[Path]:
    """The folders holding quadopt's Python sources (``quadopt/`` and the subpackages that an
    editable install maps elsewhere), without duplicates."""
    dirs = [Path(__file__).resolve().parent]
    for name in _SUBPACKAGES:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, ValueError):
            continue
        for loc in (spec.submodule_search_locations or []) if spec is not None else []:
            p = Path(loc).resolve()
            if not any(p == d or d in p.parents for d in dirs):
                dirs.append(p)
    return dirs


def _sources(d: Path) -> list[Path]:
    return sorted(p for p in d.rglob("*.py") if "__pycache__" not in p.parts)


def _stamp(dirs: list[Path]) -> str:
    h = hashlib.sha256()
    for d in dirs:
        for p in _sources(d):
            st = p.stat()
            h.update(f"{p}:{st.st_mtime_ns}:{st.st_size}\n".encode())
    return h.hexdigest()


def ensure_fresh() -> bool:
    """Clear quadopt's numba cache files when any quadopt source changed since they were written.

    Returns:
        True when cache files were removed.
    """
    try:
        dirs = package_dirs()
        stamp = _stamp(dirs)
        record = dirs[0] / "__pycache__" / _STAMP
        try:
            if record.read_text(encoding="utf-8") == stamp:
                return False
        except (OSError, UnicodeDecodeError):
            pass
        removed = 0
        for d in dirs:
            for cache in d.rglob("__pycache__"):
                for f in cache.iterdir():
                    if f.suffix in _CACHE_SUFFIXES:
                        try:
                            f.unlink()
                            removed += 1
                        except FileNotFoundError:
                            pass
        record.parent.mkdir(exist_ok=True)
        tmp = record.with_name(f"{_STAMP}.{os.getpid()}")
        tmp.write_text(stamp, encoding="utf-8")
        os.replace(tmp, record)
        if removed:
            logger.info("kernel cache: sources changed; removed %d stale numba cache files", removed)
        return removed > 0
    except OSError as exc:  # a read-only install: numba then caches per user, and nothing here can go stale
        logger.debug("kernel cache: not checked (%s)", exc)
        return False
