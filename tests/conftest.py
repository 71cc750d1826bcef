"""Shared fixtures: paths to the peer worlds and a temporary output folder."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")

REPO = Path(__file__).resolve().parents[1]
PEER_WORLDS = REPO.parent / "shared" / "peer-worlds"


@pytest.fixture
def peer_worlds() -> Path:
    """The folder of world files from outside the project (skip when absent)."""
    if not PEER_WORLDS.is_dir():
        pytest.skip(f"peer worlds not found at {PEER_WORLDS}")
    return PEER_WORLDS
