"""Shared test helpers: locating the real recordings in ../shared."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

REPO_ROOT = Path(__file__).resolve().parents[1]


def shared_dir() -> Path | None:
    """``../shared`` beside the repository root (CI always has it; a user's clone may not)."""
    candidate = REPO_ROOT.parent / "shared"
    return candidate if candidate.is_dir() else None


@pytest.fixture(scope="session")
def real_tactile_root() -> Path:
    """Root of the six real appbox raw-tactile CSV cases; skips when ../shared is absent."""
    shared = shared_dir()
    root = shared / "data" / "gsa-tactile-raw" if shared else None
    if root is None or not root.is_dir():
        pytest.skip(f"real recordings not found: expected {REPO_ROOT.parent / 'shared' / 'data' / 'gsa-tactile-raw'}")
    return root
