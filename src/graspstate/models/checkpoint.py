"""Model checkpoints: weights as safetensors plus a ``config.json`` that rebuilds the model.

A checkpoint directory holds ``model.safetensors`` and ``config.json``. The JSON carries the
registry name and options (``model.config``); the safetensors header repeats them, so loading can
prove that the two files belong together. Loading validates the config with the family's
dataclass, rebuilds the model and requires the tensors to match it exactly (names and shapes).
Each file is written under a temporary name and renamed, so a crash never leaves a half file.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors import safe_open
from safetensors.torch import load_file, save_file

from graspstate import atomic
from graspstate.models.base import GraspStateModel
from graspstate.models.registry import create_model, model_class

WEIGHTS_FILE = "model.safetensors"
CONFIG_FILE = "config.json"
FORMAT = "graspstate-model"
FORMAT_VERSION = 1


def save_model(model: GraspStateModel, directory: str | Path, metadata: dict[str, Any] | None = None) -> Path:
    """Write ``model`` to ``directory`` (created if needed); ``metadata`` is stored in config.json."""
    if not isinstance(model, GraspStateModel):
        raise TypeError(f"save_model needs a registered graspstate model, received {type(model).__name__}")
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    config = model.config
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    document = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "model": config,
        "num_parameters": sum(p.numel() for p in model.parameters()),
        "metadata": metadata or {},
    }
    header = {"format": FORMAT, "model": json.dumps(config, sort_keys=True)}
    atomic.write_file(directory / WEIGHTS_FILE, lambda tmp: save_file(tensors, str(tmp), metadata=header))
    atomic.write_file(directory / CONFIG_FILE, lambda tmp: tmp.write_text(json.dumps(document, indent=2, sort_keys=True) + "\n"))
    return directory


def read_config(directory: str | Path) -> dict[str, Any]:
    """The checked ``config.json`` document of a checkpoint (format, model options, metadata)."""
    path = Path(directory) / CONFIG_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: checkpoint config not found (expected {CONFIG_FILE} beside {WEIGHTS_FILE})")
    try:
        document = json.loads(path.read_bytes())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(document, dict) or document.get("format") != FORMAT:
        raise ValueError(f"{path}: 'format' must be {FORMAT!r}; this is not a graspstate model checkpoint")
    if document.get("format_version") != FORMAT_VERSION:
        raise ValueError(f"{path}: format_version {document.get('format_version')!r} is not supported (expected {FORMAT_VERSION})")
    config = document.get("model")
    if not isinstance(config, dict) or not isinstance(config.get("name"), str):
        raise ValueError(f"{path}: 'model' must be a mapping with a 'name' key and the model's options")
    model_class(config["name"])  # unknown names fail here, naming the registered ones
    if "seq_len" in config and "length" not in config:  # written before the window length had one name
        config["length"] = config.pop("seq_len")
    return document


def load_model(directory: str | Path, device: torch.device | str = "cpu") -> GraspStateModel:
    """Rebuild the model of a checkpoint, load its weights and return it in eval mode."""
    directory = Path(directory)
    document = read_config(directory)
    config = dict(document["model"])
    weights_path = directory / WEIGHTS_FILE
    if not weights_path.is_file():
        raise FileNotFoundError(f"{weights_path}: checkpoint weights not found")
    name = config.pop("name")
    config = _upgrade_config(name, config)
    try:
        with torch.device("meta"):  # validates the options; shapes to check, without allocating weights
            skeleton = create_model(name, **config)
    except ValueError as exc:
        raise ValueError(f"{directory / CONFIG_FILE}: {exc}") from None
    try:
        with safe_open(str(weights_path), framework="pt") as handle:
            header = handle.metadata() or {}
        tensors = load_file(str(weights_path), device="cpu")
    except Exception as exc:  # safetensors' own error type: truncated, empty or foreign files
        raise ValueError(f"{weights_path}: not a readable safetensors file ({exc}); "
                         f"it is {weights_path.stat().st_size} bytes, truncated or not written by graspstate") from None
    if header.get("model") is not None and json.loads(header["model"]) != document["model"]:
        raise ValueError(
            f"{directory}: {CONFIG_FILE} does not match the config stored in {WEIGHTS_FILE} "
            f"({document['model']} vs {header['model']}); the two files come from different saves"
        )
    _check_tensors(skeleton.state_dict(), tensors, weights_path)
    bad = [k for k, t in tensors.items() if t.is_floating_point() and not bool(torch.isfinite(t).all())]
    if bad:
        raise ValueError(f"{weights_path}: {len(bad)} weight tensor(s) hold NaN or inf (e.g. {bad[0]}); "
                         "the run that wrote them diverged")
    model = create_model(name, **config)
    model.load_state_dict(tensors, strict=True)
    return model.to(device).eval()


# Options added after checkpoints were written, with the value that reproduces the saved network.
_ADDED_OPTIONS = {
    "c3d_vtfn": {"architecture": "table1", "tactile_fc": True},
    "late_fusion": {"architecture": "table1", "tactile_fc": True},
}


def _upgrade_config(name: str, config: dict[str, Any]) -> dict[str, Any]:
    """A config saved before an option existed gets the value it was built with, not today's default."""
    return {**_ADDED_OPTIONS.get(name, {}), **config} if "architecture" not in config else config


def _check_tensors(expected: dict[str, torch.Tensor], found: dict[str, torch.Tensor], path: Path) -> None:
    missing = sorted(set(expected) - set(found))
    unexpected = sorted(set(found) - set(expected))
    wrong = [
        f"{k}: expected {list(expected[k].shape)}, found {list(found[k].shape)}"
        for k in sorted(set(expected) & set(found))
        if expected[k].shape != found[k].shape
    ]
    if missing or unexpected or wrong:
        parts = []
        if missing:
            parts.append(f"missing tensors {missing[:5]}{' ...' if len(missing) > 5 else ''}")
        if unexpected:
            parts.append(f"unexpected tensors {unexpected[:5]}{' ...' if len(unexpected) > 5 else ''}")
        if wrong:
            parts.append("shape mismatches " + "; ".join(wrong[:5]))
        raise ValueError(f"{path}: weights do not fit the model in {CONFIG_FILE}: " + ", ".join(parts))
