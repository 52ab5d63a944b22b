"""A simulated dataset's ``manifest.json``: which config generated it, and which cases it holds.

``graspstate simulate`` writes it (settings: seed, image size, trial config and a hash of each
object's catalogue entry; the split; one row per case) and refuses to add to a folder whose
manifest says another config, or that holds data but no manifest. ``graspstate validate`` checks
it against the folders: every case listed exists, every case folder is listed, frames have the
image size it says, and its ``config_hash`` matches its settings (a hand-edited manifest shows).
Recorded (real) datasets have no manifest; nothing is checked for them here.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Any, Iterable

MANIFEST_JSON = "manifest.json"


def config_hash(settings: dict[str, Any]) -> str:
    """sha256 of the canonical JSON of the generating settings (order of keys does not matter)."""
    text = json.dumps(settings, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def object_hash(spec: dict[str, Any]) -> str:
    """A short hash of one object's catalogue entry: a changed ``--catalogue`` changes it."""
    return config_hash(spec)[:16]


def read_manifest(root: os.PathLike | str) -> dict[str, Any] | None:
    """The manifest of ``root``, None when it has none; ``ValueError`` naming it when unreadable."""
    path = Path(root) / MANIFEST_JSON
    if not path.exists():
        return None
    try:
        doc = json.loads(path.read_bytes())
    except (OSError, ValueError) as exc:  # ValueError covers bad JSON and bad UTF-8
        raise ValueError(f"{path}: unreadable manifest ({exc}); move it away to start over") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("settings"), dict):
        raise ValueError(f"{path}: not a graspstate dataset manifest (no 'settings' mapping)")
    return doc


def manifest_problems(root: Path, doc: dict[str, Any], case_dirs: Iterable[Path],
                      frame_sizes: dict[Path, tuple[int, int] | None]) -> list[tuple[Path, str]]:
    """(path, problem) for each disagreement between the manifest and what is on disk."""
    path = root / MANIFEST_JSON
    problems: list[tuple[Path, str]] = []
    settings = doc["settings"]
    stored = doc.get("config_hash")
    if stored is not None and stored != config_hash(settings):
        problems.append((path, "config_hash does not match its settings: the manifest was edited or mixed"))
    listed = {(r.get("object"), r.get("case")) for r in doc.get("trials", []) if isinstance(r, dict)}
    on_disk = {(c.parent.name, c.name): c for c in case_dirs}
    for obj, case in sorted(listed - set(on_disk), key=str):
        problems.append((root / str(obj) / str(case), "listed in manifest.json but missing on disk"))
    for key in sorted(set(on_disk) - listed):
        problems.append((on_disk[key], "case folder not listed in manifest.json: written by another run "
                                       "or another config (the dataset is mixed)"))
    size = settings.get("image_size")
    if isinstance(size, int):
        for case, hw in sorted(frame_sizes.items()):
            if hw is not None and tuple(hw) != (size, size):
                problems.append((case, f"visual frames are {hw[1]}x{hw[0]} but manifest.json says image_size "
                                       f"{size}: the dataset mixes image sizes"))
    return problems
