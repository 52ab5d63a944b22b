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


@pytest.fixture(scope="session")
def loose(cube):
    """A loose, width-limited grasp of the foam cube (1 mm squeeze): lifts partly, then slips down."""
    return run_trial(cube, cube.width_mm - 1.0, 20.0, seed=3, image_size=8)


@pytest.fixture(scope="session")
def held(cube):
    """Force-limited grasps of the foam cube with rendering (appropriate at 10 N, excessive at 35 N)."""
    return {f: run_trial(cube, 0.0, f, seed=3, image_size=8) for f in (10.0, 35.0)}
