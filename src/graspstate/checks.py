"""Range checks shared by the config dataclasses, so a bad value is named the same way everywhere."""

from __future__ import annotations

import math
from dataclasses import fields


def check_number_fields(config, low: float = 0.0, high: float | None = None) -> None:
    """Every field of the dataclass ``config`` must be a finite real number in ``[low, high]``."""
    expected = f"a finite number >= {low:g}" if high is None else f"a number in [{low:g}, {high:g}]"
    for f in fields(config):
        value = getattr(config, f.name)
        ok = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
              and value >= low and (high is None or value <= high))
        if not ok:
            raise ValueError(f"{type(config).__name__}.{f.name}: expected {expected}, got {value!r}")
