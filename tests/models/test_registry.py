"""The shared contract: registry, config round trip, input checks, every family's forward pass."""

from __future__ import annotations

import functools
import json

import pytest
import torch

from graspstate.models import create_model, create_model_from_yaml, list_models
from graspstate.models.c3d_vtfn import C3DVTFNConfig
from graspstate.models.registry import build_config
from tests.models.helpers import SMALL_IMAGE, build, config_id, small_configs

CONFIGS = small_configs()


@functools.lru_cache(maxsize=None)
def _eval_model(key: tuple) -> torch.nn.Module:
    """One instance per config for the read-only tests (C3D-VTFN is costly to initialise)."""
    torch.manual_seed(0)
    return build(dict(key)).eval()


def test_registered_names():
    assert {"c3d_vtfn", "cnn_lstm", "late_fusion", "compact_c3d"} <= set(list_models())
    assert list_models() == sorted(list_models())


@pytest.mark.parametrize("config", CONFIGS, ids=config_id)
def test_config_rebuilds_the_same_model(config):
    with torch.device("meta"):
        model = build(config)
        rebuilt = create_model(**json.loads(json.dumps(model.config)))
    assert model.config["name"] == config["name"]
    assert rebuilt.config == model.config
    assert {k: v.shape for k, v in rebuilt.state_dict().items()} == {k: v.shape for k, v in model.state_dict().items()}


@pytest.mark.parametrize("config", CONFIGS, ids=config_id)
@pytest.mark.parametrize("batch_size", [1, 3])
def test_forward_any_batch_and_single_modality_ignores_none(config, batch_size):
    model = _eval_model(tuple(sorted(config.items())))
    visual, tactile = model.example_inputs(batch_size)
    assert (visual is None) == (config["modality"] == "tactile")
    assert (tactile is None) == (config["modality"] == "visual")
    with torch.no_grad():
        logits = model(visual, tactile)
    assert logits.shape == (batch_size, 3) and torch.isfinite(logits).all()


# C3D-VTFN's fusion variant is checked in test_c3d_vtfn; its tactile one is cheap.
LEARNING = [c for c in CONFIGS if c["name"] != "c3d_vtfn" or c["modality"] == "tactile"]


@pytest.mark.parametrize("config", LEARNING, ids=config_id)
def test_every_parameter_learns(config):
    """One backward pass reaches every parameter: no branch is built but left unused."""
    torch.manual_seed(0)
    model = build(config).train()
    visual, tactile = model.example_inputs(4)
    torch.nn.functional.cross_entropy(model(visual, tactile), torch.tensor([0, 1, 2, 1])).backward()
    assert [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0] == []


@pytest.mark.parametrize("name", ["c3d_vtfn", "cnn_lstm", "compact_c3d", "late_fusion"])
def test_wrong_shapes_name_expected_and_received(name):
    with torch.device("meta"):  # the checks run before any computation
        model = create_model(name, image_size=SMALL_IMAGE)
    visual, tactile = model.example_inputs(2)
    with pytest.raises(ValueError, match=r"visual input: expected shape \[N, 3, 5, 16, 16\], received \[2, 3, 4, 16, 16\]"):
        model(visual[:, :, :4], tactile)
    with pytest.raises(ValueError, match=r"tactile input: expected shape \[N, 3, 10, 4, 4\], received \[2, 3, 10, 4\]"):
        model(visual, tactile[..., 0])
    with pytest.raises(ValueError, match=r"tactile input is required.*received None"):
        model(visual, None)
    with pytest.raises(ValueError, match="batch sizes differ"):
        model(visual, tactile[:1])
    with pytest.raises(ValueError, match="floating-point"):
        model(visual.to(torch.uint8), tactile)


def test_single_modality_model_ignores_the_other_input():
    model = create_model("compact_c3d", modality="visual", image_size=SMALL_IMAGE).eval()
    visual, _ = model.example_inputs(2)
    with torch.no_grad():
        assert torch.equal(model(visual, None), model(visual, torch.zeros(7)))


