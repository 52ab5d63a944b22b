"""C3D-VTFN, the paper's visual-tactile fusion network: Table I, and its size variants.

Visual branch (C3D style): conv1 64 / pool1 (1,2,2) / conv2 128 / pool2 (2,2,2) / conv3a,b 256 /
pool3 (2,2,2) / conv4a,b 512 / pool4 (1,2,2) / conv5a,b 512 / pool5 (1,2,2) padded (0,1,1) so that
7x7 becomes 4x4 / fc1 (8192 -> 4096) / fc2 (4096 -> 4096). All convs 3x3x3, padding 1, ReLU.
Tactile branch: conv6 8 / pool6 (2,2,2) / conv7 16 / pool7 (2,2,2) / conv8 (3x1x1, padding
(1,0,0)) 32 / pool8 (2,1,1) -> a 32-d feature. Classifier: fc3 (4096 + 32 -> 128), fc4 (128 ->
classes). At 112x112 and 5 frames this is 78,530,371 parameters (78.53 M, the paper's size).

Other image sizes and window lengths (``architecture``):

- ``"paper"`` (default): the networks of the paper's Tables II and IV, built the way the authors'
  reference code builds them. fc1 keeps its 8,192 inputs (512 x 1 x 4 x 4): the visual branch gets
  as many conv/pool blocks as it takes to bring the image down to 4x4 (3 at 32 px, 4 at 64, 5 at
  112, 6 at 224, 7 at 512; a pool pads an odd side, 7 -> 4; the last block's last conv has 512
  channels), and every pool after pool1 also halves time while more than one frame is left. The
  tactile branch drops conv8 for 2m < 8 and adds a 64-channel 3x1x1 block (conv9/pool9) for
  2m >= 12, as the reference does for 12-16 tactile frames. Sizes: Table IV 55.53 / 64.37 /
  78.53 / 92.69 / 106.84 M, Table II 78.53 (m = 3-5) and 78.54 (m = 6-8), as printed.
- ``"table1"``: Table I's layers at every size; fc1 follows pool5's real output (53.37 / 63.85 /
  78.53 / 179.20 / 651.05 M; 112.09 M at m = 8). Both are the same network at 112 px and m = 5.

Choices where the paper is silent, taken from the C3D family (see docs/models.md):
- Dropout (default 0.5) after the ReLU of fc1, fc2 and of the fusion FC fc3 (``fusion_dropout``,
  default: the same; the reference uses 0.5 after fc1/fc2 and 0.2 after fc3); none in the 32-wide
  tactile FCs.
- ``tactile_fc`` (default off, as the reference): the paper's text says the tactile convs are
  "followed by two FC layers" to a 32-d feature; the reference has none, its flattened conv
  output (16, 32 or 64 values) goes straight into fc3. Only without them do the printed sizes
  come out (64.37 and 106.84 M; with them 64.38 and 106.85). ``tactile_fc=True`` adds the text's
  two FCs (flattened conv output -> 32 -> 32): 78,532,483 at the defaults.
- Xavier-uniform weights, zero biases (the paper names Xavier; C3D zero-initialises biases).

Table I misprints conv4a/b's output as 14x14x1x256 (it is 512 channels), conv8's as 1x1x3x32
(a 3x1x1 kernel with padding 1 keeps 2 frames) and pool5's padding as (1,0,0) (7x7 -> 4x4 needs
(0,1,1)); pool8 makes the tactile output 1x1x1x32 either way.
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
ARCHITECTURES = ("paper", "table1")
FEATURE_SIDE = 4  # the paper's networks end every visual branch at 512 x 1 x 4 x 4 (fc1: 8,192 inputs)


@dataclass
class C3DVTFNConfig(ModelConfig):
    """C3D-VTFN options: ``dropout`` on fc1/fc2, ``fusion_dropout`` on fc3 (None: ``dropout``)."""

    dropout: float = 0.5
    fusion_dropout: float | None = None
    tactile_fc: bool = False
    architecture: str = "paper"
    min_image_size = 16  # class attribute (ClassVar in the base): the smallest image with two 2x pools

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability(self, "dropout")
        if self.fusion_dropout is not None:
            check_probability(self, "fusion_dropout")
        check_branch_options(self)

    @property
    def fc3_dropout(self) -> float:
        return self.dropout if self.fusion_dropout is None else self.fusion_dropout


def check_branch_options(cfg: ModelConfig) -> None:
    """``tactile_fc`` and ``architecture`` of a config that builds C3D-VTFN's branches."""
    if not isinstance(cfg.tactile_fc, bool):
        raise ValueError(f"{type(cfg).__name__}.tactile_fc: expected true or false, received {cfg.tactile_fc!r}")
    if cfg.architecture not in ARCHITECTURES:
        raise ValueError(f"{type(cfg).__name__}.architecture: expected one of {list(ARCHITECTURES)}, "
                         f"received {cfg.architecture!r}")


