"""Small JSON files written atomically (splits, statistics): temporary name, then rename."""

from __future__ import annotations

import json
import os
from pathlib import Path

from graspstate import atomic


def write_text(path: os.PathLike | str, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (never a half file)."""
    return atomic.write_text(path, text)


def write_json(path: os.PathLike | str, data: dict) -> Path:
    """Write ``data`` as indented JSON to ``path`` via a temporary file in the same folder."""
    return write_text(path, json.dumps(data, indent=2) + "\n")


def read_json_object(path: os.PathLike | str, what: str) -> dict:
    """A JSON object from ``path``; ``ValueError`` naming the file and ``what`` it should hold."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: cannot read {what} JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object holding {what}")
    return data
