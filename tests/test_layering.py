"""The package's floors import only downwards (docs/ARCHITECTURE.md); checked on the source text."""

from __future__ import annotations

import ast
from pathlib import Path

import graspstate

PACKAGE = Path(graspstate.__file__).parent

# module or sub-package -> graspstate modules it must never import (directly, at any depth in the file)
FORBIDDEN = {
    "domain": {"*"},
    "config": {"*"},
    "data": {"models", "training", "sim", "control", "hardware", "app", "runs"},
    "models": {"data", "training", "sim", "control", "hardware", "app", "runs"},
    "runs": {"training", "sim", "control", "hardware", "app"},
    "sim": {"models", "training", "control", "hardware", "app", "runs"},
    "training": {"sim", "control", "hardware", "app"},
    "control": {"training", "hardware", "app"},
    "hardware": {"control", "training", "sim", "app", "models", "rig"},
    "rig": {"training", "app"},  # the live rig: above hardware, control and sim
}


def _imports(path: Path) -> set[str]:
    """First component below ``graspstate`` of every ``graspstate.*`` import in ``path``."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        names = [a.name for a in node.names] if isinstance(node, ast.Import) else (
            [node.module] if isinstance(node, ast.ImportFrom) and node.module and node.level == 0 else [])
        for name in names:
            parts = name.split(".")
            if parts[0] == "graspstate" and len(parts) > 1:
                found.add(parts[1])
    return found


def test_every_floor_imports_only_downwards():
    bad = []
    for floor, forbidden in FORBIDDEN.items():
        files = [PACKAGE / f"{floor}.py"] if (PACKAGE / f"{floor}.py").is_file() else sorted((PACKAGE / floor).rglob("*.py"))
        assert files, floor
        for path in files:
            own = {floor}
            hits = _imports(path) - own
            hits = hits if "*" in forbidden else hits & forbidden
            bad += [f"{path.relative_to(PACKAGE)} imports graspstate.{h}" for h in sorted(hits)]
    assert not bad, "\n".join(bad)
