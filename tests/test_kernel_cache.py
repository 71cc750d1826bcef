"""The kernel cache guard: numba alone serves a kernel compiled against an old version of a file
it calls; with quadopt.kernel_cache.ensure_fresh the edit takes effect."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

_RUN = textwrap.dedent("""
    import sys
    from pathlib import Path
    pkg, guard = Path(sys.argv[1]), sys.argv[2] == "guard"
    sys.path.insert(0, str(pkg))
    if guard:
        from quadopt import kernel_cache
        kernel_cache.package_dirs = lambda: [pkg]
        kernel_cache.ensure_fresh()
    import caller
    print(caller.f())
""")


def _write(path: Path, text: str, bump_s: float = 0.0) -> None:
    path.write_text(textwrap.dedent(text), encoding="utf-8")
    st = path.stat()
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + int(bump_s * 1e9)))


def _run(pkg: Path, guard: bool, cache_dir: Path | None = None) -> str:
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir or ""), XDG_CACHE_HOME=str(pkg.parent / "xdg"))
    cp = subprocess.run([sys.executable, "-c", _RUN, str(pkg), "guard" if guard else "plain"], capture_output=True,
                        text=True, timeout=300, env=env)
    assert cp.returncode == 0, cp.stderr
    return cp.stdout.strip()


def _package(tmp_path: Path) -> Path:
    pkg = tmp_path / "pkg"
    pkg.mkdir(parents=True)
    _write(pkg / "caller.py", """
        import numba
        from callee import g

        @numba.njit(cache=True)
        def f():
            return g() + 10
    """)
    _write(pkg / "callee.py", """
        import numba

        @numba.njit(cache=True)
        def g():
            return 1
    """)
    return pkg


def _edit_callee(pkg: Path) -> None:
    _write(pkg / "callee.py", """
        import numba

        @numba.njit(cache=True)
        def g():
            return 2
    """, bump_s=5.0)


def test_numba_alone_keeps_a_stale_kernel(tmp_path: Path) -> None:
    """The hazard the guard exists for (if numba ever tracks dependencies, this test says so)."""
    pkg = _package(tmp_path)
    assert _run(pkg, guard=False) == "11"
    _edit_callee(pkg)
    assert _run(pkg, guard=False) == "11"


def test_the_guard_recompiles_after_an_edit_of_a_called_file(tmp_path: Path) -> None:
    pkg = _package(tmp_path)
    assert _run(pkg, guard=True) == "11"
    assert list((pkg / "__pycache__").glob("*.nbi"))  # cached
    _edit_callee(pkg)
    assert _run(pkg, guard=True) == "12"
    assert _run(pkg, guard=True) == "12"


def test_the_guard_clears_the_cache_numba_keeps_elsewhere(tmp_path: Path) -> None:
    """With NUMBA_CACHE_DIR, and with a package folder numba cannot cache in (a __pycache__ that is
    a file), the kernels live in another folder: the guard finds it as numba does."""
    pkg = _package(tmp_path)
    cache = tmp_path / "numba-cache"
    assert _run(pkg, guard=True, cache_dir=cache) == "11"
    assert list(cache.rglob("*.nbi")) and not list((pkg / "__pycache__").glob("*.nbi"))  # cached elsewhere
    _edit_callee(pkg)
    assert _run(pkg, guard=True, cache_dir=cache) == "12"

    other = _package(tmp_path / "b")
    (other / "__pycache__").write_text("not a folder", encoding="utf-8")
    assert _run(other, guard=True) == "11"
    _edit_callee(other)
    assert _run(other, guard=True) == "12"


def test_the_guard_keeps_a_fresh_cache(tmp_path: Path, monkeypatch) -> None:
    from quadopt import kernel_cache

    pkg = _package(tmp_path)
    cache = pkg / "__pycache__"
    cache.mkdir()
    (cache / "caller.f-5.py311.nbi").write_bytes(b"x")
    (cache / "caller.cpython-311.pyc").write_bytes(b"x")
    monkeypatch.setattr(kernel_cache, "package_dirs", lambda: [pkg])
    assert kernel_cache.ensure_fresh()  # no stamp yet: cleared
    assert not (cache / "caller.f-5.py311.nbi").exists() and (cache / "caller.cpython-311.pyc").exists()
    (cache / "caller.f-5.py311.nbi").write_bytes(b"x")
    assert not kernel_cache.ensure_fresh()  # unchanged sources: kept
    assert (cache / "caller.f-5.py311.nbi").exists()


def test_the_guard_survives_odd_files(tmp_path: Path, monkeypatch) -> None:
    """A file name that is not UTF-8 and a dangling link neither stop the check nor the import."""
    from quadopt import kernel_cache

    pkg = _package(tmp_path)
    (pkg / os.fsdecode(b"odd\xff.py")).write_text("x = 1\n", encoding="utf-8")
    (pkg / "gone.py").symlink_to(pkg / "missing.py")
    cache = pkg / "__pycache__"
    cache.mkdir()
    monkeypatch.setattr(kernel_cache, "package_dirs", lambda: [pkg])
    kernel_cache.ensure_fresh()
    (cache / "callee.g-4.py311.nbi").write_bytes(b"x")
    assert not kernel_cache.ensure_fresh()
    _edit_callee(pkg)
    assert kernel_cache.ensure_fresh() and not (cache / "callee.g-4.py311.nbi").exists()
