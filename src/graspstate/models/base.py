"""The contract every model family shares: the common config, its checks and the base module.

Every model maps ``visual [N, 3, m, H, W]`` and ``tactile [N, 3, 2m, 4, 4]`` to logits ``[N, C]``.
The shared base class owns that contract (shape checks, modality handling, ``model.config``) so
that each family only writes its branches.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Sequence

import torch
from torch import nn

from graspstate.config import Config, ConfigError, option
from graspstate.domain import INPUT_CHANNELS, MODALITIES, TACTILE_PER_VISUAL, TAXEL_GRID


@dataclass
class ModelConfig(Config):
    """Options every model family accepts; families subclass it to add their own.

    ``modality`` picks the inputs used, ``length`` is the number of visual frames ``m`` (the
    tactile window has ``2m``), ``image_size`` the side of the square model input.
    """

    modality: str = option("fusion", "inputs used: fusion (both), visual or tactile", choices=MODALITIES)
    length: int = option(5, "visual frames per window m; the tactile window has 2m", min=1)
    image_size: int = option(112, "side of the square visual input, in pixels", min=1)
    num_classes: int = option(3, "output classes", min=2)
    reference_frame: bool = option(False, "the visual input starts with the case's reference frame (the view at "
                                   "the lift start): m + 1 frames (data.windows)")

    # Families narrow these; checked on construction so a bad config fails before any allocation.
    supported_modalities: ClassVar[tuple[str, ...]] = MODALITIES
    min_image_size: ClassVar[int] = 1
    key_noun: ClassVar[str] = "option"

    def validate(self) -> None:
        if self.modality not in self.supported_modalities:
            raise ConfigError(f"{type(self).__name__}.modality: expected one of {list(self.supported_modalities)}, "
                              f"got {self.modality!r}")
        if self.image_size < self.min_image_size:
            raise ConfigError(f"{type(self).__name__}.image_size: expected an integer >= {self.min_image_size}, "
                              f"got {self.image_size!r}")

    @property
    def uses_visual(self) -> bool:
        return self.modality in ("fusion", "visual")

    @property
    def uses_tactile(self) -> bool:
        return self.modality in ("fusion", "tactile")

    @property
    def visual_len(self) -> int:
        """Visual frames of the input: ``m``, plus the reference frame when set."""
        return self.length + int(self.reference_frame)

    @property
    def tactile_len(self) -> int:
        return TACTILE_PER_VISUAL * self.length


def _shape_text(shape: Sequence[int | str]) -> str:
    return "[" + ", ".join(str(s) for s in shape) + "]"


class GraspStateModel(nn.Module):
    """Base of every registered model: checks inputs, drops the unused modality, then ``_logits``."""

    name: ClassVar[str] = ""  # set by the registry
    config_class: ClassVar[type[ModelConfig]] = ModelConfig

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if not isinstance(cfg, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, received {type(cfg).__name__}")
        self.cfg = cfg

    @property
    def config(self) -> dict[str, Any]:
        """JSON-able; ``create_model(**model.config)`` rebuilds this model."""
        return {"name": self.name, **self.cfg.to_dict()}

    def visual_shape(self) -> tuple[int, int, int, int]:
        """Per-sample visual shape (channels, frames, height, width)."""
        size = self.cfg.image_size
        return (INPUT_CHANNELS, self.cfg.visual_len, size, size)

    def tactile_shape(self) -> tuple[int, int, int, int]:
        """Per-sample tactile shape (axes, frames, rows, columns)."""
        return (INPUT_CHANNELS, self.cfg.tactile_len, *TAXEL_GRID)

    def example_inputs(
        self, batch_size: int = 1, device: torch.device | str | None = None, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Random inputs of the right shapes (None for an unused modality), for profiling and export."""
        device = device if device is not None else _module_device(self)

        def draw(shape: tuple[int, ...]) -> torch.Tensor:
            if torch.device(device).type == "meta":
                return torch.empty((batch_size, *shape), device=device)
            return torch.randn((batch_size, *shape), generator=generator).to(device)

        visual = draw(self.visual_shape()) if self.cfg.uses_visual else None
        tactile = draw(self.tactile_shape()) if self.cfg.uses_tactile else None
        return visual, tactile

    def _check(self, which: str, x: torch.Tensor | None, shape: tuple[int, ...]) -> torch.Tensor:
        expected = _shape_text(("N", *shape))
        if x is None:
            raise ValueError(
                f"{self.name} ({self.cfg.modality}): {which} input is required; expected shape {expected}, received None"
            )
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{self.name}: {which} input must be a torch.Tensor of shape {expected}, received {type(x).__name__}")
        if x.dim() != len(shape) + 1 or tuple(x.shape[1:]) != shape:
            raise ValueError(f"{self.name}: {which} input: expected shape {expected}, received {_shape_text(x.shape)}")
        if not x.is_floating_point():
            raise ValueError(f"{self.name}: {which} input: expected a floating-point tensor, received {x.dtype}")
        return x

    def forward(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        visual = self._check("visual", visual, self.visual_shape()) if self.cfg.uses_visual else None
        tactile = self._check("tactile", tactile, self.tactile_shape()) if self.cfg.uses_tactile else None
        if visual is not None and tactile is not None and visual.shape[0] != tactile.shape[0]:
            raise ValueError(
                f"{self.name}: batch sizes differ: visual has {visual.shape[0]} samples, tactile has {tactile.shape[0]}"
            )
        return self._logits(visual, tactile)

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        raise NotImplementedError


def _module_device(module: nn.Module) -> torch.device:
    for tensor in module.parameters():
        return tensor.device
    return torch.device("cpu")


def check_probability(cfg: ModelConfig, field: str, allow_one: bool = False) -> None:
    """``cfg.<field>`` must be a probability in [0, 1) (or [0, 1] with ``allow_one``)."""
    value = getattr(cfg, field)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not (0.0 <= value and (value <= 1.0 if allow_one else value < 1.0)):
        interval = "[0, 1]" if allow_one else "[0, 1)"
        raise ValueError(f"{type(cfg).__name__}.{field}: expected a probability in {interval}, received {value!r}")


def check_positive_int(cfg: ModelConfig, field: str) -> None:
    """``cfg.<field>`` must be an integer >= 1."""
    value = getattr(cfg, field)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{type(cfg).__name__}.{field}: expected a positive integer, received {value!r}")
