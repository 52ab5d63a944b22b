"""What the pad redraw (``TrainConfig.tactile_redraw``) costs per training window, against the plain window.

Serves the training windows of a generated dataset as the tactile variant's training loop does
(``AugmentedWindows`` over a tactile-only ``GSAWindowDataset``), once as stored (the baseline, same
run) and once with every window's tactile frames encoded again by a freshly drawn pad
(``sim.sensors.PadRedraw``, share 1). Prints the time per window of both and the ratio.

    .venv/bin/python benchmarks/bench_tactile_redraw.py SIM_ROOT [--objects N] [--windows 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from graspstate.data.dataset import AugmentedWindows, GSAWindowDataset
from graspstate.data.layout import list_cases
from graspstate.data.windows import WindowSpec
from graspstate.sim.sensors import PadRedraw


def _per_window_ms(ds, windows: np.ndarray) -> float:
    start = time.perf_counter()
    for k in windows:
        ds[int(k)]
    return 1000.0 * (time.perf_counter() - start) / len(windows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("root", help="a dataset made by `graspstate simulate` (the demo's data/sim-<hash>)")
    p.add_argument("--objects", type=int, default=3, help="objects loaded (the first N by name)")
    p.add_argument("--windows", type=int, default=2000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    objects = sorted({ref.object for ref in list_cases(args.root)})[: args.objects]
    ds = GSAWindowDataset(args.root, objects, WindowSpec(5, 1), image_size=48, load_visual=False, progress=False)
    windows = np.random.default_rng(args.seed).integers(0, len(ds), args.windows)
    plain = AugmentedWindows(ds, None, args.seed, ds.labels)
    redrawn = AugmentedWindows(ds, None, args.seed, ds.labels, tactile=PadRedraw.for_dataset(args.root, 1.0))
    for view in (plain, redrawn):  # warm: decode every case's tactile JPGs once, map the forces
        _per_window_ms(view, windows[:200])
    base, redraw = _per_window_ms(plain, windows), _per_window_ms(redrawn, windows)
    print(f"{len(ds)} windows of {len(objects)} objects; {args.windows} served per variant")
    print(f"stored tactile frames (baseline): {base:.3f} ms per window")
    print(f"pad redrawn (share 1):           {redraw:.3f} ms per window ({redraw / base:.1f}x the baseline, "
          f"+{redraw - base:.2f} ms)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
