"""``graspstate evaluate`` on a finished run and ``graspstate sweep`` in the paper's table layout."""

from __future__ import annotations

import csv
import json

import pytest
from PIL import Image

from graspstate.training.api import train
from graspstate.training.checkpoints import CheckpointMismatchError
from graspstate.training.config import ConfigError, TrainConfig
from graspstate.training.evaluate import evaluate_run
from graspstate.training.sweep import TABLES, SweepScale, setting_config
from tests.factories import write_tiny_dataset
from tests.training.conftest import run_cli


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory, tiny_root, cache_dir):
    config = TrainConfig(model="compact_c3d", model_config={"width": 4}, data=str(tiny_root), image_size=16,
                         batch_size=4, epochs=1, cache_dir=str(cache_dir))
    out = tmp_path_factory.mktemp("runs") / "compact"
    train(config, out, progress=False)
    return out


def test_evaluate_cli_writes_json_markdown_and_png(finished_run):
    proc = run_cli("evaluate", "--run", str(finished_run), "--no-progress")
    assert "| f1 |" in proc.stdout and "GFLOPs" in proc.stdout
    report = json.loads((finished_run / "eval_test.json").read_text())
    m = report["metrics"]
    assert {"accuracy", "precision", "recall", "f1", "per_class", "confusion_normalized"} <= set(m)
    assert [c["name"] for c in m["per_class"]] == ["sliding", "appropriate", "excessive"]
    assert all(abs(sum(row) - 1) < 1e-9 for row in m["confusion_normalized"])
    # the run's own test score is reproduced from the saved split and stats
    assert m["f1"] == pytest.approx(json.loads((finished_run / "result.json").read_text())["test"]["f1"])
    cost = report["cost"]
    assert cost["params"] > 1000 and cost["flops"] > cost["params"] and cost["latency_ms"] > 0
    assert cost["params_m"] == pytest.approx(cost["params"] / 1e6)
    with Image.open(finished_run / "confusion_test.png") as img:
        assert img.format == "PNG"
    assert "sliding" in (finished_run / "eval_test.md").read_text()


def test_evaluate_other_split_and_refuse_mismatched_checkpoint(finished_run, tiny_root, tmp_path):
    moved = tmp_path / "moved"  # the data root given on the command line wins over the run's
    import shutil

    shutil.copytree(tiny_root, moved)
    report = evaluate_run(finished_run, data=moved, split="val", progress=False, latency_repeats=2)
    assert report["split"] == "val" and report["objects"] and (finished_run / "eval_val.md").is_file()
    shutil.rmtree(moved)
    with pytest.raises(Exception, match="moved"):
        evaluate_run(finished_run, data=moved, split="val", progress=False)

    copy = tmp_path / "copy"
    shutil.copytree(finished_run, copy)
    text = (copy / "config.yaml").read_text().replace("image_size: 16", "image_size: 32")
    (copy / "config.yaml").write_text(text)
    with pytest.raises(CheckpointMismatchError, match=r"image_size: 16 -> 32"):
        evaluate_run(copy, progress=False)
    with pytest.raises(ValueError, match="split: expected one of train, val, test"):
        evaluate_run(finished_run, split="dev", progress=False)
    with pytest.raises(FileNotFoundError, match="no config.yaml"):
        evaluate_run(tmp_path, progress=False)


def test_scale_parsing_and_capped_settings():
    assert SweepScale.parse("cpu").image_cap == 32
    scale = SweepScale.parse("epochs=2,fraction=0.5,image_cap=64")
    assert (scale.epochs, scale.data_fraction, scale.image_cap) == (2, 0.5, 64)
    with pytest.raises(ConfigError, match="cannot read 'speed=3'"):
        SweepScale.parse("speed=3")
    with pytest.raises(ConfigError, match="fraction"):
        SweepScale.parse("fraction=0")
    base = TrainConfig(model="compact_c3d")
    cfgs = [setting_config(base, TABLES["image-size"], s, scale) for s in TABLES["image-size"].settings]
    assert [c.image_size for c in cfgs] == [32, 64, 64, 64, 64] and {c.epochs for c in cfgs} == {2}
    tactile = setting_config(base, TABLES["modality"], "tactile", scale)
    assert tactile.model_config == {"modality": "tactile"} and tactile.data_fraction == 0.5


def test_sweep_cli_writes_tables_in_the_paper_layout(tmp_path, cache_dir):
    root = write_tiny_dataset(tmp_path / "data", image_size=16, n_visual=24)
    config = TrainConfig(model="compact_c3d", model_config={"width": 4}, image_size=16, batch_size=8)
    (tmp_path / "base.yaml").write_text(config.to_yaml())
    out = tmp_path / "sweep"
    proc = run_cli("sweep", "--table", "modality", "interval", "--data", str(root), "--out", str(out),
                   "--config", str(tmp_path / "base.yaml"), "--scale", "epochs=1,fraction=0.5,image_cap=16",
                   "--cache-dir", str(tmp_path / "cache"), "--no-progress", timeout=240)
    assert "scale 'epochs=1,fraction=0.5,image_cap=16'" in proc.stdout
    md = (out / "modality.md").read_text()
    lines = [line for line in md.splitlines() if line.startswith("|")]
    assert lines[0].split("|")[2:5] == [" tactile ", " visual ", " **fusion** "]
    assert [line.split("|")[1].strip() for line in lines[2:]] == ["Precision", "Recall", "F1", "Size"]
    assert "(70.30)" in lines[2] and "(99.98)" in lines[4] and "(78.53)" in lines[5]  # the paper's numbers
    rows = list(csv.reader((out / "interval.csv").open()))
    assert rows[0] == ["metric", "1 ours", "1 paper", "2 ours", "2 paper", "3 ours", "3 paper"]
    assert rows[3][0] == "F1" and rows[3][2] == "99.98" and 0 <= float(rows[3][1]) <= 100
    sizes = [float(v) for v in rows[4][1::2]]
    assert all(0 < s < 1 for s in sizes)  # the compact model: well under 1 M parameters
    for setting in ("tactile", "visual", "fusion"):
        assert (out / "modality" / f"confusion_{setting}.png").is_file()
        assert (out / "modality" / setting / "result.json").is_file()
    tactile_size, fusion_size = (float(v) for v in list(csv.reader((out / "modality.csv").open()))[4][1::4])
    assert tactile_size < fusion_size


def test_sweep_reuses_a_finished_column_and_redoes_a_changed_one(tmp_path):
    from graspstate.training.sweep import run_setting

    calls = []

    def fake_train(config, out, progress):
        calls.append(config.epochs)
        out.mkdir(parents=True)
        (out / "config.yaml").write_text(config.to_yaml())
        (out / "result.json").write_text(json.dumps({"test": {"f1": config.epochs / 10}}))

    config = TrainConfig(model="compact_c3d", epochs=2)
    assert run_setting(config, tmp_path / "col", fake_train, False)["test"]["f1"] == 0.2
    assert run_setting(config, tmp_path / "col", fake_train, False)["test"]["f1"] == 0.2
    assert calls == [2]  # the finished column was reused
    assert run_setting(config.replace(epochs=3), tmp_path / "col", fake_train, False)["test"]["f1"] == 0.3
    (tmp_path / "col" / "result.json").unlink()  # an interrupted column
    run_setting(config.replace(epochs=3), tmp_path / "col", fake_train, False)
    assert calls == [2, 3, 3]
