"""Outputs are readable by the other users the umask allows: case folders, best/, calibration, ONNX."""

from __future__ import annotations

import os
import stat

import pytest

from graspstate.data.layout import write_case
from graspstate.models import create_model
from graspstate.models.export import export_onnx
from graspstate.sim.generate import atomic_write_text
from graspstate.training.checkpoints import save_best
from tests.factories import case_name, make_recording


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(p) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_every_kind_of_output_is_world_readable_under_umask_022(tmp_path, umask_022):
    case = write_case(tmp_path / "data", "obj", case_name(1, 0), make_recording(1, n_visual=3, image_size=8))
    assert _mode(case) == 0o755 and _mode(case / "visual") == 0o755 and _mode(case / "visual" / "0.jpg") == 0o644
    calibration = atomic_write_text(tmp_path / "data" / "calibration.json", "{}")
    assert _mode(tmp_path / "data" / "calibration.json") == 0o644 and calibration is not None
    model = create_model("compact_c3d", image_size=16)
    best = save_best(tmp_path / "run", model)
    assert _mode(best) == 0o755 and {_mode(p) for p in best.iterdir()} == {0o644}
    onnx = export_onnx(model, tmp_path / "m.onnx")
    assert _mode(onnx) == 0o644
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []
