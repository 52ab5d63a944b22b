"""CNN + LSTM baseline in the style of Li et al. 2018 (slip detection from vision and touch).

Li et al. encode each camera frame and each tactile frame with a 2D CNN, concatenate the two
feature vectors per time step and let an LSTM decide from the sequence. Here: a small 2D CNN per
visual frame (no pretrained weights are assumed to be available), a 2D CNN per 4x4 tactile frame,
the two tactile frames that fall inside one camera period concatenated with that camera frame's
feature, a one-layer LSTM over the m steps and a linear classifier on its last hidden state.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import torch
from torch import nn

from graspstate.domain import INPUT_CHANNELS, TACTILE_PER_VISUAL, TAXELS
from graspstate.models.base import GraspStateModel, ModelConfig, check_positive_int, check_probability
from graspstate.config import ConfigError
from graspstate.models.blocks import xavier_init
from graspstate.models.registry import register_model


@dataclass
class CNNLSTMConfig(ModelConfig):
    """``hidden_size``: LSTM width; ``dropout`` before the classifier."""

    hidden_size: int = 128
    dropout: float = 0.5
    min_image_size = 8

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability(self, "dropout")
        check_positive_int(self, "hidden_size")
        if self.reference_frame and self.uses_visual:
            # each LSTM step pairs one camera frame with two tactile frames: a reference frame has no pair
            raise ConfigError("cnn_lstm: reference_frame is not supported with the camera (one step per frame pair)")


def _conv2d_block(widths: list[int], pool: bool) -> nn.Sequential:
    layers: OrderedDict[str, nn.Module] = OrderedDict()
    for i in range(len(widths) - 1):
        layers[f"conv{i}"] = nn.Conv2d(widths[i], widths[i + 1], 3, padding=1)
        layers[f"bn{i}"] = nn.BatchNorm2d(widths[i + 1])
        layers[f"relu{i}"] = nn.ReLU(inplace=True)
        if pool:
            layers[f"pool{i}"] = nn.MaxPool2d(2, ceil_mode=True)
    return nn.Sequential(layers)


class FrameCNN(nn.Module):
    """Per-frame visual encoder: strided stem, three conv/pool stages, global average -> 256-d."""

    out_features = 256

    def __init__(self) -> None:
        super().__init__()
        self.stem = nn.Sequential(
            nn.Conv2d(INPUT_CHANNELS, 32, 5, stride=2, padding=2), nn.BatchNorm2d(32), nn.ReLU(inplace=True)
        )
        self.body = _conv2d_block([32, 64, 128, self.out_features], pool=True)

    def forward(self, frames: torch.Tensor) -> torch.Tensor:  # [B, 3, H, W] -> [B, 256]
        return self.body(self.stem(frames)).mean(dim=(2, 3))


class TaxelCNN(nn.Module):
    """Per-frame tactile encoder: two 3x3 convs over the 4x4 pad, flatten, FC -> 64-d."""

    out_features = 64

    def __init__(self) -> None:
        super().__init__()
        self.body = _conv2d_block([INPUT_CHANNELS, 16, 32], pool=False)
        self.fc = nn.Sequential(nn.Linear(32 * TAXELS, self.out_features), nn.ReLU(inplace=True))

    def forward(self, frames: torch.Tensor) -> torch.Tensor:  # [B, 3, 4, 4] -> [B, 64]
        return self.fc(self.body(frames).flatten(1))


def _per_frame(encoder: nn.Module, clip: torch.Tensor) -> torch.Tensor:
    """Apply a 2D encoder to every frame of ``[N, C, T, H, W]``, giving ``[N, T, F]``."""
    n, c, t, h, w = clip.shape
    frames = clip.permute(0, 2, 1, 3, 4).reshape(n * t, c, h, w)
    return encoder(frames).reshape(n, t, -1)


@register_model("cnn_lstm")
class CNNLSTM(GraspStateModel):
    """Per-frame CNNs, per-step fusion, LSTM, linear classifier."""

    config_class = CNNLSTMConfig

    def __init__(self, cfg: CNNLSTMConfig) -> None:
        super().__init__(cfg)
        self.visual = FrameCNN() if cfg.uses_visual else None
        self.tactile = TaxelCNN() if cfg.uses_tactile else None
        step = FrameCNN.out_features * cfg.uses_visual + TACTILE_PER_VISUAL * TaxelCNN.out_features * cfg.uses_tactile
        self.lstm = nn.LSTM(step, cfg.hidden_size, batch_first=True)
        self.dropout = nn.Dropout(cfg.dropout)
        self.classifier = nn.Linear(cfg.hidden_size, cfg.num_classes)
        xavier_init(self)

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        steps = []
        if self.visual is not None:
            steps.append(_per_frame(self.visual, visual))  # [N, m, 256]
        if self.tactile is not None:
            per_frame = _per_frame(self.tactile, tactile)  # [N, 2m, 64]
            steps.append(per_frame.reshape(per_frame.shape[0], self.cfg.length, -1))  # pairs -> [N, m, 128]
        sequence = steps[0] if len(steps) == 1 else torch.cat(steps, dim=2)
        _, (hidden, _) = self.lstm(sequence)
        return self.classifier(self.dropout(hidden[-1]))
