"""ONNX export of every family: onnxruntime reproduces PyTorch within 1e-4 on random inputs."""

from __future__ import annotations

import onnx
import pytest
import torch

from graspstate.models import create_model
from graspstate.models.export import TOLERANCE, export_and_verify, export_onnx, onnx_max_abs_error
from tests.models.helpers import build, config_id, lively, small_configs


def _check_round_trip(model, path) -> None:
    with torch.no_grad():
        visual, tactile = model.example_inputs(3)
        scale = model(visual, tactile).abs().max().item()
    assert scale > 0.1  # logits large enough that the 1e-4 comparison means something
    error = export_and_verify(model, path, batch_size=3)  # exported at batch 1: the batch axis is dynamic
    assert error <= TOLERANCE
    graph = onnx.load(str(path), load_external_data=False).graph
    expected_inputs = [n for n, used in (("visual", model.cfg.uses_visual), ("tactile", model.cfg.uses_tactile)) if used]
    assert [i.name for i in graph.input] == expected_inputs
    assert [o.name for o in graph.output] == ["logits"]


# C3D-VTFN's fusion variant (27.7 M conv weights at any image size) is exported once, at the
# paper's size, below; its single-modality variants here.
SMALL = [c for c in small_configs() if not (c["name"] == "c3d_vtfn" and c["modality"] == "fusion")]


@pytest.mark.parametrize("config", SMALL, ids=config_id)
def test_onnx_matches_pytorch_small(tmp_path, config):
    _check_round_trip(lively(build(config)), tmp_path / "model.onnx")


@pytest.mark.slow
def test_onnx_matches_pytorch_c3d_vtfn_at_the_paper_size(tmp_path):
    _check_round_trip(lively(create_model("c3d_vtfn")), tmp_path / "c3d_vtfn.onnx")


def test_export_leaves_the_model_as_it_was(tmp_path):
    model = create_model("compact_c3d", image_size=32).train()
    export_onnx(model, tmp_path / "m.onnx")
    assert model.training
    assert [p.name for p in tmp_path.iterdir()] == ["m.onnx"]  # the temporary file was renamed


def test_mismatch_is_detected(tmp_path):
    model = lively(create_model("compact_c3d", image_size=32))
    path = export_onnx(model, tmp_path / "m.onnx")
    with torch.no_grad():
        model.head.fc1.bias += 1e-3  # PyTorch model drifts from the exported one
    assert onnx_max_abs_error(model, path) == pytest.approx(1e-3, rel=1e-2)


def test_too_large_for_one_onnx_file():
    with torch.device("meta"):
        model = create_model("c3d_vtfn", image_size=512, architecture="table1")  # 651 M parameters, 2.6 GB
    with pytest.raises(ValueError, match="exceed ONNX's 2 GiB single-file limit"):
        export_onnx(model, "/nonexistent/never-written.onnx")
