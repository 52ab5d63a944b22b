"""A compact C3D-style model for real-time grasp assessment on a CPU (~250x fewer FLOPs than C3D-VTFN).

Where C3D-VTFN spends ~21 GFLOPs per window on full-resolution 64- and 128-channel 3D convs, this
model patchifies each frame early (a 4x4 stride-4 conv: 112 -> 28), then runs three narrow 3D conv
stages, two of them strided, so almost all of the work happens on 14x14 and 7x7 maps. Time keeps
its resolution through the first two stages, because slip shows up as motion between frames.

The tactile branch is a small 3D conv net over the full ``2m x 4 x 4`` taxel window (no spatial
pooling, since the pad is only 4x4): shear (x, y) changes over time reveal sliding, normal force
(z) separates appropriate from excessive grasps. Its features are pooled by both mean and max
over time and space, so a short slip event is not averaged away.

BatchNorm after every conv makes it train quickly from scratch on small simulated datasets, and
modality dropout (see ``_drop_one_modality``) keeps the fused model from leaning on the visual
branch, which memorises training trials.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from graspstate.domain import INPUT_CHANNELS, TAXEL_GRID
from graspstate.models.base import GraspStateModel, ModelConfig, check_positive_int, check_probability
from graspstate.models.blocks import Conv3dStack, mlp, xavier_init
from graspstate.models.registry import register_model


@dataclass
class CompactC3DConfig(ModelConfig):
    """``width``: channels of the first visual stage (later stages use 2x and 4x);
    ``modality_dropout``: in training, the share of samples that lose one modality's features."""

    width: int = 16
    dropout: float = 0.2
    modality_dropout: float = 0.3

    min_image_size = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability(self, "dropout")
        check_positive_int(self, "width")
        check_probability(self, "modality_dropout", allow_one=True)


def _global_mean_max(x: torch.Tensor) -> torch.Tensor:
    """[N, C, T, H, W] -> [N, 2C]: mean and max over time and space."""
    flat = x.flatten(2)
    return torch.cat([flat.mean(dim=2), flat.amax(dim=2)], dim=1)


@register_model("compact_c3d")
class CompactC3D(GraspStateModel):
    """Strided visual 3D convs + a small tactile 3D conv branch, fused by a small MLP."""

    config_class = CompactC3DConfig

    def __init__(self, cfg: CompactC3DConfig) -> None:
        super().__init__(cfg)
        w = cfg.width
        features = 0
        self.visual = None
        self.tactile = None
        if cfg.uses_visual:
            stack = Conv3dStack((INPUT_CHANNELS, cfg.visual_len, cfg.image_size, cfg.image_size), source="compact visual branch")
            stack.conv("stem", w, kernel=(1, 4, 4), stride=(1, 4, 4), padding=0, batch_norm=True)
            stack.conv("conv1", 2 * w, stride=(1, 2, 2), batch_norm=True)
            stack.conv("conv2", 4 * w, stride=(2, 2, 2), batch_norm=True)
            stack.conv("conv3", 4 * w, batch_norm=True)
            self.visual = stack.build()
            features += 2 * 4 * w
        if cfg.uses_tactile:
            stack = Conv3dStack((INPUT_CHANNELS, cfg.tactile_len, *TAXEL_GRID), source="compact tactile branch")
            stack.conv("conv1", w, batch_norm=True)
            stack.conv("conv2", 2 * w, batch_norm=True)
            self.tactile = stack.build()
            features += 2 * 2 * w
        self.head = mlp([features, 4 * w, cfg.num_classes], dropout=cfg.dropout, final_activation=False)
        xavier_init(self)

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        features = []
        if self.visual is not None:
            features.append(_global_mean_max(self.visual(visual)))
        if self.tactile is not None:
            features.append(_global_mean_max(self.tactile(tactile)))
        if len(features) == 1:
            return self.head(features[0])
        return self.head(torch.cat(self._drop_one_modality(*features), dim=1))

    def _drop_one_modality(self, visual: torch.Tensor, tactile: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Modality dropout: zero one branch's features for a random share of training samples.

        Trained on simulated grasps, the visual branch memorises trials and the fused model fell
        below the tactile branch alone; forcing the head to classify from either branch alone
        some of the time keeps both useful. Identity in eval mode (and so in ONNX).
        """
        p = self.cfg.modality_dropout
        if not self.training or p == 0:
            return visual, tactile
        n = visual.shape[0]
        dropped = torch.rand(n, 1, device=visual.device) < p
        drop_visual = torch.rand(n, 1, device=visual.device) < 0.5
        keep_visual = (~(dropped & drop_visual)).to(visual.dtype)
        keep_tactile = (~(dropped & ~drop_visual)).to(tactile.dtype)
        return visual * keep_visual, tactile * keep_tactile
