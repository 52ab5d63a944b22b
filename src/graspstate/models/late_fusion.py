"""Late (decision-level) fusion baseline: C3D-VTFN's two branches, each with its own classifier.

The branches are exactly C3D-VTFN's, so comparing the two isolates where the modalities meet:
C3D-VTFN concatenates features before fc3; here each modality votes with its own log-probabilities
and a learned, softmax-normalised weight per modality mixes the votes (a weighted product of
experts). The output is a log-probability vector, usable as logits by cross-entropy.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from graspstate.models.c3d_vtfn import HIDDEN, VISUAL_FEATURES, TactileC3D, VisualC3D, check_branch_options
from graspstate.models.base import GraspStateModel, ModelConfig, check_probability
from graspstate.models.blocks import mlp, xavier_init
from graspstate.models.registry import register_model


@dataclass
class LateFusionConfig(ModelConfig):
    """Late fusion needs both modalities by definition, so only 'fusion' is accepted."""

    dropout: float = 0.5
    tactile_fc: bool = False
    architecture: str = "paper"  # C3D-VTFN's: "paper" (the reference's size variants) or "table1"
    supported_modalities = ("fusion",)
    min_image_size = 16

    def __post_init__(self) -> None:
        super().__post_init__()
        check_probability(self, "dropout")
        check_branch_options(self)


@register_model("late_fusion")
class LateFusion(GraspStateModel):
    """Per-modality C3D classifiers whose log-probabilities are mixed by learned weights."""

    config_class = LateFusionConfig

    def __init__(self, cfg: LateFusionConfig) -> None:
        super().__init__(cfg)
        self.visual = VisualC3D(cfg.visual_len, cfg.image_size, cfg.dropout, cfg.architecture)
        self.tactile = TactileC3D(cfg.tactile_len, cfg.architecture, cfg.tactile_fc)
        self.visual_head = mlp([VISUAL_FEATURES, HIDDEN, cfg.num_classes], dropout=cfg.dropout, final_activation=False)
        self.tactile_head = mlp([self.tactile.out_features, HIDDEN, cfg.num_classes], final_activation=False)
        xavier_init(self)
        self.mix = nn.Parameter(torch.zeros(2))  # equal weights at the start

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        votes = torch.stack(
            [
                torch.log_softmax(self.visual_head(self.visual(visual)), dim=1),
                torch.log_softmax(self.tactile_head(self.tactile(tactile)), dim=1),
            ],
            dim=1,
        )  # [N, 2, C]
        weights = torch.softmax(self.mix, dim=0).view(1, 2, 1)
        return torch.log_softmax((weights * votes).sum(dim=1), dim=1)
