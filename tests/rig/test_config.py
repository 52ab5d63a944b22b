"""rig.yaml / twin.yaml parsing: twin defaults for the device sections, clear errors naming file and section."""

from __future__ import annotations

import pytest

from graspstate.rig.config import RigConfig
from graspstate.rig.twin import TwinConfig, load_twin_config


def test_a_twin_file_points_every_device_at_the_twin(tmp_path):
    path = tmp_path / "twin.yaml"
    path.write_text("twin:\n  host: 127.0.0.1\n  xela_port: 5001\n  camera_port: 8081\n  trial: {lift_mm: 6}\n"
                    "rg2:\n  busy_timeout_s: 1.0\n")
    cfg = RigConfig.from_yaml(path)
    assert cfg.xela.url == "ws://127.0.0.1:5001" and cfg.xela.encoding == "calibrated"
    assert (cfg.rg2.host, cfg.rg2.port, cfg.rg2.busy_timeout_s) == ("127.0.0.1", 5020, 1.0)
    assert cfg.arm.kind == "twin" and cfg.camera.source == "http://127.0.0.1:8081/stream.mjpg"
    assert cfg.camera.stamps == "nominal" and cfg.camera.jpeg_quality is None and cfg.camera.reader == "mjpeg"
    assert cfg.protocol.lift_mm == 6 and cfg.protocol.end_tick == 34  # (0.45 + 0.6 + 0.1) s at 30 Hz
    assert load_twin_config(path).trial == {"lift_mm": 6}
    real = RigConfig.from_dict({"xela": {"url": "ws://10.0.0.5:5000", "encoding": "raw"}, "arm": {"host": "10.0.0.7"}})
    assert real.arm.kind == "ur" and real.camera.stamps == "receipt" and real.protocol.tick(0.45) == 14


@pytest.mark.parametrize("raw, match", [
    ({"xela": {"uri": "ws://x"}}, r"rig.yaml: xela: unknown field\(s\) \['uri'\]"),
    ({"gripper": {}}, r"unknown section\(s\) \['gripper'\]"),
    ({"xela": {"url": "http://x"}}, "xela.url must be a ws://"),
    ({"camera": {"stamps": "exact"}}, "camera.stamps must be"),
    ({"protocol": {"close_at_s": 1.0, "lift_at_s": 0.5}}, "close_at_s < lift_at_s"),
    ({"twin": {"command_window": 2}}, "twin.command_window"),
])
def test_bad_rig_files_fail_naming_the_field(tmp_path, raw, match):
    with pytest.raises(ValueError, match=match):
        RigConfig.from_dict(raw, where="rig.yaml")


def test_twin_config_rejects_unknown_keys():
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['ports'\]"):
        TwinConfig.from_dict({"ports": 1})


def test_the_documented_examples_load():
    from pathlib import Path

    from graspstate.rig.record import load_presets

    examples = Path(__file__).resolve().parents[2] / "examples" / "rig"
    assert RigConfig.from_yaml(examples / "rig.yaml").arm.kind == "ur"
    assert RigConfig.from_yaml(examples / "twin.yaml").arm.kind == "twin"
    assert load_twin_config(examples / "twin.yaml").trial == {"random_colours": 1.0, "size_jitter": 0.1}
    presets, seed = load_presets(examples / "presets.yaml")
    assert len(presets) == 5 and seed == 0 and presets[2].label is None
