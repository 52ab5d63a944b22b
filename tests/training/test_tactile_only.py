"""Training, evaluating and sweeping on tactile-only (raw-tactile CSV) datasets (issue 10)."""

from __future__ import annotations

import json

import pytest

from graspstate.training.api import train
from graspstate.training.config import TrainConfig
from graspstate.training.evaluate import evaluate_run
from graspstate.training.loop import DatasetError
from tests.data.test_tactile_only import write_csv_tree
from tests.training.conftest import run_cli


def _config(root, **changes) -> TrainConfig:
    base = dict(model="compact_c3d", model_config={"width": 4, "modality": "tactile"}, data=str(root),
                image_size=16, batch_size=8, epochs=1, test_count=1, val_count=1, tactile_norm="window",
                device="cpu", amp=False)
    return TrainConfig(**{**base, **changes})


@pytest.fixture(scope="module")
def csv_run(tmp_path_factory):
    root = write_csv_tree(tmp_path_factory.mktemp("csv") / "data")
    out = tmp_path_factory.mktemp("runs") / "tactile"
    result = train(_config(root), out, progress=False)
    return root, out, result


def test_a_tactile_only_model_trains_on_a_csv_tree(csv_run):
    _, out, result = csv_run
    assert (out / "result.json").is_file() and result.best_epoch == 1
    assert json.loads((out / "stats.json").read_text())["tactile_norm"] == "window"
    assert 0.0 <= result.test.f1 <= 1.0


def test_evaluate_scores_a_run_on_another_dataset_per_object(csv_run, tmp_path):
    _, out, _ = csv_run
    other = write_csv_tree(tmp_path / "other", objects=("real_a", "real_b"), seed=5)
    report = evaluate_run(out, other, progress=False, latency_repeats=1)
    assert report["split"] == "all" and set(report["per_object"]) == {"real_a", "real_b"}
    assert sum(m["count"] for m in report["per_object"].values()) == report["metrics"]["count"]
    md = (out / "eval_other.md").read_text()
    assert "| real_a |" in md and (out / "eval_other.json").is_file()


def test_a_camera_model_on_a_csv_tree_is_refused_before_writing(csv_run, tmp_path):
    root, _, _ = csv_run
    out = tmp_path / "fusion"
    with pytest.raises(DatasetError, match=r"tactile-only dataset .* modality 'fusion'"):
        train(_config(root, model_config={"width": 4, "modality": "fusion"}), out, progress=False)
    assert not out.exists()


def test_sweep_modality_runs_the_tactile_column_on_a_csv_tree(csv_run, tmp_path):
    root, _, _ = csv_run
    (tmp_path / "base.yaml").write_text(_config(root, data=None, model_config={"width": 4}).to_yaml())
    out = tmp_path / "sweep"
    run_cli("sweep", "--table", "modality", "--data", str(root), "--out", str(out), "--config",
            str(tmp_path / "base.yaml"), "--scale", "epochs=1,fraction=1.0,image_cap=16", "--no-progress", timeout=240)
    md = (out / "modality.md").read_text()
    f1 = next(line for line in md.splitlines() if line.startswith("| F1"))
    cells = [c.strip() for c in f1.split("|")[2:5]]
    assert not cells[0].startswith("n/a") and cells[1].startswith("n/a") and cells[2].startswith("n/a")
    assert "not run (no camera stream in this dataset)" in md
    assert (out / "modality" / "tactile" / "result.json").is_file() and not (out / "modality" / "visual").exists()
