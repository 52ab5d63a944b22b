"""graspstate.training: train / evaluate / sweep (the paper's Tables II-V) and the shared metrics."""

from graspstate.training.config import ConfigError, TrainConfig

__all__ = ["ConfigError", "TrainConfig"]
