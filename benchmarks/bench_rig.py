"""``live`` against the twin vs the in-process closed loop, on the same run, in the same process run.

Prints, per controller and start, the success rates of ``graspstate control``'s in-process batch and
of ``live`` through the twin's sockets (the twin in its own process), and the loop tick (sensor
data in -> command sent) of both: median and p95, and the ratio live / in-process.

    MUJOCO_GL=egl python benchmarks/bench_rig.py --run runs/demo/runs/fusion       # a trained run
    MUJOCO_GL=egl python benchmarks/bench_rig.py --starts sliding --controllers adaptive   # smaller

Without ``--run`` it uses an untrained compact model (random weights, 48 px): the decisions are
then arbitrary but identical inputs must still give identical decisions both ways, and the tick
times are those of the compact model.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from graspstate.control.experiments import DEFAULT_CONTROLLERS, STARTS, ExperimentConfig, run_batch  # noqa: E402
from graspstate.rig.config import RigConfig  # noqa: E402
from graspstate.rig.live import run_live  # noqa: E402
from graspstate.sim.trial import TrialConfig  # noqa: E402

DEMO_TRIAL = {"random_colours": 1.0, "size_jitter": 0.1}  # the demo's simulated trials (app/demo.py)


def untrained_run():
    import torch

    from graspstate.data.normalize import ChannelStats
    from graspstate.data.windows import WindowSpec
    from graspstate.models import create_model
    from graspstate.runs import Run

    torch.manual_seed(0)
    model = create_model("compact_c3d", image_size=48, width=8).eval()
    return Run(Path("untrained"), model, ChannelStats.identity(), WindowSpec(model.cfg.length), ("tofu_box", "yogurt_cup", "bath_sponge"))


def start_twin(tmp: Path, trial: dict, image_size: int):
    cfg = tmp / "twin.yaml"
    cfg.write_text(json.dumps({"twin": {"xela_port": 0, "modbus_port": 0, "camera_port": 0, "arm_port": 0,
                                        "image_size": image_size, "trial": trial}}))
    ports = tmp / "ports.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    proc = subprocess.Popen([sys.executable, "-m", "graspstate", "twin", "--config", str(cfg), "--ports-file", str(ports)],
                            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    while not ports.exists():
        if proc.poll() is not None:
            raise SystemExit(f"the twin did not start: {proc.stderr.read()}")
        time.sleep(0.05)
    return proc, cfg, json.loads(ports.read_text())


def stats(values) -> tuple[float, float]:
    a = np.asarray(values, dtype=float)
    return float(np.median(a)), float(np.percentile(a, 95))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run", help="a trained run folder (default: an untrained compact model)")
    ap.add_argument("--objects", nargs="*", help="default: the run's held-out objects")
    ap.add_argument("--starts", nargs="*", default=list(STARTS))
    ap.add_argument("--controllers", nargs="*", default=list(DEFAULT_CONTROLLERS))
    ap.add_argument("--out", default=None, help="where both write their PNG/JSON (default: a temporary folder)")
    args = ap.parse_args()

    from graspstate.runs import load_run

    run = load_run(args.run) if args.run else untrained_run()
    image_size = run.model.cfg.image_size
    objects = args.objects or list(run.test_objects)
    config = ExperimentConfig()
    out = Path(args.out or tempfile.mkdtemp(prefix="bench_rig_"))
    t = time.perf_counter()
    ref = run_batch(run.path, objects, args.starts, args.controllers, out / "control", config,
                    TrialConfig(**DEMO_TRIAL), progress=False, loaded=run)
    in_process_s = time.perf_counter() - t
    ref_ticks = []
    for obj in objects:
        for start in args.starts:
            for tr in json.loads((out / "control" / f"{obj}_{start}.json").read_text()):
                ref_ticks += tr["tick_ms"]
    proc, cfg_path, ports = start_twin(out, DEMO_TRIAL, image_size)
    try:
        rig = RigConfig.from_yaml(cfg_path).with_twin_ports(ports)
        t = time.perf_counter()
        live = run_live(rig, run, objects, args.starts, args.controllers, out / "live", config)
        live_s = time.perf_counter() - t
    finally:
        proc.terminate()  # SIGTERM: a twin started from a background shell ignores SIGINT
        proc.wait(timeout=30)
    live_ticks = [x for tr in json.loads((out / "live" / "live.json").read_text())["traces"] for x in tr["tick_ms"]]

    print(f"objects {', '.join(objects)}; model {run.path} ({image_size} px); twin in its own process\n")
    print("| controller | start | trials | success in-process | success live (twin) | differing trials |")
    print("|---|---|---|---|---|---|")
    ref_rows = {(r["controller"], r["start"], r["object"]): r["success"] for r in ref["trials"]}
    live_rows = {(r["controller"], r["start"], r["object"]): r["success"] for r in live["trials"]}
    worst = 0
    for s in ref["summary"]:
        keys = [k for k in ref_rows if k[:2] == (s["controller"], s["start"])]
        lv = [live_rows.get(k) for k in keys]
        diff = sum(1 for k in keys if live_rows.get(k) != ref_rows[k])
        worst = max(worst, abs(sum(map(bool, lv)) - sum(ref_rows[k] for k in keys)))
        print(f"| {s['controller']} | {s['start']} | {len(keys)} | {100 * s['success_rate']:.0f} % | "
              f"{100 * np.mean([bool(v) for v in lv]):.0f} % | {diff} |")
    (m_ref, p_ref), (m_live, p_live) = stats(ref_ticks), stats(live_ticks)
    print(f"\nsuccess counts differ by at most {worst} trial(s) per controller and start")
    print(f"loop tick, in-process (sim data -> command): median {m_ref:.2f} ms, p95 {p_ref:.2f} ms ({len(ref_ticks)} ticks)")
    print(f"loop tick, live via the twin (frame in -> grip sent): median {m_live:.2f} ms, p95 {p_live:.2f} ms "
          f"({len(live_ticks)} ticks); p95 ratio live / in-process {p_live / p_ref:.2f}x; target p95 <= 33 ms: "
          f"{'met' if p_live <= 33 else 'NOT met'}")
    print(f"wall time: in-process {in_process_s:.0f} s, live {live_s:.0f} s; twin late ticks {live['twin']['late_ticks']} "
          f"of {live['twin']['ticks']}; outputs in {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
