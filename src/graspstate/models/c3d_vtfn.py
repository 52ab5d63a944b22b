"""C3D-VTFN, the paper's visual-tactile fusion network, layer for layer as its Table I.

Visual branch (C3D style): conv1 64 / pool1 (1,2,2) / conv2 128 / pool2 (2,2,2) / conv3a,b 256 /
pool3 (2,2,2) / conv4a,b 512 / pool4 (1,2,2) / conv5a,b 512 / pool5 (1,2,2) padded (0,1,1) so that
7x7 becomes 4x4 / fc1 (8192 -> 4096) / fc2 (4096 -> 4096). All convs 3x3x3, padding 1, ReLU.
Tactile branch: conv6 8 / pool6 (2,2,2) / conv7 16 / pool7 (2,2,2) / conv8 (3x1x1, padding
(1,0,0)) 32 / pool8 (2,1,1), then two FC layers to a 32-d feature. Classifier: fc3 (4096 + 32 ->
128), fc4 (128 -> classes). At 112x112 and 5 frames this is 78,532,483 parameters.

Choices where the paper is silent, taken from the C3D family:
- Dropout (default 0.5) after the ReLU of every hidden FC layer of the visual path and the
  classifier (fc1, fc2, fc3), as C3D does after fc6 and fc7; none in the 32-wide tactile FCs,
  where dropping half of 32 units would throttle the branch.
- The tactile FC layers are 32 -> 32 -> 32 (flattened conv8 feature -> 32 -> 32): the paper's
  "two FC layers to a 32-d feature", consistent with its 0.01 M tactile-only size.
- Xavier-uniform weights, zero biases (the paper names Xavier; C3D zero-initialises biases).
- Variants: fc1's input is the real flattened size of pool5's output, so other image sizes and
  sequence lengths change fc1 (see docs/models.md for why the paper's Table IV sizes differ). A
  pool whose temporal window is longer than the frames left pools only spatially, so m = 3 works.

Table I misprints conv4a/b's output as 14x14x1x256 (it is 512 channels) and conv8's as 1x1x3x32
(a 3x1x1 kernel with padding 1 keeps 2 frames); pool8 makes both 1x1x1x32, so nothing depends on it.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from graspstate.domain import INPUT_CHANNELS, TAXEL_GRID
from graspstate.models.base import GraspStateModel, ModelConfig, check_probability
from graspstate.models.blocks import Conv3dStack, mlp, xavier_init
from graspstate.models.conv import channels_last
from graspstate.models.registry import register_model

VISUAL_FEATURES = 4096
TACTILE_FEATURES = 32
HIDDEN = 128


@dataclass
class C3DVTFNConfig(ModelConfig):
    """C3D-VTFN options; ``dropout`` applies to fc1, fc2 and fc3."""

    dropout: float = 0.5
    min_image_size = 16  # class attribute (ClassVar in the base): five poolings need 16 pixels

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability(self, "dropout")


class VisualC3D(nn.Module):
    """Table I's visual branch: eight 3x3x3 convs, five pools, fc1, fc2 -> 4096-d feature."""

    def __init__(self, seq_len: int, image_size: int, dropout: float) -> None:
        super().__init__()
        stack = Conv3dStack((INPUT_CHANNELS, seq_len, image_size, image_size), source="C3D-VTFN visual branch")
        stack.conv("conv1", 64).pool("pool1", (1, 2, 2))
        stack.conv("conv2", 128).pool("pool2", (2, 2, 2))
        stack.conv("conv3a", 256).conv("conv3b", 256).pool("pool3", (2, 2, 2))
        stack.conv("conv4a", 512).conv("conv4b", 512).pool("pool4", (1, 2, 2))
        stack.conv("conv5a", 512).conv("conv5b", 512).pool("pool5", (1, 2, 2), padding=(0, 1, 1))
        self.feature_shape = stack.shape  # (512, T', H', W') after pool5: 512 x 1 x 4 x 4 at the default
        self.features = stack.build()
        self.fc = mlp([stack.numel, VISUAL_FEATURES, VISUAL_FEATURES], dropout=dropout)

    def forward(self, visual: torch.Tensor) -> torch.Tensor:
        x = self.features(channels_last(visual))
        return self.fc(x.contiguous().flatten(1))


class TactileC3D(nn.Module):
    """Table I's tactile branch: conv6, conv7, conv8 with their pools, then 2 FCs -> 32-d feature."""

    def __init__(self, tactile_len: int) -> None:
        super().__init__()
        stack = Conv3dStack((INPUT_CHANNELS, tactile_len, *TAXEL_GRID), source="C3D-VTFN tactile branch")
        stack.conv("conv6", 8).pool("pool6", (2, 2, 2))
        stack.conv("conv7", 16).pool("pool7", (2, 2, 2))
        stack.conv("conv8", 32, kernel=(3, 1, 1), padding=(1, 0, 0)).pool("pool8", (2, 1, 1))
        self.feature_shape = stack.shape
        self.features = stack.build()
        self.fc = mlp([stack.numel, TACTILE_FEATURES, TACTILE_FEATURES])

    def forward(self, tactile: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(tactile).flatten(1))


@register_model("c3d_vtfn")
class C3DVTFN(GraspStateModel):
    """The paper's model; ``modality`` 'visual' / 'tactile' keeps one branch and the classifier."""

    config_class = C3DVTFNConfig

    def __init__(self, cfg: C3DVTFNConfig) -> None:
        super().__init__(cfg)
        self.visual = VisualC3D(cfg.seq_len, cfg.image_size, cfg.dropout) if cfg.uses_visual else None
        self.tactile = TactileC3D(cfg.tactile_len) if cfg.uses_tactile else None
        fused = VISUAL_FEATURES * cfg.uses_visual + TACTILE_FEATURES * cfg.uses_tactile
        self.fc3 = nn.Linear(fused, HIDDEN)
        self.dropout = nn.Dropout(cfg.dropout)
        self.fc4 = nn.Linear(HIDDEN, cfg.num_classes)
        xavier_init(self)

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        features = []
        if self.visual is not None:
            features.append(self.visual(visual))
        if self.tactile is not None:
            features.append(self.tactile(tactile))
        fused = features[0] if len(features) == 1 else torch.cat(features, dim=1)
        return self.fc4(self.dropout(torch.relu(self.fc3(fused))))
