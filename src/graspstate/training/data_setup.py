"""From a :class:`TrainConfig` to the three datasets of a run (and the model options it implies).

A new run draws its split by object with ``data.splits.make_split`` and computes normalisation
statistics on the training split; a run folder that already has ``split.json`` / ``stats.json``
(a resumed or evaluated run) reuses them, so the same objects and the same normalisation apply.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn
from torch.utils.data import Dataset, Subset

from graspstate.data.dataset import build_datasets
from graspstate.data.layout import list_cases
from graspstate.data.normalize import ChannelStats
from graspstate.data.splits import Split, make_split
from graspstate.models.registry import create_model
from graspstate.runs import SPLIT_FILE, STATS_FILE
from graspstate.training.config import ConfigError, TrainConfig
from graspstate.training.loop import DatasetError, RunData, dataset_labels


def model_options(config: TrainConfig) -> dict[str, Any]:
    """``create_model`` options: ``model_config`` plus the window length and image size of the run."""
    implied = {"length": config.length, "image_size": config.image_size, "reference_frame": config.reference_frame}
    for key, value in implied.items():
        if key in config.model_config and config.model_config[key] != value:
            raise ConfigError(f"model_config.{key}={config.model_config[key]!r} contradicts {key}={value!r}; "
                              f"set {key} only (the model follows the data)")
    options = {**config.model_config, **implied}
    options.pop("name", None)
    return options


def default_model_factory(config: TrainConfig) -> nn.Module:
    return create_model(config.model, **model_options(config))


def stratified_fraction(ds: Dataset, fraction: float, seed: int) -> Dataset:
    """A seeded subset keeping ``fraction`` of each class's windows (at least one per class present)."""
    if fraction >= 1.0:
        return ds
    labels = dataset_labels(ds)
    rng = np.random.default_rng(seed)
    keep = []
    for label in np.unique(labels):
        members = np.flatnonzero(labels == label)
        keep.append(rng.choice(members, size=max(1, math.ceil(fraction * len(members))), replace=False))
    return Subset(ds, sorted(int(i) for i in np.concatenate(keep))) if keep else ds


def build_run_data(config: TrainConfig, run_dir: Path | str | None = None, progress: bool = True) -> RunData:
    """Datasets for ``config``; reuses ``split.json`` / ``stats.json`` from ``run_dir`` when present."""
    if config.data is None:
        raise ConfigError("data: no dataset root given (use --data ROOT or 'data:' in the config)")
    root = Path(config.data)
    run_dir = Path(run_dir) if run_dir is not None else None
    split = stats = None
    if run_dir is not None and (run_dir / SPLIT_FILE).is_file():
        split = Split.load(run_dir / SPLIT_FILE)
        if (run_dir / STATS_FILE).is_file():
            stats = ChannelStats.load(run_dir / STATS_FILE)
    else:
        objects = sorted({ref.object for ref in list_cases(root)})
        if not objects:
            raise DatasetError(f"{root}: no cases found (expected <root>/<object>/<width>_<force>_<label>/)")
        try:
            split = make_split(objects, config.test_objects, config.val_count, config.split_seed, config.test_count)
        except ValueError as err:
            raise DatasetError(f"{root}: {err}") from None
    # verify: every split's frames are decoded (or cached) here, before the first epoch, so a corrupt
    # JPG in a validation or test object fails now and not after training
    train, val, test, stats = build_datasets(root, split, config.window_spec(),
                                             config.image_size, config.cache_dir, stats=stats, progress=progress,
                                             start_offsets=config.start_offset, tactile_norm=config.tactile_norm,
                                             load_visual=uses_visual(config), verify=True)
    check_modalities(config, train, root)
    report_drops({"train": train, "val": val, "test": test})
    subsets = [stratified_fraction(ds, config.data_fraction, config.split_seed + i) for i, ds in enumerate((train, val, test))]
    return RunData(*subsets, split=split, stats=stats, dataset=dataset_fingerprint(root, (train, val, test)))


def check_modalities(config: TrainConfig, dataset, root: Path | str) -> None:
    """Refuse (before anything is written) a model that needs the camera on a tactile-only dataset."""
    from graspstate.models.registry import build_config

    if getattr(dataset, "tactile_only", False) and uses_visual(config):
        modality = build_config(config.model, **model_options(config)).modality
        raise DatasetError(
            f"{root}: a tactile-only dataset (raw-tactile CSVs, no camera stream) cannot feed {config.model} "
            f"with modality {modality!r}; set model_config: {{modality: tactile}}")


def uses_visual(config: TrainConfig) -> bool:
    """Whether the run's model reads the camera (a tactile-only model skips decoding the frames)."""
    from graspstate.models.registry import build_config

    return build_config(config.model, **model_options(config)).uses_visual


def report_drops(splits: dict[str, Any], out=None) -> None:
    """Print, per split, the windows each alignment rule dropped (nothing is dropped silently)."""
    out = out or sys.stdout
    for name, ds in splits.items():
        lines = ds.report.dropped()
        if lines:
            print(f"{name} split ({ds.report.cases} case(s), {ds.report.windows} window(s) kept) dropped: "
                  + "; ".join(lines), file=out)


def dataset_fingerprint(root: Path, datasets) -> dict[str, Any]:
    """What a resumed run must find again: the cases and window counts of its splits (not the path),
    and the manifest's config hash when the dataset has one."""
    from graspstate.data.manifest import read_manifest

    cases = sorted(f"{split}:{s.ref.key}:{int((ds.window_case == i).sum())}"
                   for split, ds in zip(("train", "val", "test"), datasets) for i, s in enumerate(ds.sources))
    try:
        manifest = read_manifest(root) or {}
    except ValueError:
        manifest = {}
    text = json.dumps({"cases": cases, "config_hash": manifest.get("config_hash")}, sort_keys=True)
    return {"hash": hashlib.sha256(text.encode()).hexdigest()[:16], "cases": len(cases),
            "windows": int(sum(len(ds) for ds in datasets))}
