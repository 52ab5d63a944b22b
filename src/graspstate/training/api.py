"""``train(config, out)``: the Python face of ``graspstate train`` (and of each sweep column)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from torch import nn

from graspstate.runs import CONFIG_FILE
from graspstate.training.config import TrainConfig
from graspstate.training.data_setup import build_run_data, default_model_factory
from graspstate.training.distributed import init_distributed, local_rank_from_env, main_rank_first, resolve_device
from graspstate.training.loop import RunData, Trainer, TrainResult


def train(config: TrainConfig, out: Path | str, *, resume: bool = False, progress: bool = True,
          data: RunData | None = None, model_factory: Callable[[TrainConfig], nn.Module] | None = None,
          **trainer_options) -> TrainResult:
    """Train ``config`` into the run folder ``out``; ``resume`` continues from its ``last`` checkpoint.

    ``data`` / ``model_factory`` replace the datasets built from ``config.data`` and the registry
    model (used by tests and by callers that hold datasets in memory).
    """
    out = Path(out)
    if data is None:
        ctx = init_distributed(resolve_device(config.device, local_rank_from_env()))
        with main_rank_first(ctx):  # the frame cache is built once, by rank 0
            data = build_run_data(config, run_dir=out if resume else None, progress=progress and ctx.is_main)
    trainer = Trainer(config, out, data, model_factory or default_model_factory, resume=resume,
                      progress=progress, **trainer_options)
    return trainer.fit()


def resolve_config(config_path: Path | str | None, out: Path | str, resume: bool, **overrides) -> TrainConfig:
    """The run config from ``--config`` (or, resuming, the run's own ``config.yaml``) plus flags.

    Flags left unset (``None``) do not override; the ``preset`` fills whatever neither names.
    """
    given = {k: v for k, v in overrides.items() if v is not None}
    saved = Path(out) / CONFIG_FILE
    if config_path is not None:
        return TrainConfig.from_yaml(config_path, **given)
    if resume and saved.is_file():
        return TrainConfig.from_yaml(saved, **given)
    return TrainConfig.from_dict(given, source="command line")
