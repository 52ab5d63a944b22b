"""TrainConfig: validation, presets, YAML loading and unknown keys."""

from __future__ import annotations

import pytest

from graspstate.training.config import PRESETS, ConfigError, TrainConfig


def test_paper_preset_is_verbatim_and_default_is_practical():
    paper = TrainConfig(preset="paper")
    assert TrainConfig.from_dict({"preset": "paper"}) == paper
    assert TrainConfig(preset="paper", lr=1e-3).lr == 1e-3
    assert (paper.lr, paper.batch_size, paper.optimizer, paper.init) == (1e-7, 8, "adam", "xavier")
    assert (paper.length, paper.interval, paper.image_size) == (5, 1, 112)
    default = TrainConfig()
    assert default.lr == 1e-4 and default.batch_size == 8
    assert TrainConfig.from_dict({}) == default == TrainConfig(**PRESETS["default"])


def test_paper_preset_uses_the_reference_start_offsets_and_interval_reading():
    from graspstate.data.windows import REFERENCE_START_OFFSETS, WindowSpec, resolve_offset

    paper = TrainConfig(preset="paper")
    assert paper.start_offset == "reference" and TrainConfig().start_offset == 0
    assert resolve_offset(paper.start_offset, "songsu") == 7 == REFERENCE_START_OFFSETS["songsu"]
    assert resolve_offset(paper.start_offset, "zhijin") == 4 and resolve_offset(paper.start_offset, "tofu_box") == 0
    assert sorted(set(REFERENCE_START_OFFSETS.values())) == [4, 5, 7, 10]
    assert paper.window_spec() == WindowSpec(5, 1, "window-step")
    assert TrainConfig(interval=2, interval_mode="frame-step").window_spec().span == 10
    assert TrainConfig(preset="paper", start_offset=3).start_offset == 3  # explicit values win


def test_yaml_values_override_preset_and_overrides_win(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("preset: paper\nepochs: 3\nbatch_size: 4\nmodel_config: {dropout: 0.1}\n")
    cfg = TrainConfig.from_yaml(path, batch_size=2)
    assert cfg.lr == 1e-7 and cfg.epochs == 3 and cfg.batch_size == 2
    assert cfg.model_config == {"dropout": 0.1}
    assert TrainConfig.from_yaml(tmp_path / "run.yaml") == TrainConfig.from_dict(
        {"preset": "paper", "epochs": 3, "batch_size": 4, "model_config": {"dropout": 0.1}})


def test_unknown_key_names_the_key_and_the_valid_ones(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("learning_rate: 0.1\n")
    with pytest.raises(ConfigError) as err:
        TrainConfig.from_yaml(path)
    message = str(err.value)
    assert "learning_rate" in message and str(path) in message
    assert "valid keys:" in message and "lr" in message and "batch_size" in message


@pytest.mark.parametrize("field,value,expected", [
    ("lr", 0, "TrainConfig.lr: expected a number > 0"),
    ("batch_size", 0, "batch_size: expected an integer >= 1"),
    ("epochs", 1.5, "epochs: expected an integer"),
    ("device", "tpu", "device: expected one of auto, cpu, cuda"),
    ("data_fraction", 1.5, r"data_fraction: expected a number in \(0, 1\]"),
    ("preset", "fast", "preset: expected one of paper, default, got 'fast'"),
    ("test_objects", "cesbon", "test_objects: expected a list of strings"),
    ("lr", float("inf"), "lr: expected a finite number"),
    ("amp", "yes", "amp: expected true or false"),
    ("augment", "on", "augment: expected a mapping"),
    ("start_offset", -1, "start_offset: expected an integer >= 0 or a string or a mapping"),
    ("start_offset", {"cesbon": 1.5}, "start_offset: expected an integer >= 0 or a string or a mapping"),
    ("tensorboard", "on", "tensorboard: expected true or false"),
    ("start_offset", True, "start_offset: expected an integer >= 0"),
    ("start_offset", "paper", "start_offset: unknown preset 'paper'; .* reference"),
    ("interval_mode", "strided", "interval_mode: expected one of window-step, frame-step"),
    ("augment", {"hue": 0.1}, r"augment: unknown key\(s\) \['hue'\]; valid keys: brightness"),
    ("augment", {"shift": 2}, "augment: VisualAugment.shift: expected a number in"),
])
def test_bad_values_fail_on_construction(field, value, expected):
    with pytest.raises(ConfigError, match=expected):
        TrainConfig(**{field: value})


def test_yaml_that_is_not_a_mapping_is_refused(tmp_path):
    path = tmp_path / "run.yaml"
    path.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        TrainConfig.from_yaml(path)


def test_yaml_round_trip(tmp_path):
    cfg = TrainConfig(model="compact_c3d", epochs=2, test_objects=["cesbon"], model_config={"width": 4})
    path = tmp_path / "c.yaml"
    path.write_text(cfg.to_yaml())
    assert TrainConfig.from_yaml(path) == cfg


def test_augment_accepts_true_false_and_fields():
    assert TrainConfig(augment=True).augment == {} and TrainConfig(augment=True).visual_augment() is not None
    assert TrainConfig(augment=False).augment is None and TrainConfig().visual_augment() is None
    assert TrainConfig(augment={"shift": 0.0}).visual_augment().shift == 0.0
    turned = TrainConfig(augment={"rotate": 0.15, "zoom": 0.1}).visual_augment()  # the view-shift study's
    assert (turned.rotate, turned.zoom, turned.shift) == (0.15, 0.1, 0.1)
