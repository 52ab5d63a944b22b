"""Shared, session-scoped simulator runs so the physics tests stay within their time budget."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import pytest  # noqa: E402

from graspstate.sim.objects import load_catalogue  # noqa: E402
from graspstate.sim.trial import run_trial  # noqa: E402

FORCES = (4.0, 10.0, 20.0, 35.0)


@pytest.fixture(scope="session")
def catalogue():
    return load_catalogue()


@pytest.fixture(scope="session")
def cube(catalogue):
    return catalogue.get("foam_cube")


@pytest.fixture(scope="session")
def force_sweep(cube):
    """Force-limited grasps of the foam cube (fingers commanded to close fully), no rendering."""
    return {f: run_trial(cube, 0.0, f, seed=3, render=False) for f in FORCES}
