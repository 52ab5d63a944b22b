"""Scoring a finished run on another simulated dataset (the same objects seen by a moved camera),
with the run's own window spec, image size, start offset and normalisation statistics."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import torch

from graspstate.data.dataset import GSAWindowDataset
from graspstate.data.normalize import ChannelStats
from graspstate.data.windows import WindowSpec
from graspstate.training.data_setup import STATS_FILE
from graspstate.training.evaluate import load_best_model, load_run_config
from graspstate.training.loop import score_dataset
from graspstate.training.metrics import Metrics


def window_dataset(run: Path | str, data: Path | str, objects: Sequence[str]) -> GSAWindowDataset:
    """``objects``' windows in ``data``, built as ``run`` built its test split (no training data needed)."""
    run = Path(run)
    config = load_run_config(run)
    stats_path = run / STATS_FILE
    if not stats_path.is_file():
        raise FileNotFoundError(f"{run}: no {STATS_FILE}; expected a finished training run")
    return GSAWindowDataset(data, list(objects), WindowSpec(config.length, config.interval), config.image_size,
                            ChannelStats.load(stats_path), start_offsets=config.start_offset, progress=False)


def score_run_on(run: Path | str, data: Path | str, objects: Sequence[str]) -> Metrics:
    """Metrics of ``run``'s best model over every window of ``objects`` in ``data``."""
    run = Path(run)
    config = load_run_config(run)
    model = load_best_model(run, config)
    dataset = window_dataset(run, data, objects)
    if len(dataset) == 0:
        raise ValueError(f"{data}: no windows of {list(objects)} to score")
    return score_dataset(model, dataset, 2 * config.batch_size, torch.device("cpu"))
