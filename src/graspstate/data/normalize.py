"""Per-channel normalisation statistics computed on the training split.

The reference normalises both modalities with ImageNet statistics, tactile included; the tactile
channels (x, y, z of the XELA pad) have nothing in common with photographs, so both modalities
get their own per-channel mean/std measured on the training objects. Values are in [0, 1] units
(pixel / 255), as the tensors are before normalisation.
"""

from __future__ import annotations

import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Iterable

import numpy as np

from graspstate.data.jsonio import read_json_object, write_json

MIN_STD = 1.0 / 255.0  # a constant channel (e.g. an unused taxel axis) is not blown up by 1/0
# tactile normalisation: "global" = the training split's per-channel mean/std; "window" = every
# axis of a window divided by the window's mean x (its load level) plus WINDOW_LEVEL_FLOOR, so a
# model sees the pattern (spread over the pad, y/x and z/x, the course over time) and not the
# level, which differs between objects and pads. Both live in the run's stats.json, so training,
# evaluation (simulated or real) and the streaming assessor apply the same one.
TACTILE_NORMS = ("global", "window")
WINDOW_LEVEL_FLOOR = 0.02  # ~5 counts: a window with no contact is not blown up


@dataclass(frozen=True)
class ChannelStats:
    """Mean and std per RGB (visual) and x, y, z (tactile) channel, in [0, 1] units."""

    visual_mean: tuple[float, float, float]
    visual_std: tuple[float, float, float]
    tactile_mean: tuple[float, float, float]
    tactile_std: tuple[float, float, float]
    tactile_norm: str = "global"

    def __post_init__(self) -> None:
        if self.tactile_norm not in TACTILE_NORMS:
            raise ValueError(f"ChannelStats.tactile_norm: expected one of {TACTILE_NORMS}, got {self.tactile_norm!r}")
        for name in ("visual_mean", "visual_std", "tactile_mean", "tactile_std"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"ChannelStats.{name} must be 3 finite numbers, got {getattr(self, name)!r}")
            if name.endswith("std") and min(value) <= 0:
                raise ValueError(f"ChannelStats.{name} must be > 0, got {value}")
            object.__setattr__(self, name, value)

    @classmethod
    def identity(cls) -> "ChannelStats":
        """No-op statistics (mean 0, std 1): tensors stay in [0, 1]."""
        return cls((0.0,) * 3, (1.0,) * 3, (0.0,) * 3, (1.0,) * 3)

    def affine(self, modality: str) -> tuple[np.ndarray, np.ndarray]:
        """``(scale, bias)`` per channel so that ``uint8 * scale + bias`` is the normalised value."""
        if modality not in ("visual", "tactile"):
            raise ValueError(f"modality must be 'visual' or 'tactile', got {modality!r}")
        mean = np.asarray(getattr(self, f"{modality}_mean"), dtype=np.float32)
        std = np.asarray(getattr(self, f"{modality}_std"), dtype=np.float32)
        return 1.0 / (255.0 * std), -mean / std

    def to_dict(self) -> dict:
        return {k: (v if isinstance(v, str) else list(v)) for k, v in asdict(self).items()}

    def tactile_window(self, frames: np.ndarray) -> np.ndarray:
        """Channel-first uint8 tactile window ``[3, k, 4, 4]`` -> float32 model input."""
        if self.tactile_norm == "window":
            x = frames.astype(np.float32) / 255.0
            return x / (x[0].mean() + WINDOW_LEVEL_FLOOR)
        scale, bias = self.affine("tactile")
        x = frames.astype(np.float32)
        return x * scale[:, None, None, None] + bias[:, None, None, None]

    @classmethod
    def from_dict(cls, data: dict, where: str = "stats") -> "ChannelStats":
        fields = ("visual_mean", "visual_std", "tactile_mean", "tactile_std")
        missing = [f for f in fields if f not in data]
        if missing:
            raise ValueError(f"{where}: missing field(s) {missing}")
        return cls(**{f: data[f] for f in fields}, tactile_norm=data.get("tactile_norm", "global"))

    def save(self, path: os.PathLike | str) -> Path:
        """Write as JSON (to a temporary name, then renamed), e.g. next to a checkpoint."""
        return write_json(path, self.to_dict())

    @classmethod
    def load(cls, path: os.PathLike | str) -> "ChannelStats":
        return cls.from_dict(read_json_object(path, "statistics"), str(path))


class StatsAccumulator:
    """Running per-channel sums over channel-first uint8 frames ``[3, ...]`` (float64, no overflow)."""

    def __init__(self) -> None:
        self._n = {"visual": 0, "tactile": 0}
        self._sum = {"visual": np.zeros(3), "tactile": np.zeros(3)}
        self._sq = {"visual": np.zeros(3), "tactile": np.zeros(3)}

    def add(self, modality: str, frames: np.ndarray) -> None:
        x = np.asarray(frames).reshape(3, -1).astype(np.float64) / 255.0
        self._n[modality] += x.shape[1]
        self._sum[modality] += x.sum(1)
        self._sq[modality] += np.square(x).sum(1)

    def _mean_std(self, modality: str) -> tuple[np.ndarray, np.ndarray]:
        n = self._n[modality]
        if n == 0:
            raise ValueError(f"no {modality} frames seen: cannot compute statistics")
        mean = self._sum[modality] / n
        var = np.maximum(self._sq[modality] / n - mean**2, 0.0)
        return mean, np.maximum(np.sqrt(var), MIN_STD)

    def result(self) -> ChannelStats:
        """The statistics; a tactile-only dataset (no camera frames) gets identity visual statistics."""
        vm, vs = self._mean_std("visual") if self._n["visual"] else (np.zeros(3), np.ones(3))
        tm, ts = self._mean_std("tactile")
        return ChannelStats(tuple(vm), tuple(vs), tuple(tm), tuple(ts))


def compute_stats(cases: Iterable[tuple[np.ndarray, np.ndarray]]) -> ChannelStats:
    """Statistics over channel-first ``(visual uint8[3,T,H,W], tactile uint8[3,N,4,4])`` pairs."""
    acc = StatsAccumulator()
    for visual, tactile in cases:
        acc.add("visual", visual)
        acc.add("tactile", tactile)
    return acc.result()
