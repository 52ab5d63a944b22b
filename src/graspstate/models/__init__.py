"""graspstate.models: C3D-VTFN (the paper's Table I), baselines and a compact real-time model.

Every model maps ``visual [N, 3, m, H, W]`` and ``tactile [N, 3, 2m, 4, 4]`` to logits ``[N, 3]``;
build them by name with ``create_model(name, **config)``.
"""

from graspstate.models.base import GraspStateModel, ModelConfig
from graspstate.models.registry import create_model, create_model_from_yaml, list_models

# One file per family; importing it registers it (any import of graspstate.models.* runs this first).
from graspstate.models import c3d_vtfn, cnn_lstm, compact, experts, late_fusion  # noqa: E402, F401  isort: skip

__all__ = ["GraspStateModel", "ModelConfig", "create_model", "create_model_from_yaml", "list_models"]
