"""A tiny dataset (16x16 frames, 6 objects) and a small run config shared by the training tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from graspstate.training.config import TrainConfig
from tests.factories import write_tiny_dataset

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory) -> Path:
    return write_tiny_dataset(tmp_path_factory.mktemp("gsa") / "data", image_size=16)


@pytest.fixture(scope="session")
def cache_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("cache")


@pytest.fixture
def tiny_config(tiny_root, cache_dir) -> TrainConfig:
    return TrainConfig(model="compact_c3d", model_config={"width": 4}, data=str(tiny_root), image_size=16,
                       batch_size=4, epochs=2, cache_dir=str(cache_dir))


def run_cli(*args: str, timeout: float = 120, check: bool = True) -> subprocess.CompletedProcess:
    """``python -m graspstate ...`` in a fresh process (what a user runs)."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.run([sys.executable, "-m", "graspstate", *args], capture_output=True, text=True,
                          timeout=timeout, env=env, cwd=REPO)
    if check and proc.returncode != 0:
        raise AssertionError(f"graspstate {' '.join(args)} exited {proc.returncode}:\n{proc.stderr[-3000:]}")
    return proc
