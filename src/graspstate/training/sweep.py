"""``graspstate sweep``: the paper's ablation Tables II-V, trained and scored in one command.

Each table varies one setting (window length, frame interval, image size, modality); every
column is one training run selected on validation and scored once on test. The table is written
in the paper's layout — Precision / Recall / F1 / Size rows, one column per setting — as markdown
and CSV, our figure first and the paper's in brackets, with a confusion-matrix PNG per setting.

``--scale`` makes it fit a CPU: fewer epochs, a fraction of the windows, images capped at a side
length. The scale is printed in every table, because numbers at a reduced scale are not the
paper's experiment.
"""

from __future__ import annotations

import csv
import io
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from graspstate import atomic
from graspstate.cluster import EXECUTORS, ray_map
from graspstate.config import Config, option
from graspstate.domain import PAPER_SIZES_M
from graspstate.models.profile import count_parameters_of
from graspstate.runs import CONFIG_FILE, RESULT_FILE
from graspstate.training.api import train
from graspstate.training.config import ConfigError, TrainConfig
from graspstate.training.data_setup import model_options
from graspstate.training.metrics import plot_confusion


@dataclass(frozen=True)
class TableSpec:
    key: str
    title: str
    field: str  # what each column changes
    settings: tuple[Any, ...]
    paper_best: Any
    paper: dict[str, tuple[float, ...]]  # precision / recall / f1 / size, one value per setting


def _paper_sizes(option: str, settings: tuple[Any, ...]) -> tuple[float, ...]:
    """The paper's Size (M) row of one table, from the one table in ``domain``."""
    return tuple(PAPER_SIZES_M[option][s] for s in settings)


# DESIGN.md section 4 (the paper's Tables II-V). Size is millions of parameters.
TABLES: dict[str, TableSpec] = {
    "length": TableSpec("length", "Table II: sequence length", "length", (3, 4, 5, 6, 7, 8), 5, {
        "precision": (75.78, 95.21, 99.97, 99.80, 90.27, 90.13),
        "recall": (67.27, 95.49, 99.98, 99.74, 88.81, 79.91),
        "f1": (67.42, 95.08, 99.98, 99.77, 88.79, 79.83),
        "size": _paper_sizes("length", (3, 4, 5, 6, 7, 8))}),
    "interval": TableSpec("interval", "Table III: frame interval", "interval", (1, 2, 3), 1, {
        "precision": (99.97, 98.03, 85.62), "recall": (99.98, 98.50, 85.50),
        "f1": (99.98, 98.23, 83.80), "size": _paper_sizes("interval", (1, 2, 3))}),
    "image-size": TableSpec("image-size", "Table IV: image size", "image_size", (32, 64, 112, 224, 512), 112, {
        "precision": (76.78, 90.01, 99.97, 89.36, 73.44), "recall": (66.68, 80.05, 99.98, 89.12, 69.86),
        "f1": (66.48, 80.44, 99.98, 87.21, 62.23), "size": _paper_sizes("image_size", (32, 64, 112, 224, 512))}),
    "modality": TableSpec("modality", "Table V: modality", "modality", ("tactile", "visual", "fusion"), "fusion", {
        "precision": (70.30, 79.74, 99.97), "recall": (72.36, 79.77, 99.98),
        "f1": (67.11, 79.27, 99.98), "size": _paper_sizes("modality", ("tactile", "visual", "fusion"))}),
}
ROWS = (("Precision", "precision"), ("Recall", "recall"), ("F1", "f1"), ("Size", "size"))


