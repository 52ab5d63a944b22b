"""Fusion as a product of experts: a visual-only and a tactile-only compact model, combined.

Trained jointly on simulated grasps, one fused network leans on the stream that separates the
*training* objects best (the tactile one, near-perfect there) and follows it on unseen objects,
where the camera is the better guide (docs/results/camera.md: fused 77.7 vs visual-only 88.1 on
seed 0). Two experts trained on their own stream each learn it fully; their log-probabilities are
added, the tactile one weighted by ``tactile_weight`` (0.5: the best validation F1 over the demo's
seeds 0-2, never the test objects). ``from_experts`` assembles one from two trained models; the
family also trains from scratch like any other (the product then trains both experts at once).
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from graspstate.models.base import GraspStateModel
from graspstate.models.compact import CompactC3D, CompactC3DConfig
from graspstate.models.registry import register_model


@dataclass
class CompactExpertsConfig(CompactC3DConfig):
    """The compact model's options for both experts, plus the tactile expert's weight."""

    tactile_weight: float = 0.5
    supported_modalities = ("fusion",)

    def __post_init__(self) -> None:
        super().__post_init__()
        if isinstance(self.tactile_weight, bool) or not isinstance(self.tactile_weight, (int, float)) \
                or not 0 <= self.tactile_weight <= 100:
            raise ValueError(f"CompactExpertsConfig.tactile_weight: expected a number in [0, 100], got {self.tactile_weight!r}")

    def expert(self, modality: str) -> CompactC3DConfig:
        """The single-modality compact config of one expert (the same width, window, image size)."""
        shared = {f.name: getattr(self, f.name) for f in fields(CompactC3DConfig)}
        return CompactC3DConfig(**{**shared, "modality": modality})


@register_model("compact_experts")
class CompactExperts(GraspStateModel):
    """``log p_visual + tactile_weight * log p_tactile`` of two compact experts."""

    config_class = CompactExpertsConfig

    def __init__(self, cfg: CompactExpertsConfig) -> None:
        super().__init__(cfg)
        self.visual_expert = CompactC3D(cfg.expert("visual"))
        self.tactile_expert = CompactC3D(cfg.expert("tactile"))

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        v = torch.log_softmax(self.visual_expert(visual, None), dim=1)
        t = torch.log_softmax(self.tactile_expert(None, tactile), dim=1)
        return v + self.cfg.tactile_weight * t

    @classmethod
    def from_experts(cls, visual: CompactC3D, tactile: CompactC3D, tactile_weight: float = 0.5) -> "CompactExperts":
        """The product of two trained compact models (their weights copied); their options must agree."""
        if not isinstance(visual, CompactC3D) or not isinstance(tactile, CompactC3D):
            raise TypeError("CompactExperts.from_experts needs two compact_c3d models")
        if visual.cfg.modality != "visual" or tactile.cfg.modality != "tactile":
            raise ValueError(f"CompactExperts.from_experts: expected a visual and a tactile model, got "
                             f"{visual.cfg.modality!r} and {tactile.cfg.modality!r}")
        shared = {f.name: getattr(visual.cfg, f.name) for f in fields(CompactC3DConfig) if f.name != "modality"}
        for name in ("width", "length", "image_size", "num_classes"):
            if getattr(tactile.cfg, name) != shared[name]:
                raise ValueError(f"CompactExperts.from_experts: the experts' {name} differ "
                                 f"({shared[name]!r} vs {getattr(tactile.cfg, name)!r})")
        model = cls(CompactExpertsConfig(**shared, modality="fusion", tactile_weight=tactile_weight))
        model.visual_expert.load_state_dict(visual.state_dict())
        model.tactile_expert.load_state_dict(tactile.state_dict())
        return model.eval()
