"""Model registry: one name per family, built from keyword options (``create_model(**model.config)``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, TypeVar

import yaml

from graspstate.models.base import GraspStateModel, ModelConfig

_REGISTRY: dict[str, type[GraspStateModel]] = {}
M = TypeVar("M", bound=type[GraspStateModel])


def register_model(name: str) -> Callable[[M], M]:
    """Class decorator: make ``cls`` buildable as ``create_model(name, ...)``."""

    def wrap(cls: M) -> M:
        if name in _REGISTRY and _REGISTRY[name] is not cls:
            raise ValueError(f"model name {name!r} is already registered by {_REGISTRY[name].__name__}")
        cls.name = name
        _REGISTRY[name] = cls
        return cls

    return wrap


def list_models() -> list[str]:
    """Registered model names, sorted."""
    return sorted(_REGISTRY)


def model_class(name: str) -> type[GraspStateModel]:
    try:
        return _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown model {name!r}; expected one of {sorted(_REGISTRY)}") from None


def build_config(name: str, source: str | None = None, **options: Any) -> ModelConfig:
    """Validate ``options`` against the family's config dataclass without building the model."""
    return model_class(name).config_class.from_dict(options, source=source)


def create_model(name: str, **config: Any) -> GraspStateModel:
    """Build a registered model; unknown options and bad values raise ``ValueError``."""
    cls = model_class(name)
    return cls(cls.config_class.from_dict(config, source=f"create_model({name!r})"))


def create_model_from_yaml(path: str | Path) -> GraspStateModel:
    """Build from a YAML mapping with a ``name`` key and the family's options."""
    path = Path(path)
    values = yaml.safe_load(path.read_text()) or {}
    if not isinstance(values, dict) or "name" not in values:
        raise ValueError(f"{path}: expected a mapping with a 'name' key (one of {list_models()}) and model options")
    name = values.pop("name")
    cls = model_class(name)
    return cls(cls.config_class.from_dict(values, source=str(path)))
