"""Writing results: outputs checked before the work starts, and written atomically.

Every file quadopt writes (figures, CSV, JSON records, reports, the Crazyflie export) goes
through :func:`atomic_write`: the content is written to a temporary file in the same folder,
flushed to disk, then renamed over the final name with :func:`os.replace` (atomic on POSIX).
A reader sees the whole file or none; a full disk (ENOSPC) or a kill leaves no zero-byte or
half-written file under the final name, and the failure is an :class:`OutputError` naming the
file. :func:`check_output_file` and :func:`check_output_dir` refuse, before planning or flying,
an output that could not be written, so nobody waits for a flight and then loses it.
"""

from __future__ import annotations

import contextlib
import json
import os
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import IO, Any

from quadopt.errors import OutputError

__all__ = ["OutputError", "check_output_file", "check_output_dir", "check_files_replaceable",
           "atomic_write", "write_text", "write_json",
           "save_figure", "FIGURE_FORMATS", "SafeStream", "safe_stderr"]

#: Figure formats matplotlib writes without extra packages.
FIGURE_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


class SafeStream:
    """A text stream for diagnostics that drops what it cannot write: a reader of the stream that
    left (a broken pipe), a full disk, a closed or missing stream. A progress bar or a status line
    on stderr must not end the command it reports on; the exit code still says what happened.

    Args:
        get: returns the stream to write to at each call (``lambda: sys.stderr``), so a stream
            replaced later (pytest's capture) is the one written.
    """

    def __init__(self, get: Callable[[], Any]):
        self._get = get

    def write(self, text: str) -> int:
        """Write ``text``; returns its length whether or not it could be written."""
        try:
            self._get().write(text)
        except (AttributeError, OSError, ValueError):  # None, broken pipe, /dev/full, a closed file
            pass
        return len(text)

    def flush(self) -> None:
        """Flush the stream if it can be."""
        try:
            self._get().flush()
        except (AttributeError, OSError, ValueError):
            pass

    @property
    def encoding(self) -> str:
        """The stream's encoding (utf-8 when it has none), so a progress bar draws its own glyphs."""
        return str(getattr(self._get(), "encoding", None) or "utf-8")

    def isatty(self) -> bool:
        """Whether the stream is a terminal (False when it cannot say)."""
        try:
            return bool(self._get().isatty())
        except (AttributeError, OSError, ValueError):
            return False


#: The process's stderr (as it is at each write), written through :class:`SafeStream`.
safe_stderr = SafeStream(lambda: sys.stderr)


def _writable_dir(folder: Path, what: str) -> None:
    """Refuse a missing folder, a file in its place, or a folder in which no file can be created.

    The test creates (and removes) a temporary file, so permissions, a read-only file system and
    immutable folders all show, also for a user (root) whom ``os.access`` would let through.
    """
    if not folder.exists():
        raise OutputError(f"{what}: folder {folder} does not exist")
    if not folder.is_dir():
        raise OutputError(f"{what}: {folder} is a file, not a folder")
    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".quadopt-", suffix=".probe")
    except OSError as exc:
        raise OutputError(f"{what}: folder {folder} is not writable ({exc.strerror or exc})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(path: str | Path, option: str, suffixes: tuple[str, ...] | None = None,
                      inputs: Sequence[str | Path] = ()) -> Path:
    """Refuse, before any work, a file ``path`` that cannot be written.

    Args:
        path: the file to be written.
        option: the option or argument that named it, for the message (``--plot``).
        suffixes: admissible suffixes without the dot (``("png", "pdf")``); None: any.
        inputs: the files the command reads (a world, waypoints); ``path`` must be none of them.
    Returns:
        ``path`` as a Path.
    Raises:
        OutputError: ``path`` is empty, a folder, a device, FIFO or socket, its folder is missing
            or not writable, the file exists and is read-only, it is one of ``inputs``, or its suffix
            is not admissible (a name without a suffix would otherwise be written as ``NAME.png``
            without a word).
    """
    what = f"{option} {path}"
    if str(path) == "" or Path(path).name in ("", ".", ".."):
        raise OutputError(f"{option} {str(path)!r}: not a file name")
    for source in inputs:
        try:
            same = Path(path).exists() and os.path.samefile(path, source)
        except OSError:  # an input that is not a file (a shipped world's name): not this one
            same = False
        if same:
            raise OutputError(f"{what}: is the input file {source}; writing it would replace what the command reads")
    p = _target(Path(path), what)
    if p.is_dir():
        raise OutputError(f"{what}: is a folder; name a file in it, e.g. {p / ('output.' + (suffixes or ('csv',))[0])}")
    if suffixes is not None:
        suffix = p.suffix[1:].lower()
        if suffix not in suffixes:
            raise OutputError(f"{what}: " + (f"unknown format .{suffix}" if suffix else "no file suffix")
                              + f"; use one of {', '.join('.' + s for s in suffixes)}")
    _writable_dir(_resolved(p, what).parent, what)
    if p.exists() and not os.access(p, os.W_OK):
        raise OutputError(f"{what}: the file exists and is read-only")
    return p


