"""Range checks shared by the config dataclasses, so a bad value is named the same way everywhere."""

from __future__ import annotations

import math
from dataclasses import fields, is_dataclass


def check_number_fields(config, low: float = 0.0, high: float | None = None) -> None:
    """Every field of the dataclass ``config`` must be a finite real number in ``[low, high]``."""
    expected = f"a finite number >= {low:g}" if high is None else f"a number in [{low:g}, {high:g}]"
    for f in fields(config):
        value = getattr(config, f.name)
        ok = (not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
              and value >= low and (high is None or value <= high))
        if not ok:
            raise ValueError(f"{type(config).__name__}.{f.name}: expected {expected}, got {value!r}")


def non_finite(value, where: str) -> tuple[str, float] | None:
    """The first NaN or infinite number in ``value`` (numbers, mappings, sequences, dataclasses), by path."""
    if isinstance(value, float):
        return None if math.isfinite(value) else (where, value)
    if isinstance(value, dict):
        items = ((f"{where}.{k}", v) for k, v in value.items())
    elif isinstance(value, (list, tuple)):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(value))
    elif is_dataclass(value) and not isinstance(value, type):
        items = ((f"{where}.{f.name}", getattr(value, f.name)) for f in fields(value))
    else:
        return None
    for path, item in items:
        found = non_finite(item, path)
        if found:
            return found
    return None


def check_finite(config, error: type[Exception] = ValueError, prefix: str | None = None) -> None:
    """Refuse a config holding NaN or an infinity anywhere (YAML's ``.inf`` and ``.nan`` parse as floats).

    The message names the field as ``<prefix>.<field>`` (default prefix: the class name).
    """
    name = type(config).__name__ if prefix is None else prefix
    for f in fields(config):
        found = non_finite(getattr(config, f.name), f"{name}.{f.name}" if name else f.name)
        if found:
            raise error(f"{found[0]}: expected a finite number, got {found[1]!r}")
