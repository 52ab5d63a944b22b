"""``graspstate models`` and ``graspstate export``."""

from __future__ import annotations

import onnx
import pytest
import torch

from graspstate.cli import main
from graspstate.models import create_model, list_models
from graspstate.models.checkpoint import save_model


def test_models_table_lists_every_model(capsys):
    assert main(["models", "--no-timing"]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[2:]}
    assert sorted(rows) == list_models()
    assert rows["c3d_vtfn"][1:4] == ["78.53", "M", "21.561"]


def test_models_table_with_timing_and_skipped_families(capsys):
    threads = torch.get_num_threads()
    args = ["models", "compact_c3d", "late_fusion", "--modality", "tactile", "--image-size", "16", "--repeats", "1"]
    assert main([*args, "--threads", "1"]) == 0
    assert torch.get_num_threads() == threads  # restored
    out = capsys.readouterr().out
    assert "timing on cpu" in out
    row = next(line for line in out.splitlines() if line.startswith("compact_c3d")).split()
    assert float(row[-2]) > 0 and float(row[-1]) > 0  # latency (ms) and throughput measured
    assert "skipped late_fusion: LateFusionConfig.modality: expected one of ['fusion'], got 'tactile'" in out


def test_models_rejects_bad_options(capsys):
    assert main(["models", "--image-size", "4", "--no-timing"]) == 2
    assert "image_size: expected an integer >=" in capsys.readouterr().err


def test_export_from_name_and_from_checkpoint(tmp_path, capsys):
    out = tmp_path / "fresh.onnx"
    assert main(["export", "--model", "compact_c3d", "--image-size", "32", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "untrained" in text and "onnxruntime matches PyTorch" in text
    onnx.checker.check_model(str(out))

    checkpoint = save_model(create_model("cnn_lstm", modality="tactile"), tmp_path / "ckpt")
    out = tmp_path / "trained.onnx"
    assert main(["export", "--checkpoint", str(checkpoint), "--out", str(out)]) == 0
    assert [i.name for i in onnx.load(str(out)).graph.input] == ["tactile"]


def test_export_errors(tmp_path, capsys):
    assert main(["export", "--checkpoint", str(tmp_path / "missing"), "--out", str(tmp_path / "x.onnx")]) == 2
    assert "checkpoint config not found" in capsys.readouterr().err
    checkpoint = save_model(create_model("compact_c3d", image_size=16), tmp_path / "ckpt")
    assert main(["export", "--checkpoint", str(checkpoint), "--length", "4", "--out", str(tmp_path / "x.onnx")]) == 2
    assert "come from the checkpoint's config.json" in capsys.readouterr().err
    assert not (tmp_path / "x.onnx").exists()


def test_paper_sizes(capsys):
    assert main(["models", "--paper"]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()[4:]}
    assert rows["image_size=112"][1:] == ["78,530,371", "78.53", "78.53", "yes", "78.53"]
    assert rows["modality=tactile"][2:5] == ["0.01", "0.01", "yes"]
    assert rows["image_size=224"][2:] == ["92.69", "92.69", "yes", "179.19"]
    assert rows["length=8"][2:] == ["78.54", "78.54", "yes", "112.09"]
    assert len(rows) == 6 + 5 + 3 and all(row[4] == "yes" for row in rows.values())


def test_models_takes_a_config_of_model_options_under_its_flags(tmp_path, capsys):
    path = tmp_path / "model.yaml"
    path.write_text("length: 3\nimage_size: 16\nwidth: 4\n")
    assert main(["models", "compact_c3d", "--config", str(path), "--image-size", "24", "--no-timing"]) == 0
    small = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("compact_c3d")).split()
    with pytest.raises(SystemExit):  # --width is one family's option: --config carries those
        main(["models", "compact_c3d", "--width", "4", "--no-timing"])
    capsys.readouterr()
    path.write_text("length: 3\nimage_size: 24\nwidth: 4\n")
    assert main(["models", "compact_c3d", "--config", str(path), "--no-timing"]) == 0
    assert next(line for line in capsys.readouterr().out.splitlines() if line.startswith("compact_c3d")).split() == small
    path.write_text("lenght: 3\n")
    assert main(["models", "compact_c3d", "--config", str(path), "--no-timing"]) == 2
    assert "unknown option(s) ['lenght']" in capsys.readouterr().err
