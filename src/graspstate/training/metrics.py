"""Classification metrics as the authors report them: macro-averaged precision / recall / F1 and
confusion matrices normalised per true class.

Kept free of scikit-learn (not a dependency) but with the same conventions, so numbers compare
with the paper's: macro averages run over the classes that occur in the true or the predicted
labels, and a class that is never predicted has precision 0 (no division by zero).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from graspstate import atomic
from graspstate.domain import LABELS


@dataclass(frozen=True)
class ClassScores:
    """Precision / recall / F1 of one class, and how many true samples it has (support)."""

    name: str
    precision: float
    recall: float
    f1: float
    support: int


@dataclass(frozen=True)
class Metrics:
    """Everything a table row or a log line needs; fractions in [0, 1] (tables print percent)."""

    accuracy: float
    precision: float
    recall: float
    f1: float
    per_class: tuple[ClassScores, ...]
    confusion: tuple[tuple[int, ...], ...]
    count: int

    def to_dict(self) -> dict:
        d = asdict(self)
        d["per_class"] = [asdict(c) for c in self.per_class]
        d["confusion"] = [list(r) for r in self.confusion]
        d["confusion_normalized"] = normalize_confusion(np.array(self.confusion)).tolist()
        return d

    def summary(self) -> dict[str, float]:
        """The four headline figures, for per-epoch logs."""
        return {"accuracy": self.accuracy, "precision": self.precision, "recall": self.recall, "f1": self.f1}


def _as_labels(values: Sequence[int] | np.ndarray, what: str, num_classes: int) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        raise ValueError(f"{what}: expected a 1-D sequence of class indices, got shape {arr.shape}")
    if arr.size and (not np.issubdtype(arr.dtype, np.integer)):
        if not np.all(np.equal(np.mod(arr, 1), 0)):
            raise ValueError(f"{what}: expected integer class indices, got dtype {arr.dtype}")
        arr = arr.astype(np.int64)
    if arr.size and (arr.min() < 0 or arr.max() >= num_classes):
        raise ValueError(f"{what}: class indices must lie in [0, {num_classes - 1}], got {arr.min()}..{arr.max()}")
    return arr.astype(np.int64)


def confusion_matrix(y_true, y_pred, num_classes: int = len(LABELS)) -> np.ndarray:
    """Counts ``[true, predicted]`` as an int64 ``num_classes x num_classes`` array."""
    t = _as_labels(y_true, "y_true", num_classes)
    p = _as_labels(y_pred, "y_pred", num_classes)
    if t.shape != p.shape:
        raise ValueError(f"y_true and y_pred differ in length: {t.size} vs {p.size}")
    return np.bincount(t * num_classes + p, minlength=num_classes * num_classes).reshape(num_classes, num_classes)


def normalize_confusion(cm: np.ndarray) -> np.ndarray:
    """Rows divided by their sums (each true class sums to 1); a class with no samples stays 0."""
    cm = np.asarray(cm, dtype=np.float64)
    rows = cm.sum(axis=1, keepdims=True)
    return np.divide(cm, rows, out=np.zeros_like(cm), where=rows > 0)


def _safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    num = num.astype(np.float64)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def compute_metrics(y_true, y_pred, num_classes: int = len(LABELS),
                    class_names: Sequence[str] | None = None) -> Metrics:
    """Accuracy, macro precision / recall / F1 and per-class figures from predicted labels."""
    names = tuple(class_names) if class_names is not None else (
        LABELS if num_classes == len(LABELS) else tuple(str(i) for i in range(num_classes)))
    if len(names) != num_classes:
        raise ValueError(f"class_names has {len(names)} entries, expected {num_classes}")
    cm = confusion_matrix(y_true, y_pred, num_classes)
    total = int(cm.sum())
    if total == 0:
        raise ValueError("no samples to score: y_true is empty")
    tp = np.diag(cm)
    predicted, actual = cm.sum(axis=0), cm.sum(axis=1)
    precision, recall = _safe_div(tp, predicted), _safe_div(tp, actual)
    f1 = _safe_div(2 * precision * recall, precision + recall)
    present = (predicted + actual) > 0
    per_class = tuple(
        ClassScores(names[i], float(precision[i]), float(recall[i]), float(f1[i]), int(actual[i]))
        for i in range(num_classes)
    )
    return Metrics(
        accuracy=float(tp.sum() / total),
        precision=float(precision[present].mean()),
        recall=float(recall[present].mean()),
        f1=float(f1[present].mean()),
        per_class=per_class,
        confusion=tuple(tuple(int(v) for v in row) for row in cm),
        count=total,
    )


def plot_confusion(cm: np.ndarray, path: str | Path, title: str = "",
                   class_names: Sequence[str] = LABELS) -> Path:
    """Write the per-true-class normalised confusion matrix as a PNG (headless Agg backend)."""
    # lazy: choosing the headless backend is a process-wide setting, made only when a plot is drawn
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    norm = normalize_confusion(cm)
    n = norm.shape[0]
    fig, ax = plt.subplots(figsize=(3.2 + 0.4 * n, 2.8 + 0.4 * n), dpi=120)
    try:
        ax.imshow(norm, vmin=0.0, vmax=1.0, cmap="Blues")
        for i in range(n):
            for j in range(n):
                ax.text(j, i, f"{norm[i, j]:.2f}", ha="center", va="center",
                        color="white" if norm[i, j] > 0.5 else "black", fontsize=9)
        ax.set_xticks(range(n), list(class_names), rotation=30, ha="right")
        ax.set_yticks(range(n), list(class_names))
        ax.set_xlabel("predicted")
        ax.set_ylabel("true")
        if title:
            ax.set_title(title, fontsize=10)
        fig.tight_layout()
        path = atomic.write_file(path, lambda tmp: fig.savefig(tmp, format="png"))
    finally:
        plt.close(fig)
    return path
