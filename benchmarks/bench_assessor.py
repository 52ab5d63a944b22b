"""Per-tick latency of the streaming assessor, end to end, against the model forward alone.

A synthetic 30 Hz camera / 60 Hz tactile stream is fed through ``GraspStateAssessor``; each camera
tick's latency (``Assessment.latency_s``: resize of the new frame, window selection through
``data.windows``, normalisation, model forward, softmax) is compared with the bare forward pass of
the same model on a prepared window (the baseline, same run, same threads). Target: compact model
<= 10 ms per tick on this CPU.

    .venv/bin/python benchmarks/bench_assessor.py [--model compact_c3d] [--ticks 200] [--threads 1]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch

from graspstate.control.assessor import AssessorConfig, GraspStateAssessor
from graspstate.data.windows import WindowSpec
from graspstate.models import create_model

TARGET_MS = 10.0


def _percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default="compact_c3d")
    p.add_argument("--image-size", type=int, default=112)
    p.add_argument("--camera-size", type=int, default=224, help="side of the incoming camera frames (resized live)")
    p.add_argument("--length", type=int, default=5)
    p.add_argument("--ticks", type=int, default=200)
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (default 1: one window per tick is too small to gain from more, "
                        "and a control loop shares the CPU; 0 keeps torch's default)")
    args = p.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)

    spec = WindowSpec(length=args.length)
    model = create_model(args.model, length=args.length, image_size=args.image_size).eval()
    assessor = GraspStateAssessor(model, None, spec, AssessorConfig(time_units_per_second=1000.0))
    rng = np.random.default_rng(0)
    camera = rng.integers(0, 256, (8, args.camera_size, args.camera_size, 3), dtype=np.uint8)
    taxels = rng.integers(0, 256, (8, 4, 4, 3), dtype=np.uint8)

    latencies: list[float] = []
    tactile_t = 8.0
    for k in range(args.ticks + spec.span + 5):
        t = k * 1000.0 / 30.0
        while tactile_t < t:
            assessor.push_tactile(taxels[int(tactile_t) % 8], tactile_t)
            tactile_t += 1000.0 / 60.0
        out = assessor.push_visual(camera[k % 8], t)
        if out is not None and k > spec.span + 5:  # first few ticks warm the allocator up
            latencies.append(out.latency_s * 1000.0)

    visual, tactile = model.example_inputs(1)
    forward: list[float] = []
    with torch.inference_mode():
        for i in range(len(latencies) + 5):
            start = time.perf_counter()
            model(visual, tactile)
            if i >= 5:
                forward.append((time.perf_counter() - start) * 1000.0)

    tick_ms, fwd_ms = statistics.median(latencies), statistics.median(forward)
    print(f"model {args.model}  image {args.image_size}  camera {args.camera_size}px  window {spec.length} frames  "
          f"threads {torch.get_num_threads()}  ticks {len(latencies)}")
    print(f"assessor tick (end to end): median {tick_ms:.2f} ms  p95 {_percentile(latencies, 95):.2f} ms  "
          f"max {max(latencies):.2f} ms")
    print(f"baseline model forward    : median {fwd_ms:.2f} ms  p95 {_percentile(forward, 95):.2f} ms")
    print(f"ratio tick / forward: {tick_ms / fwd_ms:.2f}x  (overhead {tick_ms - fwd_ms:.2f} ms per tick)")
    verdict = "PASS" if tick_ms <= TARGET_MS else "FAIL"
    print(f"target median tick <= {TARGET_MS:.0f} ms: {verdict}")
    return 0 if verdict == "PASS" else 1


if __name__ == "__main__":
    raise SystemExit(main())
