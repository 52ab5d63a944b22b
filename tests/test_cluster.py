"""``--executor ray``: the simulator and the sweep on a (local, 2-CPU) Ray cluster, one per module.

Ray's start-up costs seconds, so every test here shares one cluster, started by this process
(and stopped by it: nothing else on the machine is touched).
"""

from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from graspstate.sim.generate import GenerateOptions, simulate  # noqa: E402
from graspstate.training.config import TrainConfig  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
SIM = dict(trials_per_object=3, image_size=16, progress=False)


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster with 2 CPUs; its workers import graspstate from this checkout."""
    saved = {k: os.environ.get(k) for k in ("PYTHONPATH", "MUJOCO_GL")}
    os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO / "src"), str(REPO), saved["PYTHONPATH"]]))
    os.environ["MUJOCO_GL"] = saved["MUJOCO_GL"] or "egl"
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        yield ray.get_runtime_context().gcs_address
    finally:
        ray.shutdown()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


def _hashes(root: Path) -> dict[str, str]:
    """Every file a reader sees (hidden temporary folders of a killed writer excluded)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file() and not any(part.startswith(".") for part in p.parts[-4:])}


def test_simulate_on_ray_writes_the_bytes_of_a_local_run_and_resumes_after_the_driver_dies(cluster, tmp_path):
    local = tmp_path / "local"
    simulate(local, ["cake_box"], GenerateOptions(workers=2, **SIM))
    on_ray = tmp_path / "ray"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    driver = subprocess.Popen(
        [sys.executable, "-m", "graspstate", "simulate", "--out", str(on_ray), "--objects", "cake_box",
         "--trials-per-object", "3", "--image-size", "16", "--executor", "ray", "--address", cluster, "--no-progress"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=env, cwd=REPO)
    deadline = time.monotonic() + 180
    cases = lambda: [p for p in (on_ray / "cake_box").glob("[!.]*") if p.is_dir()]  # noqa: E731
    while not (on_ray / "cake_box").is_dir() or not cases():
        assert driver.poll() is None, f"driver exited before any case was written: {driver.stderr.read()[-2000:]}"
        assert time.monotonic() < deadline, "no case written in time"
        time.sleep(0.05)
    driver.send_signal(signal.SIGKILL)  # mid-run: the other trials are still on the cluster
    driver.wait(timeout=30)
    assert driver.returncode == -signal.SIGKILL and len(cases()) < 3
    rows = simulate(on_ray, ["cake_box"], GenerateOptions(executor="ray", address=cluster, **SIM))
    assert len(rows) == 3
    assert _hashes(on_ray) == _hashes(local)
    assert {p.relative_to(local).parts[0] for p in local.rglob("*.jpg")} == {"cake_box"}


def _fake_train(config, out, progress):
    """A column's run without training: records the resources its Ray task was given."""
    out.mkdir(parents=True)
    (out / "config.yaml").write_text(config.to_yaml())
    resources = ray.get_runtime_context().get_assigned_resources()
    test = {"precision": 0.5, "recall": 0.5, "f1": config.interval / 10, "confusion": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
            "resources": resources, "pid": os.getpid()}
    (out / "result.json").write_text(json.dumps({"test": test}))


def test_sweep_on_ray_runs_each_setting_as_a_task_with_its_own_request(cluster, tmp_path):
    from graspstate.training.sweep import sweep

    base = TrainConfig(model="compact_c3d", model_config={"width": 4}, image_size=16)
    written = sweep(base, ["interval"], tmp_path / "sweep", progress=False, train_fn=_fake_train,
                    executor="ray", address=cluster, task_cpus=1)
    results = [json.loads((tmp_path / "sweep" / "interval" / str(s) / "result.json").read_text())["test"]
               for s in (1, 2, 3)]
    assert all(r["resources"] == {"CPU": 1.0} for r in results)
    assert os.getpid() not in {r["pid"] for r in results}  # trained on the cluster's workers
    rows = [line for line in written["interval"].read_text().splitlines() if line.startswith("| F1")]
    assert [cell.split()[0] for cell in rows[0].split("|")[2:5]] == ["10.00", "20.00", "30.00"]