@dataclass(frozen=True)
class SweepScale(Config):
    """How small to run: epochs, fraction of windows kept per split, largest image side."""

    name: str = option("full", "the scale's name, printed in every table")
    epochs: int | None = option(None, "epochs of every column (default: the base config's)", min=1)
    data_fraction: float = option(1.0, "fraction of each split's windows kept", gt=0, max=1)
    image_cap: int | None = option(None, "largest image side (default: none)", min=16)

    def describe(self) -> str:
        return (f"scale '{self.name}': epochs={self.epochs or 'config'}, data fraction={self.data_fraction:g}, "
                f"image size cap={self.image_cap or 'none'}")

    @classmethod
    def parse(cls, text: str) -> "SweepScale":
        """A preset name (``full``, ``cpu``, ``tiny``) or ``epochs=2,fraction=0.25,image_cap=32``."""
        if text in SCALES:
            return SCALES[text]
        values: dict[str, Any] = {}
        names = {"epochs": ("epochs", int), "fraction": ("data_fraction", float),
                 "image_cap": ("image_cap", int)}
        for part in filter(None, (p.strip() for p in text.split(","))):
            key, sep, value = part.partition("=")
            if not sep or key not in names:
                raise ConfigError(f"--scale: cannot read {part!r}; expected one of {', '.join(SCALES)} or "
                                  f"comma-separated {', '.join(k + '=...' for k in names)}")
            field, kind = names[key]
            try:
                values[field] = kind(value)
            except ValueError:
                raise ConfigError(f"--scale: {key} expects a {kind.__name__}, got {value!r}") from None
        return cls(name=text, **values)


SCALES = {
    "full": SweepScale("full"),
    "cpu": SweepScale("cpu", epochs=3, data_fraction=0.25, image_cap=32),
    "tiny": SweepScale("tiny", epochs=1, data_fraction=0.1, image_cap=16),
}


def setting_config(base: TrainConfig, table: TableSpec, setting: Any, scale: SweepScale) -> TrainConfig:
    """The run config for one column: the base config, the setting, then the scale's limits."""
    changes: dict[str, Any] = {"data_fraction": base.data_fraction * scale.data_fraction}
    if table.field == "modality":
        changes["model_config"] = {**base.model_config, "modality": setting}
    else:
        changes[table.field] = setting
    if scale.epochs is not None:
        changes["epochs"] = scale.epochs
    size = changes.get("image_size", base.image_size)
    if scale.image_cap is not None and size > scale.image_cap:
        changes["image_size"] = scale.image_cap
    return base.replace(**changes)


def _cell(ours: float | None, paper: float, percent: bool = True) -> str:
    mine = "n/a" if ours is None else (f"{100 * ours:.2f}" if percent else f"{ours:.4g}")
    return f"{mine} ({paper:.2f})"


def render_table(table: TableSpec, columns: list[dict[str, Any]], scale: SweepScale) -> tuple[str, str]:
    """Markdown and CSV of one table: rows Precision / Recall / F1 / Size, ours (paper)."""
    heads = [_column_head(table, c) for c in columns]
    md = [f"## {table.title}", "", f"Ours (paper's in brackets); {scale.describe()}. "
          "Precision / Recall / F1 in %, macro-averaged on the test objects; Size in M parameters.", "",
          "| | " + " | ".join(heads) + " |", "|---" * (len(heads) + 1) + "|"]
    buf = io.StringIO()
    writer = csv.writer(buf)
    plain = [str(c["setting"]) for c in columns]
    writer.writerow(["metric", *[h for head in plain for h in (f"{head} ours", f"{head} paper")]])
    for label, key in ROWS:
        percent = key != "size"
        cells = [_cell(c[key], table.paper[key][c["index"]], percent) for c in columns]
        md.append(f"| {label} | " + " | ".join(cells) + " |")
        row = []
        for c in columns:
            value = c[key]
            row += ["" if value is None else round(100 * value if percent else value, 4), table.paper[key][c["index"]]]
        writer.writerow([label, *row])
    notes = [f"- {_column_head(table, c)}: ran at image size {c['image_size']}" for c in columns
             if table.field == "image_size" and c["image_size"] != c["setting"]]
    notes += [f"- {_column_head(table, c)}: not run ({c['note']})" for c in columns if c.get("note")]
    return "\n".join(md + ([""] + notes if notes else [])) + "\n", buf.getvalue()


def _column_head(table: TableSpec, column: dict[str, Any]) -> str:
    head = str(column["setting"])
    return f"**{head}**" if column["setting"] == table.paper_best else head


def run_setting(config: TrainConfig, run_dir: Path, train_fn: Callable[..., Any], progress: bool) -> dict[str, Any]:
    """Train one column (or reuse a finished run of the same config) and read its test figures."""
    result_path = run_dir / RESULT_FILE
    if result_path.is_file() and (run_dir / CONFIG_FILE).is_file():
        if TrainConfig.from_yaml(run_dir / CONFIG_FILE) == config:
            return json.loads(result_path.read_text())
        shutil.rmtree(run_dir)  # an older run with other settings: start this column afresh
    elif run_dir.exists():
        shutil.rmtree(run_dir)  # an interrupted column: its partial run is not reused
    train_fn(config, run_dir, progress=progress)
    return json.loads(result_path.read_text())


