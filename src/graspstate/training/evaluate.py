"""``graspstate evaluate``: score a finished run's best model on one split, with its cost.

Reports accuracy and macro precision / recall / F1 (the authors' averaging), per-class figures,
the confusion matrix normalised per true class (PNG), size in millions of parameters, FLOPs per
window and single-window latency (``models.profile``). Writes ``eval_<split>.json`` and ``eval_<split>.md`` in the run.

``--data`` naming a dataset that holds none of the run's objects (e.g. a sim-trained tactile-only
run scored on the real raw-tactile CSVs) scores every case of that dataset (split ``all``, with the
run's normalisation statistics) and adds the figures per object; that report is written as
``eval_<dataset folder>.json`` / ``.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from torch import nn

from graspstate import atomic
from graspstate.models.profile import count_flops, count_parameters, forward_seconds
from graspstate.runs import CONFIG_FILE, load_best_model, read_run_config
from graspstate.training.config import TrainConfig
from graspstate.training.data_setup import build_run_data
from graspstate.training.distributed import resolve_device
from graspstate.training.loop import score_dataset
from graspstate.training.metrics import Metrics, plot_confusion

SPLITS = ("train", "val", "test")


@dataclass
class ModelCost:
    params: int
    flops: int
    latency_ms: float

    def to_dict(self) -> dict[str, float]:
        return {"params": self.params, "params_m": self.params / 1e6, "flops": self.flops,
                "gflops": self.flops / 1e9, "latency_ms": self.latency_ms}


def model_cost(model: nn.Module, repeats: int = 20) -> ModelCost:
    """Size, FLOPs and batch-1 latency (on the model's device) via ``models.profile``."""
    return ModelCost(count_parameters(model), count_flops(model, batch_size=1),
                     1000.0 * forward_seconds(model, batch_size=1, repeats=repeats))


def load_run_config(run: Path) -> TrainConfig:
    """The run's ``config.yaml`` as a validated :class:`TrainConfig`."""
    read_run_config(run)  # a folder without config.yaml is not a run: the same error as every reader
    return TrainConfig.from_yaml(Path(run) / CONFIG_FILE)


def format_markdown(title: str, metrics: Metrics, cost: ModelCost | None, extra: dict[str, Any]) -> str:
    lines = [f"# {title}", ""]
    lines += [f"- {k}: {v}" for k, v in extra.items()]
    lines += ["", "| metric | value (%) |", "|---|---|"]
    lines += [f"| {k} | {100 * v:.2f} |" for k, v in metrics.summary().items()]
    lines += ["", "| class | precision (%) | recall (%) | F1 (%) | support |", "|---|---|---|---|---|"]
    lines += [f"| {c.name} | {100 * c.precision:.2f} | {100 * c.recall:.2f} | {100 * c.f1:.2f} | {c.support} |"
              for c in metrics.per_class]
    names = [c.name for c in metrics.per_class]
    norm = np.array(metrics.to_dict()["confusion_normalized"])
    lines += ["", "Confusion matrix, normalised per true class (rows: true, columns: predicted):", "",
              "| true \\ predicted | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
    lines += [f"| {names[i]} | " + " | ".join(f"{v:.2f}" for v in norm[i]) + " |" for i in range(len(names))]
    if cost is not None:
        c = cost.to_dict()
        lines += ["", "| size (M params) | GFLOPs / window | latency (ms, batch 1) |", "|---|---|---|",
                  f"| {c['params_m']:.3f} | {c['gflops']:.3f} | {c['latency_ms']:.2f} |"]
    return "\n".join(lines) + "\n"


def evaluate_run(run: Path | str, data: Path | str | None = None, split: str = "test",
                 progress: bool = True, latency_repeats: int = 20) -> dict[str, Any]:
    """Score ``run``'s best model on ``split`` (rebuilt with the run's own split and stats)."""
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {', '.join(SPLITS)}, got {split!r}")
    run = Path(run)
    config = load_run_config(run)
    if data is not None:
        config = config.replace(data=str(data))
        if foreign_dataset(run, data):
            return evaluate_on_dataset(run, config, data, progress, latency_repeats)
    model = load_best_model(run, config.to_dict())
    run_data = build_run_data(config, run_dir=run)
    dataset = getattr(run_data, split)
    if len(dataset) == 0:
        raise ValueError(f"the {split} split of {run} is empty (0 windows); nothing to evaluate")
    device = resolve_device(config.device)
    model.to(device)
    metrics = score_dataset(model, dataset, 2 * config.batch_size, device, config.amp and device.type == "cuda",
                            progress, f"evaluate {split}")
    cost = model_cost(model, latency_repeats)
    figure = plot_confusion(np.array(metrics.confusion), run / f"confusion_{split}.png",
                            title=f"{config.model} · {split}")
    extra = {"run": str(run), "model": config.model, "split": split, "windows": metrics.count,
             "objects": ", ".join(getattr(run_data.split, split, ()) or ()), "device": str(device)}
    report = {**extra, "metrics": metrics.to_dict(), "cost": cost.to_dict(), "confusion_png": str(figure)}
    atomic.write_text(run / f"eval_{split}.json", json.dumps(report, indent=2) + "\n")
    atomic.write_text(run / f"eval_{split}.md", format_markdown(f"Evaluation of {run.name} on {split}",
                                                                     metrics, cost, extra))
    return report


def foreign_dataset(run: Path, data: Path | str) -> bool:
    """True when ``data`` holds none of the objects of ``run``'s split (another dataset altogether)."""
    from graspstate.data.layout import list_cases
    from graspstate.data.splits import Split
    from graspstate.training.data_setup import SPLIT_FILE

    split_file = Path(run) / SPLIT_FILE
    if not split_file.is_file():
        return False
    split = Split.load(split_file)
    ours = set(split.train) | set(split.val) | set(split.test)
    return not ours & {ref.object for ref in list_cases(data)}


def per_object_metrics(dataset, y_true: np.ndarray, y_pred: np.ndarray) -> dict[str, Metrics]:
    """Metrics of each object's windows (``dataset`` a GSAWindowDataset, in window order)."""
    from graspstate.training.metrics import compute_metrics

    objects = np.array([key.split("/")[0] for key in dataset.case_keys])[dataset.window_case]
    return {obj: compute_metrics(y_true[objects == obj], y_pred[objects == obj]) for obj in sorted(set(objects))}


def evaluate_on_dataset(run: Path, config: TrainConfig, data: Path | str, progress: bool = True,
                        latency_repeats: int = 20) -> dict[str, Any]:
    """Score ``run``'s best model on every case of ``data`` (another dataset), per object too."""
    from torch.utils.data import DataLoader

    from graspstate.data.dataset import GSAWindowDataset
    from graspstate.data.normalize import ChannelStats
    from graspstate.training.data_setup import STATS_FILE, check_modalities, uses_visual
    from graspstate.training.distributed import resolve_device
    from graspstate.training.loop import predict
    from graspstate.training.metrics import compute_metrics

    data = Path(data)
    stats = ChannelStats.load(run / STATS_FILE)
    dataset = GSAWindowDataset(data, None, config.window_spec(), config.image_size, stats,
                               progress=progress, load_visual=uses_visual(config))
    check_modalities(config, dataset, data)
    if len(dataset) == 0:
        raise ValueError(f"{data}: no windows to evaluate")
    model = load_best_model(run, config.to_dict())
    device = resolve_device(config.device)
    model.to(device)
    loader = DataLoader(dataset, batch_size=2 * config.batch_size, shuffle=False)
    y_true, y_pred = predict(model, loader, device, False, progress, f"evaluate {data.name}")
    metrics = compute_metrics(y_true, y_pred)
    objects = per_object_metrics(dataset, y_true, y_pred)
    cost = model_cost(model, latency_repeats)
    tag = data.name or "data"
    figure = plot_confusion(np.array(metrics.confusion), run / f"confusion_{tag}.png", title=f"{config.model} · {tag}")
    extra = {"run": str(run), "model": config.model, "split": "all", "data": str(data), "windows": metrics.count,
             "objects": ", ".join(objects), "device": str(device)}
    report = {**extra, "metrics": metrics.to_dict(), "per_object": {k: m.to_dict() for k, m in objects.items()},
              "cost": cost.to_dict(), "confusion_png": str(figure)}
    text = format_markdown(f"Evaluation of {run.name} on every case of {data}", metrics, cost, extra)
    text += "\n| object | windows | accuracy | F1 |\n|---|---|---|---|\n" + "".join(
        f"| {k} | {m.count} | {100 * m.accuracy:.1f} | {100 * m.f1:.1f} |\n" for k, m in objects.items())
    atomic.write_text(run / f"eval_{tag}.json", json.dumps(report, indent=2) + "\n")
    atomic.write_text(run / f"eval_{tag}.md", text)
    return report
