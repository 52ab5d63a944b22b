"""``torchrun --nproc_per_node=2 -m graspstate train`` on the CPU (gloo): two ranks, one writer."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

from graspstate.training.data_setup import build_run_data
from graspstate.training.logs import read_jsonl
from tests.training.conftest import REPO


def test_two_cpu_processes_train_with_a_distributed_sampler(tiny_config, tmp_path):
    config = tiny_config.replace(epochs=1)
    config_file = tmp_path / "run.yaml"
    config_file.write_text(config.to_yaml())
    out = tmp_path / "ddp"
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
         "-m", "graspstate", "train", "--config", str(config_file), "--out", str(out), "--no-progress"],
        capture_output=True, text=True, timeout=150, env=env, cwd=REPO)
    assert proc.returncode == 0, proc.stderr[-3000:]
    result = json.loads((out / "result.json").read_text())
    assert result["world_size"] == 2
    history = read_jsonl(out / "metrics.jsonl")
    assert len(history) == 1  # one writer: a second rank would have rewritten or duplicated it
    train_windows = len(build_run_data(config, progress=False).train)
    assert history[0]["train_windows_per_rank"] == math.ceil(train_windows / 2)  # each rank saw half
    assert proc.stdout.count("best epoch") == 1  # only rank 0 reports
    assert not [p for p in out.rglob(".*")]