def _run_setting_job(job: tuple[TrainConfig, Path, Callable[..., Any]]) -> tuple[Path, dict[str, Any]]:
    """One column as a cluster task (no progress bars: many run at once)."""
    config, run_dir, train_fn = job
    return run_dir, run_setting(config, run_dir, train_fn, progress=False)


def sweep(base: TrainConfig, tables: list[str], out: Path | str, scale: SweepScale = SCALES["full"],
          progress: bool = True, train_fn: Callable[..., Any] | None = None, executor: str = "local",
          address: str | None = None, task_cpus: float = 1, task_gpus: float = 0) -> dict[str, Path]:
    """Run the named tables (or ``all``); returns the markdown path per table.

    ``executor="ray"`` trains every column as one Ray task asking for ``task_cpus`` CPUs and
    ``task_gpus`` GPUs (on the cluster at ``address``, or a local one), all submitted at once; the
    run folders are written by the workers, so ``out`` must be a path every worker sees (one
    machine, or shared storage). The tables are collected here when all columns are done.
    """
    train_fn = train_fn or train
    if executor not in EXECUTORS:
        raise ConfigError(f"--executor: expected one of {', '.join(EXECUTORS)}, got {executor!r}")
    names = list(TABLES) if tables == ["all"] or "all" in tables else tables
    unknown = [t for t in names if t not in TABLES]
    if unknown:
        raise ConfigError(f"--table: unknown table {unknown[0]!r}; expected one of {', '.join(TABLES)}, all")
    out = Path(out)
    tactile_only = dataset_is_tactile_only(base.data)
    columns_of = {name: [(index, setting, setting_config(base, TABLES[name], setting, scale))
                         for index, setting in enumerate(TABLES[name].settings)] for name in names}
    skipped = {(name, setting) for name in names for _, setting, _ in columns_of[name]
               if TABLES[name].field == "modality" and setting != "tactile" and tactile_only}
    results: dict[Path, dict[str, Any]] = {}
    jobs = [(config, (out / name / str(setting)).resolve(), train_fn)
            for name in names for _, setting, config in columns_of[name] if (name, setting) not in skipped]
    if executor == "ray":  # every column at once; the cluster runs as many as its resources allow
        results = dict(ray_map(_run_setting_job, jobs, num_cpus=task_cpus, num_gpus=task_gpus, address=address))
    written: dict[str, Path] = {}
    summary_md = [f"# Ablation sweep ({scale.describe()})", ""]
    for name in names:
        table = TABLES[name]
        columns = []
        for index, setting, config in columns_of[name]:
            if (name, setting) in skipped:
                # a raw-tactile CSV tree has no camera stream: only the tactile column can run
                columns.append({"setting": setting, "index": index, "image_size": config.image_size,
                                "precision": None, "recall": None, "f1": None, "size": None,
                                "note": "no camera stream in this dataset"})
                continue
            run_dir = out / name / str(setting)
            result = results.get(run_dir.resolve()) or run_setting(config, run_dir, train_fn, progress)
            test = result["test"]
            size = count_parameters_of(config.model, **model_options(config)) / 1e6
            plot_confusion(np.array(test["confusion"]), out / name / f"confusion_{setting}.png",
                           title=f"{table.title.split(':')[0]}: {setting} ({scale.name})")
            columns.append({"setting": setting, "index": index, "image_size": config.image_size,
                            "precision": test["precision"], "recall": test["recall"], "f1": test["f1"],
                            "size": size})
        md, csv_text = render_table(table, columns, scale)
        written[name] = atomic.write_text(out / f"{name}.md", md)
        atomic.write_text(out / f"{name}.csv", csv_text)
        summary_md.append(md)
    atomic.write_text(out / "sweep.md", "\n".join(summary_md))
    return written


def dataset_is_tactile_only(root) -> bool:
    """Whether the dataset root holds raw-tactile CSV cases without a camera stream."""
    from graspstate.data.layout import list_cases
    from graspstate.data.sources import is_tactile_only

    if root is None:
        return False
    refs = list_cases(root)
    return bool(refs) and is_tactile_only(refs[0])
