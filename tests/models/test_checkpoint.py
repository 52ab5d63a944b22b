"""safetensors + config.json checkpoints: exact round trip, and loading refuses mismatched files."""

from __future__ import annotations

import json
import shutil

import pytest
import torch

from graspstate.models import create_model
from graspstate.models.checkpoint import CONFIG_FILE, WEIGHTS_FILE, load_model, read_config, save_model
from tests.models.helpers import build, config_id, lively, small_configs

# late_fusion's tensors are C3D-VTFN's branches plus small heads: saving C3D-VTFN once covers them.
FUSION_CONFIGS = [c for c in small_configs() if c["modality"] == "fusion" and c["name"] != "late_fusion"]


@pytest.mark.parametrize("config", FUSION_CONFIGS, ids=config_id)
def test_round_trip_reproduces_outputs(tmp_path, config):
    model = lively(build(config))
    save_model(model, tmp_path / "ckpt", metadata={"epoch": 3})
    assert sorted(p.name for p in (tmp_path / "ckpt").iterdir()) == [CONFIG_FILE, WEIGHTS_FILE]  # no temp files left
    loaded = load_model(tmp_path / "ckpt")
    assert not loaded.training and loaded.config == model.config
    visual, tactile = model.example_inputs(2)
    with torch.no_grad():
        assert torch.equal(loaded(visual, tactile), model(visual, tactile))
    document = read_config(tmp_path / "ckpt")
    assert document["metadata"] == {"epoch": 3}
    assert document["num_parameters"] == sum(p.numel() for p in model.parameters())


@pytest.fixture()
def saved(tmp_path):
    model = create_model("compact_c3d", image_size=32)
    return save_model(model, tmp_path / "compact")


def _edit_config(directory, **changes) -> None:
    path = directory / CONFIG_FILE
    document = json.loads(path.read_text())
    document["model"].update(changes)
    path.write_text(json.dumps(document))


def test_config_not_matching_the_weights_file_is_refused(saved):
    _edit_config(saved, image_size=64)
    with pytest.raises(ValueError, match=r"config.json does not match the config stored in model.safetensors"):
        load_model(saved)


def test_weights_of_another_model_are_refused(saved, tmp_path):
    from safetensors.torch import load_file, save_file

    other = save_model(create_model("compact_c3d", image_size=32, width=8), tmp_path / "narrow")
    shutil.copy(other / WEIGHTS_FILE, saved / WEIGHTS_FILE)
    with pytest.raises(ValueError, match="does not match the config stored in model.safetensors"):
        load_model(saved)
    # without the header (a foreign safetensors file), the tensor shapes still give it away
    save_file(load_file(str(other / WEIGHTS_FILE)), str(saved / WEIGHTS_FILE))
    with pytest.raises(
        ValueError,
        match=r"weights do not fit the model in config.json: shape mismatches "
        r"head.fc0.bias: expected \[64\], found \[32\]; head.fc0.weight: expected \[64, 192\], found \[32, 96\]",
    ):
        load_model(saved)


@pytest.mark.parametrize(
    "mutate, error, message",
    [
        (lambda d: (d / CONFIG_FILE).unlink(), FileNotFoundError, "checkpoint config not found"),
        (lambda d: (d / WEIGHTS_FILE).unlink(), FileNotFoundError, "checkpoint weights not found"),
        (lambda d: (d / CONFIG_FILE).write_text("{not json"), ValueError, "not valid JSON"),
        (lambda d: (d / CONFIG_FILE).write_text('{"format": "other"}'), ValueError, "not a graspstate model checkpoint"),
        (lambda d: _edit_config(d, name="resnet"), ValueError, "unknown model 'resnet'"),
        (lambda d: _edit_config(d, depth=3), ValueError, r"unknown option\(s\) \['depth'\]"),
    ],
)
def test_broken_checkpoints_fail_clearly(saved, mutate, error, message):
    mutate(saved)
    with pytest.raises(error, match=message):
        load_model(saved)


def test_overwrite_keeps_a_loadable_pair(saved):
    model = lively(create_model("compact_c3d", image_size=32), seed=1)
    save_model(model, saved)
    loaded = load_model(saved)
    assert all(torch.equal(a, b) for a, b in zip(loaded.state_dict().values(), model.state_dict().values()))


def test_checkpoint_from_before_the_size_variants_loads_as_it_was_built(tmp_path):
    """Configs saved without ``architecture`` are Table I networks with the tactile FCs."""
    from safetensors.torch import load_file, save_file

    old = create_model("c3d_vtfn", modality="tactile", architecture="table1", tactile_fc=True)
    directory = save_model(old, tmp_path / "old")
    config = {k: v for k, v in old.config.items() if k not in ("architecture", "tactile_fc", "fusion_dropout")}
    document = json.loads((directory / CONFIG_FILE).read_text())
    document["model"] = config
    (directory / CONFIG_FILE).write_text(json.dumps(document))
    tensors = load_file(str(directory / WEIGHTS_FILE))
    save_file(tensors, str(directory / WEIGHTS_FILE), metadata={"format": "graspstate-model", "model": json.dumps(config)})
    loaded = load_model(directory)
    assert loaded.cfg.architecture == "table1" and loaded.cfg.tactile_fc
    _, tactile = old.example_inputs(2)
    with torch.no_grad():
        assert torch.equal(loaded(None, tactile), old.eval()(None, tactile))
