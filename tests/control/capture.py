"""A model wrapper for the assessor tests: the real model's output, and every input it was given."""

from __future__ import annotations

import torch


class Capture(torch.nn.Module):
    """Wraps a real model and keeps every input it is given (``seen``: (visual, tactile) per call)."""

    def __init__(self, model):
        super().__init__()
        self.model, self.cfg, self.seen = model, model.cfg, []

    def forward(self, visual, tactile):
        self.seen.append((visual, tactile))
        return self.model(visual, tactile)