def _visual_widths(block: int) -> list[int]:
    """Conv widths of visual block ``block`` (1-based): 64 / 128 / 256, 256 / then 512, 512."""
    return [[64], [128], [256, 256]][block - 1] if block <= 3 else [512, 512]


def _conv_names(block: int, count: int) -> list[str]:
    return [f"conv{block}"] if count == 1 else [f"conv{block}{'ab'[i]}" for i in range(count)]


def _paper_visual_stack(stack: Conv3dStack) -> None:
    """Blocks until the image is 4x4, time halved after pool1 while frames remain (the reference's variants)."""
    block = 0
    while True:
        block += 1
        side = stack.shape[2]
        last = side // 2 + side % 2 <= FEATURE_SIDE or block > 16
        widths = _visual_widths(block)
        if last:
            widths = widths[:-1] + [512]
        for name, width in zip(_conv_names(block, len(widths)), widths):
            stack.conv(name, width)
        frames = stack.shape[1]
        time = 2 if block > 1 and frames >= 2 else 1
        stack.pool(f"pool{block}", (time, 2, 2), padding=(0, side % 2, side % 2))
        if last:
            return


def _table1_visual_stack(stack: Conv3dStack) -> None:
    stack.conv("conv1", 64).pool("pool1", (1, 2, 2))
    stack.conv("conv2", 128).pool("pool2", (2, 2, 2))
    stack.conv("conv3a", 256).conv("conv3b", 256).pool("pool3", (2, 2, 2))
    stack.conv("conv4a", 512).conv("conv4b", 512).pool("pool4", (1, 2, 2))
    stack.conv("conv5a", 512).conv("conv5b", 512).pool("pool5", (1, 2, 2), padding=(0, 1, 1))


class VisualC3D(nn.Module):
    """The visual branch: 3x3x3 conv blocks and pools, fc1, fc2 -> 4096-d feature."""

    def __init__(self, length: int, image_size: int, dropout: float, architecture: str = "paper") -> None:
        super().__init__()
        stack = Conv3dStack((INPUT_CHANNELS, length, image_size, image_size), source="C3D-VTFN visual branch")
        (_paper_visual_stack if architecture == "paper" else _table1_visual_stack)(stack)
        self.feature_shape = stack.shape  # (512, T', H', W'): 512 x 1 x 4 x 4 at the default
        self.features = stack.build()
        self.fc = mlp([stack.numel, VISUAL_FEATURES, VISUAL_FEATURES], dropout=dropout)

    def forward(self, visual: torch.Tensor) -> torch.Tensor:
        x = self.features(channels_last(visual))
        return self.fc(x.contiguous().flatten(1))


class TactileC3D(nn.Module):
    """The tactile branch: conv6, conv7, conv8 (and conv9 for long windows) with pools, optional 2 FCs.

    ``out_features`` is what fc3 receives: 32 with the FCs, else the flattened conv output.
    """

    def __init__(self, tactile_len: int, architecture: str = "paper", fc: bool = True) -> None:
        super().__init__()
        stack = Conv3dStack((INPUT_CHANNELS, tactile_len, *TAXEL_GRID), source="C3D-VTFN tactile branch")
        stack.conv("conv6", 8).pool("pool6", (2, 2, 2))
        stack.conv("conv7", 16).pool("pool7", (2, 2, 2))
        if architecture == "table1" or tactile_len >= 8:
            stack.conv("conv8", 32, kernel=(3, 1, 1), padding=(1, 0, 0)).pool("pool8", (2, 1, 1))
        if architecture == "paper" and tactile_len >= 12:
            stack.conv("conv9", 64, kernel=(3, 1, 1), padding=(1, 0, 0)).pool("pool9", (2, 1, 1))
        self.feature_shape = stack.shape
        self.features = stack.build()
        self.fc = mlp([stack.numel, TACTILE_FEATURES, TACTILE_FEATURES]) if fc else nn.Identity()
        self.out_features = TACTILE_FEATURES if fc else stack.numel

    def forward(self, tactile: torch.Tensor) -> torch.Tensor:
        return self.fc(self.features(tactile).flatten(1))


@register_model("c3d_vtfn")
class C3DVTFN(GraspStateModel):
    """The paper's model; ``modality`` 'visual' / 'tactile' keeps one branch and the classifier."""

    config_class = C3DVTFNConfig

    def __init__(self, cfg: C3DVTFNConfig) -> None:
        super().__init__(cfg)
        arch = cfg.architecture
        self.visual = VisualC3D(cfg.visual_len, cfg.image_size, cfg.dropout, arch) if cfg.uses_visual else None
        self.tactile = TactileC3D(cfg.tactile_len, arch, cfg.tactile_fc) if cfg.uses_tactile else None
        fused = (VISUAL_FEATURES if self.visual else 0) + (self.tactile.out_features if self.tactile else 0)
        self.fc3 = nn.Linear(fused, HIDDEN)
        self.dropout = nn.Dropout(cfg.fc3_dropout)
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
