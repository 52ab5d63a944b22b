"""End-to-end training on a tiny generated dataset: run folder contents, selection on validation,
early stopping, test scored once, and the errors for bad runs."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from graspstate.data.splits import Split
from graspstate.models.checkpoint import load_model
from graspstate.training import loop
from graspstate.training.api import train
from graspstate.training.checkpoints import CheckpointMismatchError
from graspstate.training.config import ConfigError
from graspstate.training.logs import read_jsonl
from graspstate.training.metrics import compute_metrics


def test_train_writes_a_complete_run_folder(tiny_config, tmp_path):
    out = tmp_path / "run"
    result = train(tiny_config, out, progress=False)
    for name in ("config.yaml", "split.json", "stats.json", "metrics.jsonl", "metrics.csv", "result.json",
                 "confusion_test.png", "checkpoints/last.pt", "checkpoints/last.json", "best/model.safetensors"):
        assert (out / name).is_file(), name
    split = Split.load(out / "split.json")
    assert split.test == ("cesbon", "nongf1", "songsu") and not set(split.val) & set(split.test)
    history = read_jsonl(out / "metrics.jsonl")
    assert [r["epoch"] for r in history] == [1, 2]
    assert (out / "metrics.csv").read_text().splitlines()[0].startswith("epoch,train_loss")
    best = max(history, key=lambda r: r["val_f1"])
    assert result.best_epoch == best["epoch"] and result.best_val["f1"] == best["val_f1"]
    saved = json.loads((out / "result.json").read_text())
    assert saved["test"]["f1"] == pytest.approx(result.test.f1) and saved["world_size"] == 1
    model = load_model(out / "best")
    assert model.config["length"] == 5 and model.config["image_size"] == 16 and model.config["width"] == 4
    assert not [p for p in out.rglob(".*")], "temporary files left behind"
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    assert [e.value for e in events.Scalars("train/loss")] == pytest.approx([r["train_loss"] for r in history])
    assert [e.step for e in events.Scalars("val/f1")] == [1, 2]


def test_tensorboard_can_be_switched_off(tiny_config, tmp_path):
    train(tiny_config.replace(epochs=1, tensorboard=False), tmp_path / "run", progress=False)
    assert (tmp_path / "run" / "metrics.jsonl").is_file() and not (tmp_path / "run" / "tensorboard").exists()


class _ScriptedValidation:
    """Replaces validation with a fixed F1 sequence, recording the weights seen at each epoch."""

    def __init__(self, f1s):
        self.f1s, self.weights = list(f1s), []

    def __call__(self, trainer):
        self.weights.append({k: v.clone() for k, v in trainer.model.state_dict().items()})
        f1 = self.f1s[len(self.weights) - 1]
        good = round(f1 * 10)
        return compute_metrics([0] * 10 + [1] * 10, [0] * good + [1] * (10 - good) + [1] * 10)


def test_selection_and_early_stopping_use_validation_and_test_runs_once(tiny_config, tmp_path, monkeypatch):
    script = _ScriptedValidation([0.5, 0.8, 0.6, 0.6, 0.9])
    monkeypatch.setattr(loop.Trainer, "_validate", lambda self: script(self))
    scored = []
    original = loop.score_dataset

    def spy(model, ds, *args, **kwargs):
        scored.append(args[4])  # the progress-bar label: "validate" or "test"
        return original(model, ds, *args, **kwargs)

    monkeypatch.setattr(loop, "score_dataset", spy)
    result = train(tiny_config.replace(epochs=5, patience=2), tmp_path / "run", progress=False)
    assert len(script.weights) == 4 and result.stopped_early  # epochs 3 and 4 did not beat epoch 2
    assert result.best_epoch == 2
    assert scored == ["test"]  # scored once, after training; validation was the script
    best = load_model(tmp_path / "run" / "best").state_dict()
    # best holds the weights validated at epoch 2 (the script saw them just before scoring)
    for key, value in script.weights[1].items():
        assert torch.equal(best[key], value), key


def test_empty_split_is_a_clear_error(tiny_config, tmp_path):
    with pytest.raises(loop.DatasetError, match=r"the val split is empty \(0 windows\)"):
        train(tiny_config.replace(val_count=0), tmp_path / "run", progress=False)


def test_class_missing_from_training_split_is_a_clear_error(tiny_root, tiny_config, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(tiny_root, root)
    for obj in ("appbox", "songsu"):  # the training and validation objects of the split below
        for case in (root / obj).iterdir():
            if case.name.endswith("_2"):
                shutil.rmtree(case)
    config = tiny_config.replace(data=str(root), cache_dir=None, val_count=1)
    with pytest.raises(loop.DatasetError, match=r"class\(es\) 2 \(excessive\) missing from the training split"):
        train(config.replace(test_objects=["baisui", "bingho", "cesbon", "nongf1"]), tmp_path / "run",
              progress=False)


def test_existing_run_is_not_overwritten_and_mismatched_resume_is_refused(tiny_config, tmp_path):
    out = tmp_path / "run"
    train(tiny_config.replace(epochs=1), out, progress=False)
    with pytest.raises(FileExistsError, match="--resume"):
        train(tiny_config.replace(epochs=1), out, progress=False)
    with pytest.raises(CheckpointMismatchError, match=r"width: 4 -> 8"):
        train(tiny_config.replace(epochs=2, model_config={"width": 8}), out, resume=True, progress=False)
    with pytest.raises(CheckpointMismatchError, match=r"lr: 0.0001 -> 0.01"):
        train(tiny_config.replace(epochs=2, lr=0.01), out, resume=True, progress=False)
    # more epochs is a legitimate change: it continues where the run stopped
    result = train(tiny_config.replace(epochs=2), out, resume=True, progress=False)
    assert [r["epoch"] for r in result.history] == [1, 2]


def test_model_config_contradicting_the_data_is_refused(tiny_config, tmp_path):
    with pytest.raises(ConfigError, match="model_config.image_size=32 contradicts image_size=16"):
        train(tiny_config.replace(model_config={"image_size": 32}), tmp_path / "run", progress=False)


def test_data_fraction_keeps_every_class(tiny_config):
    from graspstate.training.data_setup import build_run_data

    full = build_run_data(tiny_config, progress=False)
    small = build_run_data(tiny_config.replace(data_fraction=0.1), progress=False)
    assert len(small.train) < len(full.train)
    assert set(loop.dataset_labels(small.train).tolist()) == {0, 1, 2}
    assert np.isclose(len(small.test), sum(np.ceil(0.1 * np.bincount(loop.dataset_labels(full.test)))))


def test_start_offset_skips_frames_of_every_case_or_of_named_objects(tiny_config):
    from graspstate.training.data_setup import build_run_data

    def windows_per_case(data):  # {(split, case key): windows}, every split
        out = {}
        for name in ("train", "val", "test"):
            ds = getattr(data, name)
            for k, source in enumerate(ds.sources):
                out[name, source.ref.key, source.ref.object] = int((ds.window_case == k).sum())
        return out

    full = windows_per_case(build_run_data(tiny_config, progress=False))
    skipped = windows_per_case(build_run_data(tiny_config.replace(start_offset=2), progress=False))
    assert skipped == {k: v - 2 for k, v in full.items()}  # evaluation splits too, not only training
    one = sorted({k[2] for k in full})[0]
    named = windows_per_case(build_run_data(tiny_config.replace(start_offset={one: 3}), progress=False))
    assert named == {k: v - (3 if k[2] == one else 0) for k, v in full.items()}
    stepped = windows_per_case(build_run_data(tiny_config.replace(interval=2), progress=False))
    assert stepped == {k: (v + 1) // 2 for k, v in full.items()}  # window-step: every other start


def test_augment_applies_to_training_windows_only(tiny_config, tmp_path, monkeypatch):
    from graspstate.data.dataset import AugmentedWindows

    seen = {}
    original = loop.Trainer._final_test

    def record(self):
        seen.update(train=self.data.train, val=self.data.val, test=self.data.test, epoch=self.data.train.epoch)
        return original(self)

    monkeypatch.setattr(loop.Trainer, "_final_test", record)
    result = train(tiny_config.replace(augment={"shift": 0.1}), tmp_path / "run", progress=False)
    assert isinstance(seen["train"], AugmentedWindows) and seen["epoch"] == 1  # re-drawn each epoch
    assert not isinstance(seen["val"], AugmentedWindows) and not isinstance(seen["test"], AugmentedWindows)
    # evaluation is never augmented: scoring the best model again gives the recorded test metrics
    from graspstate.training.evaluate import evaluate_run

    again = evaluate_run(tmp_path / "run", split="test", progress=False)
    assert again["metrics"]["f1"] == pytest.approx(result.test.f1)


def test_tactile_redraw_needs_the_pad_from_above_and_wraps_the_training_split(tiny_config, tmp_path, monkeypatch):
    from graspstate.config import ConfigError
    from graspstate.data.dataset import AugmentedWindows

    with pytest.raises(ConfigError, match="tactile_redraw.*PadRedraw.for_dataset"):
        train(tiny_config.replace(tactile_redraw=0.5), tmp_path / "bare", progress=False)

    class NeverRedraws:  # the plumbing only; sim.sensors.PadRedraw is tested with the simulator
        history_frames = 0

        def __init__(self, share):
            self.share = 0.0  # no window is redrawn, so the tiny dataset needs no true forces

    asked, seen = [], {}
    original = loop.Trainer._final_test
    monkeypatch.setattr(loop.Trainer, "_final_test", lambda self: (seen.update(train=self.data.train), original(self))[1])
    train(tiny_config.replace(tactile_redraw=0.5), tmp_path / "run", progress=False,
          tactile_redraw=lambda root, share: (asked.append((root, share)), NeverRedraws(share))[1])
    assert asked == [(tiny_config.data, 0.5)]
    assert isinstance(seen["train"], AugmentedWindows) and isinstance(seen["train"].tactile, NeverRedraws)
    assert seen["train"].augment is None  # tiny_config has no visual augment
