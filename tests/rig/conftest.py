"""Tiny twins for the rig tests: ephemeral ports, 16 px frames, a 1.1 s trial, a constant model."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

pytest.importorskip("websockets")
pytest.importorskip("pymodbus")
pytest.importorskip("cv2")

from graspstate.data.normalize import ChannelStats  # noqa: E402
from graspstate.data.windows import WindowSpec  # noqa: E402
from graspstate.models.base import ModelConfig  # noqa: E402
from graspstate.runs import Run  # noqa: E402

SHORT = {"lift_mm": 6.0, "hold_s": 0.1}  # 35 camera ticks: grip at 3, lift from 14
OBJECT = "yogurt_cup"  # the catalogue's fastest physics


class Constant(torch.nn.Module):
    """Always the same state: the loop's decisions then depend on its wiring and timing only."""

    def __init__(self, state: int):
        super().__init__()
        self.state, self.cfg = state, ModelConfig(image_size=16, length=3)

    def forward(self, visual, tactile):
        logits = torch.zeros(1, 3)
        logits[0, self.state] = 5.0
        return logits


def constant_run(state: int = 0) -> Run:
    return Run(Path("unused"), Constant(state), ChannelStats.identity(), WindowSpec(length=3), (OBJECT,))


def twin_config(**overrides):
    from graspstate.rig.twin import TwinConfig

    values = dict(xela_port=0, modbus_port=0, camera_port=0, arm_port=0, image_size=16, object=OBJECT, trial=SHORT)
    return TwinConfig(**{**values, **overrides})


def rig_for(twin, **safety):
    from graspstate.rig.config import RigConfig

    cfg = RigConfig.from_dict({"twin": {"image_size": 16, "trial": SHORT}, "safety": {"start_timeout_s": 5.0, **safety},
                               "rg2": {"busy_timeout_s": 0.3}})
    return cfg.with_twin_ports(twin.ports)


@pytest.fixture
def twin():
    from graspstate.rig.twin import Twin

    with Twin(twin_config()) as t:
        yield t
