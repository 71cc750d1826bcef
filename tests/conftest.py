"""Shared fixtures: the folder of peer worlds (world files from outside the project)."""

from __future__ import annotations

import os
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
