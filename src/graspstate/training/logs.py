"""Per-epoch metric logs: ``metrics.jsonl`` and ``metrics.csv`` in the run folder, and TensorBoard
event files in ``<run>/tensorboard`` (on by default, ``TrainConfig.tensorboard``; one scalar per
metric per epoch, so it costs next to nothing).

The files are rewritten whole (temporary name, then rename) from the history kept in the resume
checkpoint, so a run that was killed and resumed ends with exactly one line per epoch.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any, Callable, Sequence

from graspstate.atomic import write_text as atomic_write_text
from graspstate.runs import METRICS_CSV, METRICS_JSONL



def default_tensorboard_factory(log_dir: Path):
    """A ``SummaryWriter`` for ``log_dir``; a clear error when the pinned package is missing."""
    try:  # lazy: slow to import, and only a run that logs to TensorBoard needs it
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        raise RuntimeError("tensorboard: TensorBoard logging is on (TrainConfig.tensorboard) but the tensorboard "
                           "package is not installed; pip install -r requirements.txt, or set tensorboard: false"
                           ) from None
    return SummaryWriter(log_dir=str(log_dir))


class MetricsLogger:
    """Writes the epoch history; ``enabled=False`` on ranks other than 0 (they never write)."""

    def __init__(self, out: Path, enabled: bool = True,
                 tensorboard_factory: Callable[[Path], Any] | None = default_tensorboard_factory,
                 already_logged: int = 0):
        """``already_logged``: epochs a resumed run had sent to TensorBoard before it stopped."""
        self.out = Path(out)
        self.enabled = enabled
        self._tb = tensorboard_factory(self.out / "tensorboard") if (enabled and tensorboard_factory) else None
        self._tb_written = already_logged

    def write(self, history: Sequence[dict[str, Any]]) -> None:
        if not self.enabled:
            return
        atomic_write_text(self.out / METRICS_JSONL, "".join(json.dumps(r) + "\n" for r in history))
        columns: list[str] = []
        for record in history:
            columns += [k for k in record if k not in columns]
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=columns)
        writer.writeheader()
        writer.writerows(history)
        atomic_write_text(self.out / METRICS_CSV, buf.getvalue())
        if self._tb is not None:
            for record in history[self._tb_written:]:
                for key, value in record.items():
                    if key != "epoch" and isinstance(value, (int, float)):
                        self._tb.add_scalar(key.replace("_", "/", 1), value, record["epoch"])
            self._tb.flush()
            self._tb_written = len(history)

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]
