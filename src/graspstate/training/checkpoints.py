"""Atomic training checkpoints: ``last`` (everything needed to resume bit-exactly) and ``best``.

``last`` is one ``torch.save`` file holding the model and optimizer state, the grad scaler, the
RNG states of torch / CUDA / numpy / Python, the position in the epoch (epoch index and batches
already done), the early-stopping state and the metric history, plus a small JSON sidecar that
says where it stands (so tools and tests can watch progress without unpickling). ``best`` is the
model folder written by ``models.checkpoint.save_model`` (safetensors + config), swapped in as a
whole so a reader never sees half of it.
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import torch

from graspstate import atomic
from graspstate.models.checkpoint import save_model
from graspstate.runs import BEST_DIR, LAST_FILE, LAST_INFO, CheckpointMismatchError, check_model_config


def capture_rng() -> dict[str, Any]:
    """RNG states that training consumes (dropout, shuffles): restored on resume."""
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def restore_rng(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


def save_last(folder: Path, state: dict[str, Any]) -> Path:
    """Write the resume state atomically, then its sidecar (epoch, step, done)."""
    folder = Path(folder)
    path = atomic.write_file(folder / LAST_FILE, lambda tmp: torch.save(state, tmp))
    info = {k: state[k] for k in ("epoch", "step", "done", "global_step") if k in state}
    atomic.write_text(folder / LAST_INFO, json.dumps(info) + "\n")
    return path


def load_last(folder: Path, model_config: Mapping[str, Any]) -> dict[str, Any]:
    """Read ``last``; the model configuration must match the one being resumed."""
    path = Path(folder) / LAST_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no 'last' checkpoint to resume from")
    try:
        state = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a truncated or foreign file
        raise CheckpointMismatchError(f"{path}: not a readable training checkpoint ({err})") from err
    for key in ("model", "optimizer", "model_config", "epoch", "step", "rng"):
        if key not in state:
            raise CheckpointMismatchError(f"{path}: not a training checkpoint (missing {key!r})")
    check_model_config(state["model_config"], model_config, path)
    return state


def save_best(folder: Path, model: torch.nn.Module) -> Path:
    """Write the model folder under a temporary name and swap it in place of ``best``."""
    bad = [k for k, t in model.state_dict().items() if t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if bad:  # a diverged model must never become the one that is evaluated, exported or deployed
        raise ValueError(f"{Path(folder) / BEST_DIR}: refusing to save a model with non-finite weights "
                         f"({len(bad)} tensor(s), e.g. {bad[0]})")
    return atomic.write_dir(Path(folder) / BEST_DIR, lambda tmp: save_model(model, tmp))
