"""``graspstate info``: a table of objects, cases per label, frames per case and measured rates.

Built on the same per-case check as ``validate`` (headers only, no pixel decoding), so it is quick
and reports rates measured from the time lists, not assumed.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from graspstate.data.layout import DataFormatError
from graspstate.domain import LABELS
from graspstate.data.validate import CaseCheck, check_dataset


@dataclass
class ObjectSummary:
    """One table row."""

    object: str
    cases_per_label: tuple[int, int, int]
    visual_frames: list[int]
    tactile_frames: list[int]
    visual_hz: list[float]
    tactile_hz: list[float]
    tactile_sources: set[str]
    broken: int

    @staticmethod
    def of(name: str, checks: list[CaseCheck]) -> "ObjectSummary":
        per_label = [0, 0, 0]
        for c in checks:
            if c.name is not None:
                per_label[c.name.label] += 1

        def collect(attr, what):
            found = [getattr(c, attr) for c in checks if getattr(c, attr) is not None]
            return [getattr(f, what) for f in found if getattr(f, what) is not None and (what != "count" or f.count)]

        return ObjectSummary(
            name, tuple(per_label), collect("visual", "count"), collect("tactile", "count"),
            collect("visual", "rate_hz"), collect("tactile", "rate_hz"),
            {c.tactile_source for c in checks if c.tactile_source}, sum(not c.ok for c in checks),
        )


def summarize(root: os.PathLike | str, tactile_csv: os.PathLike | str | None = None) -> list[ObjectSummary]:
    """One summary per object folder under ``root`` (problems are left to ``validate``)."""
    result = check_dataset(root, decode=False, tactile_csv=tactile_csv)
    by_object: dict[str, list[CaseCheck]] = {}
    for c in result.cases:
        by_object.setdefault(c.object, []).append(c)
    root = Path(root)
    objects = sorted(p.name for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")) if root.is_dir() else []
    return [ObjectSummary.of(o, by_object.get(o, [])) for o in objects]


def _range(values: list[float], fmt: str = "{:.0f}") -> str:
    if not values:
        return "-"
    lo, hi = min(values), max(values)
    return fmt.format(lo) if np.isclose(lo, hi) else f"{fmt.format(lo)}-{fmt.format(hi)}"


def format_table(rows: list[ObjectSummary]) -> str:
    """Fixed-width table plus a totals line."""
    header = ["object", "cases", *(f"{n}" for n in LABELS), "visual frames", "tactile frames",
              "camera Hz", "tactile Hz", "tactile from", "broken*"]
    body = []
    for r in rows:
        body.append([r.object, str(sum(r.cases_per_label)), *map(str, r.cases_per_label),
                     _range(r.visual_frames), _range(r.tactile_frames), _range(r.visual_hz, "{:.1f}"),
                     _range(r.tactile_hz, "{:.1f}"), "+".join(sorted(r.tactile_sources)) or "-", str(r.broken)])
    totals = np.sum([r.cases_per_label for r in rows], axis=0) if rows else np.zeros(3, int)
    body.append(["TOTAL", str(int(totals.sum())), *map(str, totals.astype(int)),
                 _range(sum((r.visual_frames for r in rows), [])), _range(sum((r.tactile_frames for r in rows), [])),
                 _range(sum((r.visual_hz for r in rows), []), "{:.1f}"),
                 _range(sum((r.tactile_hz for r in rows), []), "{:.1f}"), "", str(sum(r.broken for r in rows))])
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip() for row in [header, *body]]
    lines.insert(1, "  ".join("-" * w for w in widths))
    lines.insert(len(lines) - 1, lines[1])
    return "\n".join(lines)


def print_info(root: os.PathLike | str, tactile_csv: os.PathLike | str | None = None, out=None) -> int:
    """Print the table; a missing or empty root is a :class:`DataFormatError` (one line on stderr)."""
    out = out or sys.stdout
    rows = summarize(root, tactile_csv)
    if not rows:
        raise DataFormatError(root, f"no object folders (run `graspstate validate {root}` for details)")
    print(f"dataset {root}: {len(rows)} object(s)", file=out)
    print(format_table(rows), file=out)
    print(f"* broken: from image headers, file names and time lists only (quick); truncated or corrupt JPGs "
          f"show only in `graspstate validate {root}`, which decodes every frame", file=out)
    if any(r.broken for r in rows):
        print(f"some cases are broken: run `graspstate validate {root}` to list the problems", file=out)
    return 0
