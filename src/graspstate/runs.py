"""The run folder: what ``graspstate train`` writes and every consumer of a trained run reads.

::

    <run>/config.yaml            the run's TrainConfig (``training.config``), as YAML
    <run>/split.json             data.splits.Split: train / val / test objects
    <run>/stats.json             data.normalize.ChannelStats of the training split
    <run>/best/                  models.checkpoint folder of the best epoch (safetensors + config.json)
    <run>/checkpoints/last.pt    resume state (+ last.json sidecar), training.checkpoints
    <run>/metrics.jsonl, .csv    per-epoch history, training.logs
    <run>/result.json            the finished run's summary
    <run>/eval_<split>.json, .md, confusion_<split>.png   ``graspstate evaluate``

Training writes these; the closed loop, the demo and evaluation read them through :func:`load_run`
and :func:`load_best_model`, so no reader needs the trainer. The run config is read here as a plain
mapping (the fields a reader needs: ``model``, ``model_config``, ``length``, ``interval``,
``image_size``); ``training.config.TrainConfig`` is its full, validated form.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

import yaml
from torch import nn

from graspstate.data.normalize import ChannelStats
from graspstate.data.splits import Split
from graspstate.data.windows import WindowSpec
from graspstate.models.checkpoint import load_model

CONFIG_FILE, SPLIT_FILE, STATS_FILE = "config.yaml", "split.json", "stats.json"
BEST_DIR, CHECKPOINT_DIR = "best", "checkpoints"
LAST_FILE, LAST_INFO = "last.pt", "last.json"
METRICS_JSONL, METRICS_CSV, RESULT_FILE = "metrics.jsonl", "metrics.csv", "result.json"


class CheckpointMismatchError(ValueError):
    """A checkpoint was written for a different model or run configuration than the current one."""


def config_differences(saved: Mapping[str, Any], current: Mapping[str, Any]) -> list[str]:
    """``key: saved -> current`` for every key whose value differs (missing keys included)."""
    keys = sorted(set(saved) | set(current))
    return [f"{k}: {saved.get(k, '<absent>')!r} -> {current.get(k, '<absent>')!r}"
            for k in keys if saved.get(k, "<absent>") != current.get(k, "<absent>")]


def check_model_config(saved: Mapping[str, Any], current: Mapping[str, Any], where: Path | str) -> None:
    """Refuse to load weights written for another architecture, naming what differs."""
    diffs = config_differences(_jsonable(saved), _jsonable(current))
    if diffs:
        raise CheckpointMismatchError(
            f"{where}: checkpoint was written for a different model configuration ({'; '.join(diffs)})"
        )


def _jsonable(d: Mapping[str, Any]) -> dict:
    """Tuples and lists compare equal after a JSON round trip, as they do once saved."""
    return json.loads(json.dumps(dict(d), default=str))


def read_run_config(run: Path | str) -> dict[str, Any]:
    """The run's ``config.yaml`` as a mapping; a folder without one is not a run."""
    path = Path(run) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{run}: not a training run folder (no config.yaml); expected the --out of 'graspstate train'")
    try:
        values = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ValueError(f"{path}: not valid YAML: {err}") from err
    if not isinstance(values, dict):
        raise ValueError(f"{path}: expected a mapping of config keys, got {type(values).__name__}")
    return values


def run_window(config: Mapping[str, Any]) -> WindowSpec:
    """The window a run was trained on (``length`` visual frames, ``interval`` read as ``interval_mode``).

    Runs from before ``interval_mode`` existed spaced frames inside the window ("frame-step").
    """
    return WindowSpec(config["length"], config["interval"], config.get("interval_mode", "frame-step"),
                      bool(config.get("reference_frame", False)))


def expected_model_config(config: Mapping[str, Any]) -> dict[str, Any]:
    """What the run's best model must have been built with: its name, window length and image size."""
    return {"name": config["model"], "length": config["length"], "image_size": config["image_size"],
            "reference_frame": bool(config.get("reference_frame", False)), **config.get("model_config", {})}


def load_best_model(run: Path | str, config: Mapping[str, Any]) -> nn.Module:
    """The run's best model; refuses a checkpoint built for another window length or image size."""
    best = Path(run) / BEST_DIR
    if not best.is_dir():
        raise FileNotFoundError(f"{best}: no best checkpoint (did training finish at least one epoch?)")
    model = load_model(best)
    expected = expected_model_config(config)
    actual = {k: model.config.get(k, "<absent>") for k in expected}
    check_model_config(actual, expected, best)
    return model


@dataclass
class Run:
    """What a consumer of a trained run needs: the best model (eval mode), statistics, window, split."""

    path: Path
    model: nn.Module
    stats: ChannelStats
    spec: WindowSpec
    test_objects: tuple[str, ...]


def load_run(run: Path | str) -> Run:
    """Best model, statistics, window spec and held-out objects of a ``graspstate train`` run."""
    run = Path(run)
    config = read_run_config(run)
    for name in (STATS_FILE, SPLIT_FILE):
        if not (run / name).is_file():
            raise FileNotFoundError(f"{run / name}: missing; a trained run has its {name} (written by training)")
    model = load_best_model(run, config).eval()
    split = Split.load(run / SPLIT_FILE)
    return Run(run, model, ChannelStats.load(run / STATS_FILE), run_window(config), tuple(split.test))
