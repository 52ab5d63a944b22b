"""Kill a real training process mid-epoch, resume it, and end bit-identical to an uninterrupted run."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest
import torch

from graspstate.training.api import train
from graspstate.training.logs import read_jsonl
from tests.training.conftest import REPO, run_cli


def _comparable(history):
    return [{k: v for k, v in r.items() if k != "seconds"} for r in history]


def test_killed_mid_epoch_then_resumed_matches_an_uninterrupted_run(tiny_config, tmp_path):
    config = tiny_config.replace(epochs=2, checkpoint_every_steps=1, seed=7)
    config_file = tmp_path / "run.yaml"
    config_file.write_text(config.to_yaml())
    # how often `last` is written does not change the training itself
    reference = train(config.replace(checkpoint_every_steps=0), tmp_path / "reference", progress=False)

    out = tmp_path / "interrupted"
    info = out / "checkpoints" / "last.json"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src")}
    proc = subprocess.Popen([sys.executable, "-m", "graspstate", "train", "--config", str(config_file),
                             "--out", str(out), "--no-progress"], env=env, cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    seen = None
    deadline = time.monotonic() + 90
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                seen = json.loads(info.read_text())
            except (OSError, json.JSONDecodeError):
                seen = None
            if seen and seen["epoch"] >= 1 and seen["step"] >= 2:  # inside the second epoch
                proc.send_signal(signal.SIGKILL)
                break
            time.sleep(0.002)
    finally:
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL, f"not killed mid-run (rc {proc.returncode}, last seen {seen})"
    at_kill = json.loads(info.read_text())
    assert at_kill["step"] > 0 and not at_kill["done"], at_kill  # the checkpoint is a mid-epoch one
    assert not (out / "result.json").exists()

    run_cli("train", "--out", str(out), "--resume", "--no-progress")

    ours = torch.load(out / "checkpoints" / "last.pt", weights_only=False)["model"]
    theirs = torch.load(tmp_path / "reference" / "checkpoints" / "last.pt", weights_only=False)["model"]
    assert ours.keys() == theirs.keys()
    for key in ours:
        assert torch.equal(ours[key], theirs[key]), key
    assert _comparable(read_jsonl(out / "metrics.jsonl")) == _comparable(reference.history)
    result = json.loads((out / "result.json").read_text())
    assert result["test"] == reference.test.to_dict()
    assert result["best_epoch"] == reference.best_epoch
