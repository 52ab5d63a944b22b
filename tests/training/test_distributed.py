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


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _two_nodes(config_file, tmp_path, *extra: str) -> None:
    """``torchrun --nnodes 2`` twice on loopback (one process per "node"), each with its own --out."""
    env = {**os.environ, "PYTHONPATH": str(REPO / "src"), "OMP_NUM_THREADS": "1"}
    port = str(_free_port())
    procs = [subprocess.Popen(
        [sys.executable, "-m", "torch.distributed.run", "--nnodes=2", "--nproc_per_node=1", f"--node_rank={node}",
         "--master_addr=127.0.0.1", f"--master_port={port}",
         "-m", "graspstate", "train", "--config", str(config_file), "--out", str(tmp_path / f"node{node}"),
         "--no-progress", *extra],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO) for node in (0, 1)]
    for node, proc in enumerate(procs):
        try:
            _, err = proc.communicate(timeout=200)
        except subprocess.TimeoutExpired:
            for p in procs:
                p.kill()
            raise AssertionError(f"node {node} hung")
        assert proc.returncode == 0, f"node {node}: {err[-3000:]}"


def test_two_nodes_with_node_local_folders_train_resume_and_agree(tiny_config, tmp_path):
    """Rank 0's folder is the run: the other node resumes from the checkpoint rank 0 sends it."""
    import torch

    from graspstate.models.checkpoint import load_model
    from graspstate.training.loop import score_dataset

    config = tiny_config.replace(epochs=1, patience=0)
    config_file = tmp_path / "run.yaml"
    config_file.write_text(config.to_yaml())
    _two_nodes(config_file, tmp_path)
    node0, node1 = tmp_path / "node0", tmp_path / "node1"
    assert len(read_jsonl(node0 / "metrics.jsonl")) == 1
    assert not (node1 / "checkpoints").exists()  # nothing written on the second node
    _two_nodes(config_file, tmp_path, "--resume", "--epochs", "2")
    history = read_jsonl(node0 / "metrics.jsonl")
    assert [r["epoch"] for r in history] == [1, 2] and json.loads((node0 / "result.json").read_text())["world_size"] == 2
    data = build_run_data(config, progress=False)
    assert history[1]["train_windows"] == 2 * math.ceil(len(data.train) / 2)  # summed over both ranks
    # validation was sharded and gathered: the logged F1 is the whole split's
    best = load_model(node0 / "best")
    with torch.no_grad():
        whole = score_dataset(best, data.val, 8, torch.device("cpu"))
    assert history[json.loads((node0 / "result.json").read_text())["best_epoch"] - 1]["val_f1"] == whole.f1