@pytest.mark.parametrize(
    "name, options, message",
    [
        ("nope", {}, r"unknown model 'nope'; expected one of \['c3d_vtfn'"),
        ("c3d_vtfn", {"image_szie": 112}, r"unknown option\(s\) \['image_szie'\]"),
        ("c3d_vtfn", {"modality": "audio"}, r"modality: expected one of fusion, visual, tactile, got 'audio'"),
        ("late_fusion", {"modality": "visual"}, r"modality: expected one of \['fusion'\]"),
        ("c3d_vtfn", {"length": 0}, r"length: expected an integer >= 1, got 0"),
        ("c3d_vtfn", {"image_size": 8}, r"image_size: expected an integer >= 16, got 8"),
        ("c3d_vtfn", {"dropout": 1.0}, r"dropout: expected a probability in \[0, 1\)"),
        ("compact_c3d", {"width": 0}, r"CompactC3DConfig.width: expected a positive integer, received 0"),
        ("compact_c3d", {"modality_dropout": 1.5}, r"modality_dropout: expected a probability in \[0, 1\], received 1.5"),
        ("cnn_lstm", {"hidden_size": True}, r"CNNLSTMConfig.hidden_size: expected an integer, got True"),
        ("cnn_lstm", {"dropout": "0.5"}, r"dropout: expected a number, got .0.5."),
    ],
)
def test_bad_configs_fail_clearly(name, options, message):
    with pytest.raises(ValueError, match=message):
        build_config(name, **options)


def test_yaml_configs(tmp_path):
    path = tmp_path / "model.yaml"
    path.write_text("name: compact_c3d\nimage_size: 32\nlength: 4\nwidth: 8\n")
    model = create_model_from_yaml(path)
    assert model.config == {
        "name": "compact_c3d", "modality": "fusion", "length": 4, "image_size": 32, "num_classes": 3, "reference_frame": False,
        "width": 8, "dropout": 0.2, "modality_dropout": 0.3,
    }
    (tmp_path / "family.yaml").write_text("length: 6\ndropout: 0.3\n")
    assert C3DVTFNConfig.from_yaml(tmp_path / "family.yaml") == C3DVTFNConfig(length=6, dropout=0.3)
    (tmp_path / "bad.yaml").write_text("length: 6\n")
    with pytest.raises(ValueError, match=r"bad.yaml: expected a mapping with a 'name' key"):
        create_model_from_yaml(tmp_path / "bad.yaml")
    (tmp_path / "typo.yaml").write_text("name: c3d_vtfn\nsequence: 6\n")
    with pytest.raises(ValueError, match=r"typo.yaml: unknown option\(s\) \['sequence'\]"):
        create_model_from_yaml(tmp_path / "typo.yaml")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
@pytest.mark.parametrize("config", CONFIGS, ids=config_id)
def test_cuda_matches_cpu(config):
    model = build(config).eval()
    visual, tactile = model.example_inputs(2)
    with torch.no_grad():
        expected = model(visual, tactile)
        model = model.cuda()
        received = model(*(None if x is None else x.cuda() for x in (visual, tactile)))
    assert received.device.type == "cuda"
    assert torch.allclose(received.cpu(), expected, atol=1e-3)


def test_reference_frame_adds_one_visual_frame_and_cnn_lstm_refuses_it():
    import torch

    model = create_model("compact_c3d", width=4, length=3, image_size=16, reference_frame=True)
    assert model.visual_shape() == (3, 4, 16, 16) and model.tactile_shape()[1] == 6  # m + 1 frames, still 2m taxel frames
    visual, tactile = model.example_inputs(2)
    assert model.eval()(visual, tactile).shape == (2, 3)
    with pytest.raises(ValueError, match="visual input: expected shape"):
        model(torch.zeros(2, 3, 3, 16, 16), tactile)  # a window without its reference frame
    with pytest.raises(ValueError, match="reference_frame is not supported"):
        create_model("cnn_lstm", length=3, image_size=16, reference_frame=True)
    assert create_model("cnn_lstm", length=3, image_size=16, reference_frame=True, modality="tactile")
