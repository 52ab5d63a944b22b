"""Where a product of experts errs: each expert's and the product's errors by window position.

``python -m graspstate.app.fusion_errors --visual RUN --tactile RUN [--weight W] [--boundary 10]``
scores a visual-only and a tactile-only run on one split (the runs' own split and statistics),
adds their log-probabilities as ``models.experts`` does (``log p_visual + W log p_tactile``), and
splits the windows by the camera frame they open at in their case: early windows (before
``boundary``), where the object has had little time to move against the lift, and the rest. The
two runs must score the same windows (the demo's visual and tactile variants of one seed do).
``--by-class`` adds each true state's error rate per band of first camera frames (``--bands``):
which expert fails which state, and when. docs/results/camera.md (sessions 9 and 11) has the
demos' figures.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch
from torch.utils.data import DataLoader, Subset

from graspstate.domain import GraspState
from graspstate.runs import load_best_model
from graspstate.training.data_setup import build_run_data
from graspstate.training.evaluate import SPLITS, load_run_config
from graspstate.training.metrics import compute_metrics


# first camera frames opening each band of --by-class after the first (the lift starts near frame 2)
DEFAULT_BANDS = (4, 6, 8, 10, 14, 20)


@dataclass
class ScoredWindows:
    """One run's log-probabilities on a split, with each window's label and first camera frame."""

    log_probs: np.ndarray  # [N, 3]
    labels: np.ndarray  # [N]
    start_frame: np.ndarray  # [N]


def score_windows(run: Path | str, split: str = "test", batch_size: int = 128) -> ScoredWindows:
    """``run``'s best model on ``split``: log-softmax per window, in the split's window order."""
    if split not in SPLITS:
        raise ValueError(f"split: expected one of {', '.join(SPLITS)}, got {split!r}")
    config = load_run_config(Path(run))
    model = load_best_model(Path(run), config.to_dict()).eval()
    dataset = getattr(build_run_data(config, run_dir=run, progress=False), split)
    if len(dataset) == 0:
        raise ValueError(f"the {split} split of {run} is empty (0 windows)")
    base, index = (dataset.dataset, np.asarray(dataset.indices)) if isinstance(dataset, Subset) \
        else (dataset, np.arange(len(dataset)))
    log_probs, labels = [], []
    with torch.no_grad():
        for visual, tactile, label in DataLoader(dataset, batch_size=batch_size):
            log_probs.append(torch.log_softmax(model(visual, tactile), dim=1))
            labels.append(label)
    return ScoredWindows(torch.cat(log_probs).numpy(), torch.cat(labels).numpy(), base.window_start[index])


def _row(name: str, predicted: np.ndarray, labels: np.ndarray, early: np.ndarray) -> dict:
    wrong = predicted != labels
    late = ~early
    return {"model": name, "f1": 100 * compute_metrics(labels, predicted).f1,
            "error_early": 100 * float(wrong[early].mean()) if early.any() else float("nan"),
            "error_late": 100 * float(wrong[late].mean()) if late.any() else float("nan"),
            "f1_late": 100 * compute_metrics(labels[late], predicted[late]).f1 if late.any() else float("nan")}


def window_position_errors(visual: ScoredWindows, tactile: ScoredWindows, weight: float,
                           boundary: int = 10) -> dict:
    """Macro F1 and the error rates of early (first frame < ``boundary``) and later windows, for
    each expert and their product with tactile weight ``weight``."""
    _check_same_windows(visual, tactile)
    early = visual.start_frame < boundary
    rows = [_row(name, predicted, visual.labels, early) for name, predicted in _predictions(visual, tactile, weight).items()]
    return {"windows": int(len(early)), "early_windows": int(early.sum()), "boundary": boundary, "rows": rows}


def class_position_errors(visual: ScoredWindows, tactile: ScoredWindows, weight: float,
                          bands: Sequence[int] = DEFAULT_BANDS) -> dict:
    """Each model's error rate (%) on each true state, per band of first camera frames: the bands
    are ``[-inf, b0), [b0, b1), ..., [b_last, inf)``; a band without windows of a state reads NaN."""
    edges = [int(b) for b in bands]
    if not edges or any(b <= a for a, b in zip(edges, edges[1:])):
        raise ValueError(f"bands: expected increasing camera frames, got {list(bands)}")
    _check_same_windows(visual, tactile)
    band = np.searchsorted(np.asarray(edges), visual.start_frame, side="right")
    names = [f"< {edges[0]}"] + [f"{a}-{b - 1}" for a, b in zip(edges, edges[1:])] + [f">= {edges[-1]}"]
    in_band = [band == k for k in range(len(names))]
    rows = []
    for model, predicted in _predictions(visual, tactile, weight).items():
        for state in GraspState:
            cells = [(visual.labels == state) & m for m in in_band]
            errors = [100 * float((predicted[m] != state).mean()) if m.any() else float("nan") for m in cells]
            rows.append({"model": model, "state": state.name.lower(), "errors": errors})
    return {"bands": names, "windows": [int(m.sum()) for m in in_band], "rows": rows}


def format_class_table(result: dict) -> str:
    head = " | ".join(f"frames {n} ({c})" for n, c in zip(result["bands"], result["windows"]))
    lines = [f"| model | true state | {head} |", "|---|---|" + "---|" * len(result["bands"])]
    lines += [f"| {r['model']} | {r['state']} | " + " | ".join(f"{e:.0f}" for e in r["errors"]) + " |"
              for r in result["rows"]]
    return "error (%) per true state and first camera frame (windows per band)\n\n" + "\n".join(lines) + "\n"


def _predictions(visual: ScoredWindows, tactile: ScoredWindows, weight: float) -> dict[str, np.ndarray]:
    """Each expert's and their product's predicted state per window, by the name the tables print."""
    return {"visual": visual.log_probs.argmax(1), "tactile": tactile.log_probs.argmax(1),
            f"product (w = {weight:g})": (visual.log_probs + weight * tactile.log_probs).argmax(1)}


def _check_same_windows(visual: ScoredWindows, tactile: ScoredWindows) -> None:
    if not (np.array_equal(visual.labels, tactile.labels) and np.array_equal(visual.start_frame, tactile.start_frame)):
        raise ValueError("the visual and the tactile run score different windows (not the same dataset and split)")


def format_table(result: dict) -> str:
    b = result["boundary"]
    lines = [f"{result['windows']} windows, {result['early_windows']} opening before camera frame {b}", "",
             f"| model | F1 | error, first frame < {b} (%) | error, later (%) | F1, later |", "|---|---|---|---|---|"]
    lines += [f"| {r['model']} | {r['f1']:.1f} | {r['error_early']:.1f} | {r['error_late']:.1f} | {r['f1_late']:.1f} |"
              for r in result["rows"]]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m graspstate.app.fusion_errors", description=__doc__.split("\n")[0])
    p.add_argument("--visual", required=True, help="visual-only run folder")
    p.add_argument("--tactile", required=True, help="tactile-only run folder (the same dataset and split)")
    p.add_argument("--weight", type=float, default=0.5, help="tactile weight of the product (default 0.5)")
    p.add_argument("--boundary", type=int, default=10, help="first camera frame of the later windows (default 10)")
    p.add_argument("--split", default="test", choices=SPLITS)
    p.add_argument("--by-class", action="store_true", help="also each true state's error per band of first frames")
    p.add_argument("--bands", type=int, nargs="+", default=list(DEFAULT_BANDS),
                   help="first camera frames that open each band after the first (default "
                        f"{' '.join(map(str, DEFAULT_BANDS))})")
    args = p.parse_args(argv)
    try:
        visual, tactile = score_windows(args.visual, args.split), score_windows(args.tactile, args.split)
        result = window_position_errors(visual, tactile, args.weight, args.boundary)
        by_class = class_position_errors(visual, tactile, args.weight, args.bands) if args.by_class else None
    except (ValueError, FileNotFoundError) as exc:
        print(f"fusion_errors: error: {exc}", file=sys.stderr)
        return 2
    print(format_table(result), end="")
    if by_class is not None:
        print("\n" + format_class_table(by_class), end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
