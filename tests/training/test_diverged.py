"""A diverging run stops with one clear error (exit 2) and never leaves a non-finite ``best``."""

from __future__ import annotations

import math

import pytest
import torch

from graspstate.cli import main
from graspstate.models import create_model
from graspstate.models.checkpoint import load_model, save_model
from graspstate.training.checkpoints import save_best
from graspstate.training.config import ConfigError, TrainConfig


@pytest.mark.parametrize("yaml_line, field", [("lr: .inf", "lr"), ("weight_decay: .inf", "weight_decay"),
                                              ("lr: .nan", "lr"), ("data_fraction: .nan", "data_fraction")])
def test_config_refuses_non_finite_numbers(tmp_path, capsys, yaml_line, field):
    (tmp_path / "run.yaml").write_text(f"model: compact_c3d\n{yaml_line}\n")
    code = main(["train", "--config", str(tmp_path / "run.yaml"), "--out", str(tmp_path / "run"), "--data", "x"])
    err = capsys.readouterr().err
    assert code == 2 and err.startswith(f"graspstate train: error: {tmp_path / 'run.yaml'}: TrainConfig.{field}: expected a finite") and err.count("\n") == 1
    assert not (tmp_path / "run").exists()


def test_augment_with_a_nan_is_refused_by_path():
    with pytest.raises(ConfigError, match=r"augment\.brightness: expected a finite number, got nan"):
        TrainConfig(model="compact_c3d", augment={"brightness": math.nan})


def test_huge_lr_stops_with_exit_2_and_no_non_finite_best(tiny_root, cache_dir, tmp_path, capsys):
    run = tmp_path / "run"
    code = main(["train", "--data", str(tiny_root), "--model", "compact_c3d", "--out", str(run), "--lr", "1e30",
                 "--epochs", "3", "--batch-size", "4", "--image-size", "16", "--cache-dir", str(cache_dir),
                 "--device", "cpu", "--no-progress"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1, err
    assert err.startswith(f"graspstate train: error: {run}: training diverged ") and "Lower lr (now 1e+30)" in err
    assert not (run / "result.json").exists()
    best = run / "best"
    if best.exists():  # an epoch before the divergence may have been good: it must be finite
        model = load_model(best)
        assert all(torch.isfinite(t).all() for t in model.state_dict().values() if t.is_floating_point())


def test_save_best_and_load_model_refuse_non_finite_weights(tmp_path):
    model = create_model("compact_c3d", image_size=16)
    good = save_best(tmp_path, model)
    with torch.no_grad():
        next(model.parameters()).fill_(float("nan"))
    with pytest.raises(ValueError, match="refusing to save a model with non-finite weights"):
        save_best(tmp_path, model)
    load_model(good)  # the good best is still there and loads
    save_model(model, tmp_path / "nan")  # written behind the run's back: refused on reading
    with pytest.raises(ValueError, match=r"model\.safetensors: 1 weight tensor\(s\) hold NaN or inf"):
        load_model(tmp_path / "nan")
