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

from dataclasses import dataclass, fields
from typing import Any

import yaml

from graspstate.config import Config, ConfigError, option
from graspstate.data.dataset import VisualAugment
from graspstate.data.normalize import TACTILE_NORMS
from graspstate.data.windows import INTERVAL_MODES, START_OFFSET_PRESETS, WindowSpec

__all__ = ["PRESETS", "ConfigError", "TrainConfig"]

PRESETS: dict[str, dict[str, Any]] = {
    "paper": {"lr": 1e-7, "batch_size": 8, "optimizer": "adam", "init": "xavier", "patience": 5,
              "length": 5, "interval": 1, "interval_mode": "window-step", "image_size": 112,
              "start_offset": "reference"},
    "default": {"lr": 1e-4, "batch_size": 8, "optimizer": "adam", "init": "xavier", "patience": 5,
                "length": 5, "interval": 1, "interval_mode": "window-step", "image_size": 112,
                "start_offset": 0},
}


def _preset(name: str) -> str:
    """The shown default of a preset-filled field."""
    return f"the preset's, {PRESETS['default'][name]!r}" if PRESETS["paper"][name] == PRESETS["default"][name] else \
        f"the preset's: default {PRESETS['default'][name]!r}, paper {PRESETS['paper'][name]!r}"


@dataclass
class TrainConfig(Config):
    """Everything that decides a training run; saved as ``config.yaml`` in the run folder.

    Fields left ``None`` take the value of ``preset`` on construction, so
    ``TrainConfig(preset="paper")`` is the paper's setup and explicit values still win.
    """

    model: str = option("c3d_vtfn", "registered model name (see 'graspstate models')")
    model_config: dict[str, Any] = option(default_factory=dict, help="options of the model family (YAML mapping)")
    data: str | None = option(None, "dataset root in the GSA layout")
    preset: str = option("default", "paper: the paper's values verbatim (Adam lr 1e-7, batch 8, the reference's "
                         "per-object start offsets); default: lr 1e-4, no offset", choices=tuple(PRESETS))
    # windows and images (the paper's Tables II-IV vary these)
    length: int | None = option(None, "visual frames per window m; the tactile window has 2m", min=1)
    interval: int | None = option(None, "the interval of the paper's Table III (see interval_mode)", min=1)
    interval_mode: str | None = option(
        None, "what interval steps: window-step (window starts, frames consecutive: the reference's reading) or "
        "frame-step (frames inside a window); see data.windows", choices=INTERVAL_MODES)
    image_size: int | None = option(None, "side of the square model input, in pixels (frames are resized to it)", min=1)
    reference_frame: bool = option(False, "beyond the paper: each window's visual input starts with the case's frame "
                                   "at the start offset (the lift start), m + 1 frames (data.windows)")
    start_offset: int | str | dict[str, int] | None = option(
        None, "visual frames skipped at the start of every case: an integer, {object: frames} (missing objects 0), "
        f"or one of {', '.join(sorted(START_OFFSET_PRESETS))} (the reference loader's per-object offsets)", min=0)
    # split: test objects held out; validation drawn from the training objects
    test_objects: list[str] | None = option(None, "objects held out for test (default: drawn by split_seed)")
    test_count: int = option(3, "test objects drawn when test_objects is not given", min=1)
    val_count: int = option(2, "validation objects drawn from the training objects", min=0)
    split_seed: int = option(0, "seed of the object split", min=0)
    cache_dir: str | None = option(None, "packed uint8 frame cache (decode each case once)")
    data_fraction: float = option(1.0, "fraction of each split's windows used (stratified by class)", gt=0, max=1)
    augment: dict[str, float] | None = option(
        None, "training-time visual jitter: VisualAugment fields, {} or true for its defaults; null or false: off")
    tactile_redraw: float = option(
        0.0, "share of training windows whose tactile frames are encoded again from the case's true taxel forces "
        "by a freshly drawn simulated pad (generated datasets only; sim.sensors.PadRedraw, docs/training.md)", min=0, max=1)
    tactile_norm: str = option("global", "tactile input normalisation: global (the training split's per-axis "
                               "mean/std) or window (each window divided by its own load level; "
                               "docs/training.md)", choices=TACTILE_NORMS)
    # optimisation
    epochs: int = option(30, "maximum number of epochs", min=1)
    batch_size: int | None = option(None, "windows per batch", min=1)
    lr: float | None = option(None, "Adam learning rate", gt=0)
    weight_decay: float = option(0.0, "Adam weight decay", min=0)
    optimizer: str | None = option(None, "optimizer", choices=("adam",))
    init: str | None = option(None, "xavier: Xavier-uniform weights, zero biases; model: the family's own",
                              choices=("xavier", "model"))
    patience: int | None = option(None, "epochs without a better validation F1 before stopping (0: never)", min=0)
    seed: int = option(0, "seed of initialisation, shuffling and dropout", min=0)
    device: str = option("auto", "where to train", choices=("auto", "cpu", "cuda"))
    amp: bool = option(True, "mixed precision on CUDA")
    num_workers: int = option(0, "data-loader worker processes", min=0)
    checkpoint_every_steps: int = option(0, "also write 'last' every N optimizer steps (0: once per epoch)", min=0)
    tensorboard: bool = option(True, "TensorBoard event files in <run>/tensorboard (per-epoch scalars)")

    # the CLI shows these fields' defaults as the preset's
    preset_defaults = {name: _preset(name) for name in PRESETS["default"]}

    def __post_init__(self) -> None:
        for key, value in PRESETS.get(self.preset, {}).items():
            if getattr(self, key) is None:
                setattr(self, key, value)
        if isinstance(self.augment, bool):
            self.augment = {} if self.augment else None
        super().__post_init__()
        self.lr = float(self.lr)

    def validate(self) -> None:
        if isinstance(self.start_offset, str) and self.start_offset not in START_OFFSET_PRESETS:
            raise ConfigError(f"start_offset: unknown preset {self.start_offset!r}; expected an integer >= 0, a mapping "
                              f"of object name to one, or one of {', '.join(sorted(START_OFFSET_PRESETS))}")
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
        """The :class:`~graspstate.data.windows.WindowSpec` of ``length``, ``interval``, ``interval_mode``,
        ``reference_frame``."""
        return WindowSpec(self.length, self.interval, self.interval_mode, self.reference_frame)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)
