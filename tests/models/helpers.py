"""Helpers for the model tests: small configs per family, weights that give O(1) logits."""

from __future__ import annotations

import torch
from torch import nn

from graspstate.models import create_model, list_models
from graspstate.models.registry import model_class

SMALL_IMAGE = 16  # the smallest size every family accepts: keeps the 78 M-parameter family cheap


def small_configs() -> list[dict]:
    """Every registered family with every modality it supports, at the small image size."""
    configs = []
    for name in list_models():
        for modality in model_class(name).config_class.supported_modalities:
            configs.append({"name": name, "modality": modality, "image_size": SMALL_IMAGE})
    return configs


def config_id(config: dict) -> str:
    return f"{config['name']}-{config['modality']}-{config['image_size']}"


def lively(model: nn.Module, seed: int = 0) -> nn.Module:
    """Variance-preserving random weights, random biases and BN statistics, in eval mode.

    Xavier init shrinks C3D-VTFN's logits to ~1e-2 through 14 ReLU layers, which would make a
    1e-4 comparison nearly vacuous; with these weights the logits are of order 1.
    """
    generator = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in model.modules():
            if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.Linear)):
                fan_in = m.weight[0].numel()
                m.weight.copy_(torch.randn(m.weight.shape, generator=generator) * (2.0 / fan_in) ** 0.5)
                if m.bias is not None:
                    m.bias.copy_(torch.randn(m.bias.shape, generator=generator) * 0.1)
            elif isinstance(m, (nn.BatchNorm2d, nn.BatchNorm3d)):
                m.running_mean.copy_(torch.randn(m.running_mean.shape, generator=generator) * 0.1)
                m.running_var.copy_(torch.rand(m.running_var.shape, generator=generator) + 0.5)
                m.weight.copy_(torch.rand(m.weight.shape, generator=generator) + 0.5)
                m.bias.copy_(torch.randn(m.bias.shape, generator=generator) * 0.1)
    return model.eval()


def build(config: dict) -> nn.Module:
    return create_model(**config)
