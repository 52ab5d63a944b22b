"""Windows/s served from the JPGs vs from the packed uint8 cache, measured in the same run.

Writes a synthetic GSA-layout dataset (camera frames of ``--source-size`` pixels, ~40 camera and
~80 tactile frames per case like the real data), then times ``GSAWindowDataset[k]`` over a random
order of windows for both paths at ``--image-size``. Target: >= 5,000 windows/s from the cache at
112x112 and >= 20x the JPG path.

    .venv/bin/python benchmarks/bench_data_cache.py
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.factories

from graspstate.data.dataset import GSAWindowDataset  # noqa: E402
from graspstate.data.layout import write_case  # noqa: E402
from graspstate.data.windows import WindowSpec  # noqa: E402
from tests.factories import case_name, make_recording  # noqa: E402


def windows_per_second(ds: GSAWindowDataset, seconds: float, seed: int = 0) -> tuple[float, int]:
    """Random-order ``ds[k]`` for about ``seconds``; returns (windows/s, windows served)."""
    order = np.random.default_rng(seed).permutation(len(ds))
    n, start = 0, time.perf_counter()
    while True:
        for k in order:
            ds[int(k)]
            n += 1
            if n % 64 == 0 and time.perf_counter() - start >= seconds:
                return n / (time.perf_counter() - start), n


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image-size", type=int, default=112)
    p.add_argument("--source-size", type=int, default=320, help="camera frame size on disk (square)")
    p.add_argument("--objects", type=int, default=2)
    p.add_argument("--cases-per-label", type=int, default=2)
    p.add_argument("--frames", type=int, default=40, help="camera frames per case")
    p.add_argument("--seconds", type=float, default=3.0, help="timing per path")
    args = p.parse_args(argv)
    torch.set_num_threads(1)

    with tempfile.TemporaryDirectory() as tmp:
        root, cache = Path(tmp) / "gsa", Path(tmp) / "cache"
        for o in range(args.objects):
            for label in range(3):
                for k in range(args.cases_per_label):
                    rec = make_recording(label, args.frames, args.source_size, seed=o * 100 + label * 10 + k)
                    write_case(root, f"obj{o}", case_name(label, k), rec)
        spec = WindowSpec(5, 1)
        jpg = GSAWindowDataset(root, spec=spec, image_size=args.image_size, progress=False)
        t0 = time.perf_counter()
        cached = GSAWindowDataset(root, spec=spec, image_size=args.image_size, cache_dir=cache, progress=False)
        build_s = time.perf_counter() - t0
        for k in range(len(jpg)):  # both paths serve the same windows
            assert torch.equal(jpg[k][0], cached[k][0]) and torch.equal(jpg[k][1], cached[k][1])
            if k >= 20:
                break
        jpg_rate, jpg_n = windows_per_second(jpg, args.seconds)
        cache_rate, cache_n = windows_per_second(cached, args.seconds)

    print(f"dataset: {len(jpg)} windows in {jpg.report.cases} cases, camera {args.source_size}x{args.source_size} "
          f"-> {args.image_size}x{args.image_size}, window length 5, one thread")
    print(f"cache build (decode every frame once): {build_s:.2f} s")
    print(f"from JPGs : {jpg_rate:9.1f} windows/s ({jpg_n} windows)")
    print(f"from cache: {cache_rate:9.1f} windows/s ({cache_n} windows)")
    print(f"ratio     : {cache_rate / jpg_rate:9.1f}x  (targets: >= 5000 windows/s from the cache, >= 20x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
