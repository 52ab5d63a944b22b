"""Pieces of the loop without a dataset: checkpoints, logs, samplers, devices, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch.utils.data import Subset, TensorDataset

from graspstate.training import checkpoints as ckpt
from graspstate.training.distributed import DistContext, main_rank_first, resolve_device
from graspstate.training.logs import MetricsLogger, read_jsonl
from graspstate.training.loop import DatasetError, RunData, SkipSampler, check_run_data, dataset_labels


def _tensors(labels):
    n = len(labels)
    return TensorDataset(torch.zeros(n, 3, 5, 16, 16), torch.zeros(n, 3, 10, 4, 4), torch.tensor(labels))


def test_last_checkpoint_round_trip_restores_rng_and_refuses_other_models(tmp_path):
    torch.manual_seed(3)
    state = {"model": {"w": torch.ones(2)}, "optimizer": {}, "model_config": {"name": "m", "width": 4},
             "epoch": 1, "step": 5, "done": False, "rng": ckpt.capture_rng()}
    ckpt.save_last(tmp_path, state)
    expected = torch.rand(3)
    assert json.loads((tmp_path / "last.json").read_text()) == {"epoch": 1, "step": 5, "done": False}
    loaded = ckpt.load_last(tmp_path, {"name": "m", "width": 4})
    ckpt.restore_rng(loaded["rng"])
    assert torch.equal(torch.rand(3), expected)  # the RNG continues exactly where it was saved
    with pytest.raises(ckpt.CheckpointMismatchError, match=r"width: 4 -> 8"):
        ckpt.load_last(tmp_path, {"name": "m", "width": 8})
    (tmp_path / "last.pt").write_bytes(b"not a checkpoint")
    with pytest.raises(ckpt.CheckpointMismatchError, match="not a readable training checkpoint"):
        ckpt.load_last(tmp_path, {"name": "m", "width": 4})
    with pytest.raises(FileNotFoundError, match="no 'last' checkpoint"):
        ckpt.load_last(tmp_path / "nowhere", {})


def test_metrics_logger_rewrites_history_and_feeds_tensorboard_when_present(tmp_path):
    calls = []

    class FakeWriter:
        def add_scalar(self, tag, value, step):
            calls.append((tag, value, step))

        def flush(self):
            pass

        def close(self):
            calls.append("closed")

    logger = MetricsLogger(tmp_path, tensorboard_factory=lambda d: FakeWriter())
    history = [{"epoch": 1, "train_loss": 1.0, "val_f1": 0.5}]
    logger.write(history)
    history.append({"epoch": 2, "train_loss": 0.5, "val_f1": 0.7})
    logger.write(history)
    logger.close()
    assert read_jsonl(tmp_path / "metrics.jsonl") == history
    assert (tmp_path / "metrics.csv").read_text().splitlines() == ["epoch,train_loss,val_f1", "1,1.0,0.5", "2,0.5,0.7"]
    assert calls == [("train/loss", 1.0, 1), ("val/f1", 0.5, 1), ("train/loss", 0.5, 2), ("val/f1", 0.7, 2), "closed"]
    calls.clear()
    resumed = MetricsLogger(tmp_path, tensorboard_factory=lambda d: FakeWriter(), already_logged=2)
    resumed.write(history + [{"epoch": 3, "train_loss": 0.4, "val_f1": 0.8}])
    assert calls == [("train/loss", 0.4, 3), ("val/f1", 0.8, 3)]  # no duplicate points after a resume
    silent = MetricsLogger(tmp_path / "rank1", enabled=False, tensorboard_factory=lambda d: FakeWriter())
    silent.write(history)
    assert not (tmp_path / "rank1").exists()


def test_skip_sampler_drops_the_batches_already_done():
    assert list(SkipSampler([4, 2, 0, 3, 1], skip=2)) == [0, 3, 1]
    assert len(SkipSampler(range(5), 5)) == 0


def test_dataset_labels_without_decoding():
    ds = _tensors([0, 1, 2, 1])
    assert dataset_labels(ds).tolist() == [0, 1, 2, 1]
    assert dataset_labels(Subset(ds, [3, 0])).tolist() == [1, 0]


def test_run_data_checks_name_the_problem():
    full = _tensors([0, 1, 2])
    check_run_data(RunData(full, full, full))
    with pytest.raises(DatasetError, match="the test split is empty"):
        check_run_data(RunData(full, full, _tensors([])))
    with pytest.raises(DatasetError, match=r"1 \(appropriate\) missing from the training split"):
        check_run_data(RunData(_tensors([0, 2, 2]), full, full))


def test_device_choice_is_automatic_and_cuda_is_checked():
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert resolve_device("auto").type == expected
    assert resolve_device("cpu").type == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="device: .cuda. was requested but torch sees no CUDA device"):
            resolve_device("cuda")


def test_main_rank_first_is_a_plain_block_in_a_world_of_one():
    ran = []
    with main_rank_first(DistContext()):
        ran.append(1)
    assert ran == [1] and not DistContext().distributed and DistContext(1, 2).is_main is False


def test_stratified_fraction_is_seeded():
    from graspstate.training.data_setup import stratified_fraction

    ds = _tensors([0] * 10 + [1] * 10 + [2] * 2)
    a, b = stratified_fraction(ds, 0.3, 1), stratified_fraction(ds, 0.3, 1)
    assert a.indices == b.indices and np.bincount(dataset_labels(a)).tolist() == [3, 3, 1]
    assert stratified_fraction(ds, 1.0, 0) is ds


def test_prefetcher_keeps_order_raises_errors_and_stops_when_abandoned():
    import threading

    from graspstate.training.loop import Prefetcher

    assert list(Prefetcher(range(50), depth=3)) == list(range(50))

    def broken():
        yield 1
        raise OSError("disk gone")

    seen = []
    with pytest.raises(OSError, match="disk gone"):
        for item in Prefetcher(broken()):
            seen.append(item)
    assert seen == [1]
    before = threading.active_count()
    it = iter(Prefetcher(iter(range(10_000)), depth=2))
    assert next(it) == 0
    it.close()  # the consumer stops early: the filling thread must end too
    assert threading.active_count() <= before
