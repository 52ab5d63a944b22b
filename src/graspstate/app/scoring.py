"""Scoring a finished run on another simulated dataset (the same objects seen by a moved camera),
with the run's own window spec, image size, start offset and normalisation statistics."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch

from graspstate.data.dataset import GSAWindowDataset
from graspstate.runs import Run, load_run, read_run_config
from graspstate.training.loop import score_dataset
from graspstate.training.metrics import Metrics


def window_dataset(run: Run, data: Path | str, objects: Sequence[str]) -> GSAWindowDataset:
    """``objects``' windows in ``data``, built as ``run`` built its test split (no training data needed)."""
    config = read_run_config(run.path)
    return GSAWindowDataset(data, list(objects), run.spec, int(config["image_size"]), run.stats,
                            start_offsets=config.get("start_offset"), progress=False)


def score_run_on(run: Path | str, data: Path | str, objects: Sequence[str]) -> Metrics:
    """Metrics of ``run``'s best model over every window of ``objects`` in ``data``."""
    loaded = load_run(run)
    dataset = window_dataset(loaded, data, objects)
    if len(dataset) == 0:
        raise ValueError(f"{data}: no windows of {list(objects)} to score")
    return score_dataset(loaded.model, dataset, 64, torch.device("cpu"))
