"""Shared fixtures: the folder of peer worlds (world files from outside the project), and a way to
make a folder read-only (for root too)."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]


def _find_peer_worlds() -> Path:
    """``$QUADOPT_PEER_WORLDS``, else ``shared/peer-worlds`` beside the checkout or any folder above it."""
    if os.environ.get("QUADOPT_PEER_WORLDS"):
        return Path(os.environ["QUADOPT_PEER_WORLDS"])
    for parent in REPO.parents:
        candidate = parent / "shared" / "peer-worlds"
        if candidate.is_dir():
            return candidate
    return REPO.parent / "shared" / "peer-worlds"  # absent: the tests that need it skip


PEER_WORLDS = _find_peer_worlds()


@pytest.fixture
def peer_worlds() -> Path:
    """The folder of world files from outside the project (skip when absent)."""
    if not PEER_WORLDS.is_dir():
        pytest.skip(f"peer worlds not found at {PEER_WORLDS}")
    return PEER_WORLDS


@contextlib.contextmanager
def read_only(folder: Path) -> Iterator[Path]:
    """``folder`` made read-only while the block runs: mode 0555, and immutable when running as root
    (root ignores the mode); skips the test when neither holds."""
    mode = folder.stat().st_mode & 0o777
    folder.chmod(0o555)
    immutable = os.geteuid() == 0 and subprocess.run(["chattr", "+i", str(folder)], capture_output=True).returncode == 0
    try:
        probe = folder / ".probe"
        try:
            probe.write_text("x")
        except OSError:
            pass
        else:
            probe.unlink()
            pytest.skip("cannot make a read-only folder here")
        yield folder
    finally:
        if immutable:
            subprocess.run(["chattr", "-i", str(folder)], capture_output=True)
        folder.chmod(mode)
