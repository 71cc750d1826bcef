"""Keep numba's on-disk cache of quadopt's compiled kernels in step with their sources.

Numba keys each cached kernel by the time stamp and size of its own source file. A kernel that
calls compiled code from another file (the simulator calls the dynamics, the onboard loop and the
collision test) keeps its old machine code when only that other file changes, so an edited
``quadopt/dynamics.py`` would silently fly the old dynamics. :func:`ensure_fresh` stamps every
source file of quadopt's packages (path, modification time, size); when the stamp differs from
the one recorded, it removes the cache files of those sources wherever numba keeps them (beside
the sources, under ``NUMBA_CACHE_DIR``, or in the per-user cache: numba's own choice of folder
for each file) and records the new stamp. ``quadopt/__init__.py`` calls it, so it runs before any
kernel is loaded; it touches nothing but those cache files and its stamp, and never raises.

One case it cannot see: a source edited while another process is compiling quadopt's kernels
from the old text; that process may then write old kernels after the clearing. Saving any
quadopt source again clears them.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import logging
import os
from pathlib import Path

__all__ = ["ensure_fresh", "package_dirs", "stamp_files"]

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


def _sources(dirs: list[Path]) -> list[Path]:
    return sorted(p for d in dirs for p in d.rglob("*.py") if "__pycache__" not in p.parts)


def _stamp(sources: list[Path]) -> str:
    h = hashlib.sha256()
    for p in sources:
        try:
            st = p.stat()
        except OSError:  # a dangling link: not a source
            continue
        h.update(os.fsencode(p) + f":{st.st_mtime_ns}:{st.st_size}\n".encode())
    return h.hexdigest()


def stamp_files(root: Path) -> list[Path]:
    """Where the stamp may be recorded, in order: beside the sources, then in the per-user cache.

    Args:
        root: quadopt's package folder (the first of :func:`package_dirs`).
    """
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    tag = hashlib.sha256(os.fsencode(root)).hexdigest()[:16]
    return [root / "__pycache__" / _STAMP, base / "quadopt" / f"kernels-{tag}.stamp"]


def _numba_cache_dir(source: Path) -> Path | None:
    """The folder numba caches the kernels of ``source`` in (the first of its locators that takes
    the file, as numba picks them), or None."""
    caching = importlib.import_module("numba.core.caching")
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    if not classes:
        return None

    def probe() -> None:  # a function "defined in" source, for numba's locators
        pass

    probe.__code__ = probe.__code__.replace(co_filename=str(source))
    try:
        for cls in classes:
            locator = cls.from_function(probe, str(source))
            if locator is not None:
                return Path(locator.get_cache_path())
    except Exception:  # noqa: BLE001 - numba's internals differ by version: fall back to __pycache__
        return None
    return None


def _clear(sources: list[Path], dirs: list[Path]) -> int:
    folders: dict[Path, set[str]] = {}
    for src in sources:  # where numba caches each source (beside it, NUMBA_CACHE_DIR, per user)
        folder = _numba_cache_dir(src)
        if folder is not None:
            folders.setdefault(folder, set()).add(src.stem)
    for d in dirs:  # every __pycache__ beside the sources, whole (also of sources renamed or deleted)
        for cache in d.rglob("__pycache__"):
            folders.setdefault(cache, set()).add("")
    removed = 0
    for folder, stems in folders.items():
        try:
            entries = list(folder.iterdir())
        except OSError:
            continue
        for f in entries:
            if f.suffix in _CACHE_SUFFIXES and ("" in stems or f.name.split(".", 1)[0] in stems):
                try:
                    f.unlink()
                    removed += 1
                except OSError:
                    pass
    return removed


def _record(stamp: str, places: list[Path]) -> None:
    for path in places:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_name(f"{path.name}.{os.getpid()}")
            tmp.write_text(stamp, encoding="utf-8")
            os.replace(tmp, path)
            return
        except OSError:
            continue
    logger.debug("kernel cache: nowhere to record the stamp; the cache is checked again next time")


def ensure_fresh() -> bool:
    """Clear the numba cache of quadopt's kernels when any quadopt source changed since the
    stamp was recorded (or no stamp is recorded).

    Returns:
        True when cache files were removed.
    """
    try:
        dirs = package_dirs()
        sources = _sources(dirs)
        stamp = _stamp(sources)
        places = stamp_files(dirs[0])
        for path in places:
            try:
                if path.read_text(encoding="utf-8") == stamp:
                    return False
            except (OSError, UnicodeDecodeError):
                continue
        removed = _clear(sources, dirs)
        _record(stamp, places)
        if removed:
            logger.info("kernel cache: quadopt's sources changed; removed %d stale numba cache files", removed)
        return removed > 0
    except Exception as exc:  # noqa: BLE001 - a cache check must never stop an import
        logger.debug("kernel cache: not checked (%s)", exc)
        return False
