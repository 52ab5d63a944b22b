"""Training configuration: one validated dataclass, loadable from YAML, with named presets.

Two presets exist because the paper's own learning rate is impractical:

- ``paper`` — the paper's values verbatim: Adam, learning rate 1e-7, batch 8, Xavier init,
  cross-entropy, 5-frame windows at interval 1 (the reference's reading: window starts stepped),
  112x112 images, and the reference loader's per-object start offsets (``start_offset:
  reference``, 4-10 frames; see ``data.windows.REFERENCE_START_OFFSETS``).
- ``default`` — the same except learning rate 1e-4 (what the public re-run of the reference code
  needed to learn at all) and no start offset.

Both stop early after ``patience`` (5) epochs without a better validation F1 (the paper does not
say when it stopped; the re-run overfitted from epoch ~7).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

import yaml

from graspstate.data.dataset import VisualAugment
from graspstate.data.windows import INTERVAL_MODES, START_OFFSET_PRESETS, WindowSpec


class ConfigError(ValueError):
    """A configuration value or key is wrong; the message names it and what was expected."""


PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"lr": 1e-7, "batch_size": 8, "optimizer": "adam", "init": "xavier", "patience": 5,
              "length": 5, "interval": 1, "interval_mode": "window-step", "image_size": 112,
              "start_offset": "reference"},
    "default": {"lr": 1e-4, "batch_size": 8, "optimizer": "adam", "init": "xavier", "patience": 5,
                "length": 5, "interval": 1, "interval_mode": "window-step", "image_size": 112,
                "start_offset": 0},
}

_DEVICES = ("auto", "cpu", "cuda")
_INITS = ("xavier", "model")
_OPTIMIZERS = ("adam",)


@dataclass
class TrainConfig:
    """Everything that decides a training run; saved as ``config.yaml`` in the run folder.

    Fields left ``None`` take the value of ``preset`` on construction, so
    ``TrainConfig(preset="paper")`` is the paper's setup and explicit values still win.
    """

    model: str = "c3d_vtfn"
    model_config: dict[str, Any] = field(default_factory=dict)
    data: str | None = None
    preset: str = "default"
    # windows and images (the paper's Tables II-IV vary these)
    length: int | None = None  # None: the preset's value (5)
    interval: int | None = None  # (1)
    # what the interval steps: "window-step" (window starts, frames consecutive: the reference's
    # reading) or "frame-step" (frames inside a window); see data.windows
    interval_mode: str | None = None  # ("window-step")
    image_size: int | None = None  # (112)
    # visual frames skipped at the start of every case (int, {object: frames} with missing objects
    # at 0, or "reference": the reference loader's per-object offsets, which skip the approach);
    # simulated data can skip to the lift. None: the preset's (paper "reference", default 0)
    start_offset: int | str | dict[str, int] | None = None
    # split: test objects held out; validation drawn from the training objects
    test_objects: list[str] | None = None
    test_count: int = 3
    val_count: int = 2
    split_seed: int = 0
    cache_dir: str | None = None
    data_fraction: float = 1.0
    # training-time visual jitter (data.dataset.VisualAugment fields; {} or true: its defaults;
    # None or false: off). Never applied to validation or test windows.
    augment: dict[str, float] | None = None
    # optimisation
    epochs: int = 30
    batch_size: int | None = None  # (8)
    lr: float | None = None  # (paper 1e-7, default 1e-4)
    weight_decay: float = 0.0
    optimizer: str | None = None  # (adam)
    init: str | None = None  # (xavier)
    patience: int | None = None  # (5; 0 disables early stopping)
    seed: int = 0
    device: str = "auto"
    amp: bool = True
    num_workers: int = 0
    checkpoint_every_steps: int = 0
    tensorboard: bool = True  # event files in <run>/tensorboard (per-epoch scalars)

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ConfigError(f"preset: unknown preset {self.preset!r}; valid presets: {', '.join(PRESETS)}")
        for key, value in PRESETS[self.preset].items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if not isinstance(self.model, str) or not self.model:
            raise ConfigError(f"model: expected a model name, got {self.model!r}")
        if not isinstance(self.model_config, dict):
            raise ConfigError(f"model_config: expected a mapping, got {type(self.model_config).__name__}")
        for name in ("length", "interval", "image_size", "epochs", "batch_size", "test_count"):
            self._check_int(name, minimum=1)
        for name in ("patience", "num_workers", "checkpoint_every_steps", "seed", "split_seed", "val_count"):
            self._check_int(name, minimum=0)
        self._check_start_offset()
        if not (isinstance(self.lr, (int, float)) and self.lr > 0):
            raise ConfigError(f"lr: expected a positive number, got {self.lr!r}")
        self.lr = float(self.lr)
        if not (isinstance(self.weight_decay, (int, float)) and self.weight_decay >= 0):
            raise ConfigError(f"weight_decay: expected a number >= 0, got {self.weight_decay!r}")
        if not (isinstance(self.data_fraction, (int, float)) and 0.0 < self.data_fraction <= 1.0):
            raise ConfigError(f"data_fraction: expected a number in (0, 1], got {self.data_fraction!r}")
        self._check_choice("device", _DEVICES)
        self._check_choice("init", _INITS)
        self._check_choice("optimizer", _OPTIMIZERS)
        self._check_choice("interval_mode", INTERVAL_MODES)
        if self.test_objects is not None:
            value = self.test_objects
            if isinstance(value, str) or not all(isinstance(v, str) for v in value):
                raise ConfigError(f"test_objects: expected a list of object names, got {value!r}")
            self.test_objects = list(value)
        for name in ("amp", "tensorboard"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if isinstance(self.augment, bool):
            self.augment = {} if self.augment else None
        if self.augment is not None:
            if not isinstance(self.augment, dict):
                raise ConfigError(f"augment: expected a mapping of VisualAugment fields, true/false or null, "
                                  f"got {self.augment!r}")
            self.augment = dict(self.augment)
            self.visual_augment()

    def visual_augment(self):
        """The :class:`~graspstate.data.dataset.VisualAugment` of ``augment`` (None when off)."""
        if self.augment is None:
            return None
        valid = [f.name for f in fields(VisualAugment)]
        unknown = [k for k in self.augment if k not in valid]
        if unknown:
            raise ConfigError(f"augment: unknown key(s) {unknown}; valid keys: {', '.join(valid)}")
        try:
            return VisualAugment(**self.augment)
        except ValueError as err:
            raise ConfigError(f"augment: {err}") from None

    def window_spec(self) -> WindowSpec:
        """The :class:`~graspstate.data.windows.WindowSpec` of ``length``, ``interval``, ``interval_mode``."""
        return WindowSpec(self.length, self.interval, self.interval_mode)

    def _check_start_offset(self) -> None:
        value = self.start_offset
        if isinstance(value, str):
            if value not in START_OFFSET_PRESETS:
                raise ConfigError(f"start_offset: unknown preset {value!r}; expected an integer >= 0, a mapping of "
                                  f"object name to one, or one of {', '.join(sorted(START_OFFSET_PRESETS))}")
            return
        values = value.values() if isinstance(value, dict) else [value]
        if not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0 for v in values) or (
                isinstance(value, dict) and not all(isinstance(k, str) for k in value)):
            raise ConfigError(f"start_offset: expected an integer >= 0 or a mapping of object name to one, "
                              f"got {value!r}")
        if isinstance(value, dict):
            self.start_offset = dict(value)

    def _check_int(self, name: str, minimum: int) -> None:
        value = getattr(self, name)
        if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
            raise ConfigError(f"{name}: expected an integer >= {minimum}, got {value!r}")

    def _check_choice(self, name: str, choices: tuple[str, ...]) -> None:
        if getattr(self, name) not in choices:
            raise ConfigError(f"{name}: expected one of {', '.join(choices)}, got {getattr(self, name)!r}")

    # ----------------------------------------------------------------- construction helpers

    @classmethod
    def valid_keys(cls) -> list[str]:
        return [f.name for f in fields(cls)]

    @classmethod
    def from_dict(cls, values: Mapping[str, Any], source: str = "config") -> "TrainConfig":
        """``values`` over the preset's; an unknown key is an error naming the valid ones."""
        unknown = [k for k in values if k not in cls.valid_keys()]
        if unknown:
            raise ConfigError(
                f"{source}: unknown key {unknown[0]!r}"
                + (f" (and {', '.join(map(repr, unknown[1:]))})" if len(unknown) > 1 else "")
                + f"; valid keys: {', '.join(cls.valid_keys())}"
            )
        try:
            return cls(**dict(values))
        except ConfigError as err:
            raise ConfigError(f"{source}: {err}") from None

    @classmethod
    def from_yaml(cls, path: str | Path, **overrides: Any) -> "TrainConfig":
        """Read a YAML mapping; ``overrides`` (e.g. from the command line) win over the file."""
        path = Path(path)
        try:
            loaded = yaml.safe_load(path.read_text()) or {}
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: not valid YAML: {err}") from err
        if not isinstance(loaded, dict):
            raise ConfigError(f"{path}: expected a mapping of config keys, got {type(loaded).__name__}")
        return cls.from_dict({**loaded, **overrides}, source=str(path))

    def replace(self, **changes: Any) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)
