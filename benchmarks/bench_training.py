"""Training samples/s on this machine, and the share of step time spent waiting for data.

Writes a synthetic GSA-layout dataset (``--frames`` camera frames per case at ``--source-size``
pixels, like the real recordings), then runs the training loop's own ``train_step`` for:

- the compact model reading frames from the JPGs, batches made on demand (the baseline: the
  reference's way),
- the compact model reading from the packed uint8 cache: on demand, with the loop's background
  on demand (what ``graspstate train`` does on a CPU), with the loop's background prefetch (what it
  does beside a GPU with ``num_workers: 0``), and with one loader worker,
- C3D-VTFN (the paper's 78.5 M parameter network) reading from the cache on demand.

For each it prints samples/s, the ratio against the baseline and the share of wall time spent in
``next(loader)`` (target: < 10% with the cache). The machine may be shared: rerun for stable figures.

    .venv/bin/python benchmarks/bench_training.py            # 112x112, batch 8, as the paper
    .venv/bin/python benchmarks/bench_training.py --c3d-steps 0   # skip the slow C3D-VTFN row
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests.factories

from graspstate.data.layout import write_case  # noqa: E402
from graspstate.training.config import TrainConfig  # noqa: E402
from graspstate.training.data_setup import build_run_data, default_model_factory  # noqa: E402
from graspstate.training.loop import Prefetcher, make_train_loader, train_step  # noqa: E402
from tests.factories import DEFAULT_OBJECTS, case_name, make_recording  # noqa: E402


def write_dataset(root: Path, frames: int, source_size: int, cases_per_label: int) -> Path:
    for o, obj in enumerate(DEFAULT_OBJECTS):
        for label in range(3):
            for k in range(cases_per_label):
                rec = make_recording(label, frames, source_size, seed=o * 1009 + label * 101 + k)
                write_case(root, obj, case_name(label, k), rec)
    return root


def time_steps(config: TrainConfig, steps: int, prefetch: bool, warmup: int = 2) -> tuple[float, float, int]:
    """(samples/s, share of time waiting for data, samples) over ``steps`` training steps."""
    data = build_run_data(config, progress=False)
    torch.manual_seed(0)
    model = default_model_factory(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    scaler = torch.amp.GradScaler("cuda", enabled=False)
    loss_fn = nn.CrossEntropyLoss()
    order = torch.randperm(len(data.train), generator=torch.Generator().manual_seed(0)).tolist()
    indices = [order[i % len(order)] for i in range((steps + warmup) * config.batch_size)]  # random, wrapping
    device = torch.device("cpu")
    loader = make_train_loader(data.train, config.batch_size, indices, config.num_workers, device, 0)
    batches = iter(Prefetcher(loader) if prefetch else loader)
    for _ in range(warmup):
        train_step(model, next(batches), optimizer, scaler, loss_fn, device, False)
    waited = samples = 0.0
    start = time.perf_counter()
    for _ in range(steps):
        t0 = time.perf_counter()
        batch = next(batches)
        waited += time.perf_counter() - t0
        samples += train_step(model, batch, optimizer, scaler, loss_fn, device, False)[1]
    total = time.perf_counter() - start
    return samples / total, waited / total, int(samples)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    for flag, default, help_text in (
        ("--image-size", 112, "model input side (the paper's 112)"),
        ("--batch-size", 8, "the paper's 8"),
        ("--steps", 30, "timed steps of the compact model"),
        ("--c3d-steps", 3, "timed steps of C3D-VTFN (0: skip)"),
        ("--frames", 40, "camera frames per case (the real data has ~40)"),
        ("--source-size", 320, "camera frame side on disk"),
        ("--cases-per-label", 1, "cases per label and object (6 objects)"),
    ):
        p.add_argument(flag, type=int, default=default, help=help_text)
    args = p.parse_args(argv)

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, image {args.image_size}x{args.image_size}, "
          f"batch {args.batch_size}, CPU (shared machine: rerun for stable figures)")
    with tempfile.TemporaryDirectory() as tmp:
        root = write_dataset(Path(tmp) / "data", args.frames, args.source_size, args.cases_per_label)
        base = TrainConfig(model="compact_c3d", data=str(root), image_size=args.image_size,
                           batch_size=args.batch_size, device="cpu")
        cached = base.replace(cache_dir=str(Path(tmp) / "cache"))
        rows = [("compact_c3d, JPG decode, no prefetch (baseline)", base, args.steps, False),
                ("compact_c3d, uint8 cache (train on CPU)", cached, args.steps, False),
                ("compact_c3d, uint8 cache + prefetch (train on CUDA)", cached, args.steps, True),
                ("compact_c3d, uint8 cache, 1 loader worker", cached.replace(num_workers=1), args.steps, False)]
        if args.c3d_steps:
            rows.append(("c3d_vtfn, uint8 cache (train on CPU)", cached.replace(model="c3d_vtfn"),
                         args.c3d_steps, False))
        baseline = None
        print(f"{'setting':48s} {'samples/s':>10s} {'x baseline':>10s} {'data wait':>10s}")
        for name, config, steps, prefetch in rows:
            rate, wait, _ = time_steps(config, steps, prefetch)
            baseline = baseline or rate
            target = "  (target < 10%)" if config.cache_dir else ""
            print(f"{name:48s} {rate:10.1f} {rate / baseline:10.2f} {100 * wait:9.1f}%{target}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
