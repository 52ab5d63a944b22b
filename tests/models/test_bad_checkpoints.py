"""Bad checkpoints and bad output paths: one line naming the file (exit 2), and a good .onnx is never lost."""

from __future__ import annotations

import pytest
import torch

from graspstate.cli import main
from graspstate.models import create_model
from graspstate.models.checkpoint import WEIGHTS_FILE, save_model


@pytest.fixture
def checkpoint(tmp_path):
    return save_model(create_model("compact_c3d", image_size=16, width=4), tmp_path / "ckpt")


def _export(capsys, checkpoint, out, *extra):
    code = main(["export", "--checkpoint", str(checkpoint), "--out", str(out), *extra])
    return code, capsys.readouterr()


@pytest.mark.parametrize("damage", ["truncated", "20 bytes", "empty"])
def test_damaged_safetensors_is_one_line_for_export_and_evaluate(tmp_path, capsys, checkpoint, damage):
    weights = checkpoint / WEIGHTS_FILE
    data = weights.read_bytes()
    weights.write_bytes({"truncated": data[: len(data) // 2], "20 bytes": data[:20], "empty": b""}[damage])
    code, out = _export(capsys, checkpoint, tmp_path / "m.onnx")
    assert code == 2 and out.err.count("\n") == 1
    assert out.err.startswith(f"graspstate export: error: {weights}: not a readable safetensors file")
    assert not (tmp_path / "m.onnx").exists()
    run = tmp_path / "run"  # evaluate reads the same file through best/
    run.mkdir()
    (run / "best").symlink_to(checkpoint)
    (run / "config.yaml").write_text("model: compact_c3d\nimage_size: 16\n")
    assert main(["evaluate", "--run", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err


def test_export_of_a_diverged_checkpoint_keeps_the_good_onnx(tmp_path, capsys, checkpoint):
    good = tmp_path / "m.onnx"
    assert _export(capsys, checkpoint, good)[0] == 0
    before = good.read_bytes()
    model = create_model("compact_c3d", image_size=16, width=4)
    with torch.no_grad():
        next(model.parameters()).fill_(float("nan"))
    save_model(model, tmp_path / "nan")
    code, out = _export(capsys, tmp_path / "nan", good)
    assert code == 2 and "hold NaN or inf" in out.err and out.err.count("\n") == 1
    assert good.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["ckpt", "m.onnx", "nan"]


def test_export_that_fails_verification_keeps_the_good_onnx(tmp_path, capsys, checkpoint, monkeypatch):
    good = tmp_path / "m.onnx"
    assert _export(capsys, checkpoint, good)[0] == 0
    before = good.read_bytes()
    from graspstate.models import export

    monkeypatch.setattr(export, "onnx_max_abs_error", lambda *a, **k: float("nan"))
    code, out = _export(capsys, checkpoint, good)
    assert code == 2 and "onnxruntime differs from PyTorch by nan" in out.err
    assert good.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["ckpt", "m.onnx"]


def test_output_path_that_is_a_folder_or_below_a_file(tmp_path, capsys, checkpoint):
    (tmp_path / "folder.onnx").mkdir()
    code, out = _export(capsys, checkpoint, tmp_path / "folder.onnx", "--no-verify")
    assert code == 2 and out.err == f"graspstate export: error: {tmp_path / 'folder.onnx'}: is a folder, expected the ONNX file\n"
    (tmp_path / "file").write_text("keep")
    code, out = _export(capsys, checkpoint, tmp_path / "file" / "m.onnx", "--no-verify")
    assert code == 2 and out.err.startswith(f"graspstate export: error: {tmp_path / 'file'}")
    assert (tmp_path / "file").read_text() == "keep"


def test_models_with_cuda_but_no_gpu(capsys):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    assert main(["models", "compact_c3d", "--device", "cuda", "--repeats", "1"]) == 2
    assert capsys.readouterr().err == ("graspstate models: error: --device: 'cuda' was requested but torch sees "
                                       "no CUDA device; use cpu\n")
    assert main(["models", "compact_c3d", "--device", "gpu", "--repeats", "1"]) == 2
    assert "--device: 'gpu' is not a device torch knows" in capsys.readouterr().err