def check_output_dir(path: str | Path, option: str, create: bool = True, parents: bool = False) -> Path:
    """Refuse, before any work, a folder ``path`` that cannot be written; create it when it is
    missing and its parent exists (``create``), or, with ``parents``, missing folders above it
    too (as ``mkdir -p``). ``option`` names it in the message.

    Raises:
        OutputError: ``path`` (or, with ``parents``, a folder above it) is a file, its parent
            folder is missing (without ``parents``), or it is not writable.
    """
    p = Path(path)
    what = f"{option} {path}"
    if p.exists() and not p.is_dir():
        raise OutputError(f"{what}: is a file, not a folder")
    if not p.exists():
        above = _resolved(p, what).parent
        if parents:
            while not above.exists():
                above = above.parent
            if not above.is_dir():
                raise OutputError(f"{what}: {above} is a file, not a folder")
        _writable_dir(above, what)
        if create:
            try:
                p.mkdir(parents=parents)
            except OSError as exc:
                raise OutputError(f"{what}: cannot create the folder: {exc.strerror or exc}") from None
        return p
    _writable_dir(p, what)
    return p


def check_files_replaceable(folder: str | Path, option: str, names: tuple[str, ...] = (),
                            patterns: tuple[str, ...] = ()) -> None:
    """Refuse, before any work, a folder ``folder`` whose files ``names`` (or any entry matching
    ``patterns``, glob) exist as something a write cannot replace (a folder, a device); a missing
    folder or file passes. ``option`` names the folder in the message.

    Raises:
        OutputError: such an entry exists.
    """
    f = Path(folder)
    if not f.is_dir():
        return
    entries = [f / n for n in names] + [e for pat in patterns for e in f.glob(pat)]
    for e in entries:
        if (e.exists() or e.is_symlink()) and not _resolved(e, f"{option} {folder}").is_file():
            raise OutputError(f"{option} {folder}: {e.name} is not a regular file (a folder?) and would be "
                              "written; move it or name another folder")


def _resolved(path: Path, what: str) -> Path:
    """``path`` with its symbolic links followed.

    Raises:
        OutputError: the links form a loop.
    """
    try:
        return path.resolve()
    except (RuntimeError, OSError) as exc:  # RuntimeError: Python 3.11's "Symlink loop"; OSError ELOOP later
        raise OutputError(f"{what}: cannot follow its symbolic links ({exc})") from None


def _target(path: Path, what: str) -> Path:
    """The file a write to ``path`` replaces: a symbolic link's target (the link stays a link), and
    never a device, FIFO or socket (os.replace would put a regular file in its place)."""
    p = _resolved(path, what) if path.is_symlink() else path
    if p.exists() and not p.is_file() and not p.is_dir():
        raise OutputError(f"{what}: is not a regular file (a device, FIFO or socket); name a regular file")
    return p


def _file_mode(path: Path) -> int:
    """Mode for a new file at ``path``: the existing file's, else 0o666 less the umask."""
    try:
        return path.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


@contextlib.contextmanager
def atomic_write(path: str | Path, mode: str = "w", check: Callable[[Path], None] | None = None) -> Iterator[IO[Any]]:
    """Open a temporary file beside ``path`` for writing; on success it replaces ``path`` atomically.

    Args:
        path: the final file (an existing one keeps its permissions; through a symbolic link, the
            link's target is replaced and the link kept).
        mode: ``"w"`` (text, UTF-8, newlines as written) or ``"wb"``.
        check: called with the temporary file's path once it is written and flushed; raising
            abandons it (``path`` is left as it was).
    Raises:
        OutputError: ``path`` is a device, FIFO or socket, or the write, the flush or the rename
            failed (full disk, permissions); the temporary file is removed and ``path`` is left as it was.
    """
    p = _target(Path(path), str(path))
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
    except OSError as exc:
        raise OutputError(f"{p}: cannot write: {exc.strerror or exc}; nothing was written") from None
    try:
        os.fchmod(fd, _file_mode(p))
        text: dict[str, Any] = {"encoding": "utf-8", "newline": ""} if "b" not in mode else {}
        with os.fdopen(fd, mode, **text) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        if check is not None:
            check(Path(tmp))
        os.replace(tmp, p)
    except OSError as exc:
        _unlink(tmp)
        if isinstance(exc, OutputError):
            raise
        raise OutputError(f"{p}: cannot write: {exc.strerror or exc}; nothing was written and an existing file "
                          "is unchanged") from None
    except BaseException:
        _unlink(tmp)
        raise
    with contextlib.suppress(OSError):  # make the rename durable (not every file system opens folders)
        dfd = os.open(p.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)


def _unlink(path: str) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.unlink(path)


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_write(path) as f:
        f.write(text)
    return Path(path)


def write_json(path: str | Path, obj: Any, indent: int | None = 1) -> Path:
    """Write ``obj`` (JSON-able, no NaN) as JSON to ``path`` atomically, indented by ``indent``
    (None: one line); returns the path."""
    with atomic_write(path) as f:
        json.dump(obj, f, indent=indent, allow_nan=False)
        f.write("\n")
    return Path(path)


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Save the matplotlib figure ``fig`` to ``path`` atomically (format from the suffix), at ``dpi``."""
    p = Path(path)
    fmt = p.suffix[1:].lower() or "png"
    with atomic_write(p, "wb") as f:
        fig.savefig(f, dpi=dpi, format=fmt)
    return p

