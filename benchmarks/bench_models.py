"""C3D-VTFN's achieved FLOP rate against this machine's dense fp32 matmul rate, measured in one run.

Prints, all measured now on this machine (so the ratios compare like with like):

- the dense fp32 matmul rate (best median over square sizes): the machine's practical peak;
- C3D-VTFN at batch 8: achieved FLOP/s (FLOPs from PyTorch's FLOP counter / median time) and its
  ratio to the matmul rate (target >= 0.80);
- C3D-VTFN at batch 1: latency against the floor FLOPs / matmul rate (target <= 2x the floor);
- both again with the FLOPs that touch real input only: the counter also charges kernel taps that
  fall on zero padding (two thirds of conv4/conv5, which see one frame through a 3-frame kernel),
  and oneDNN skips those, so the counted rate can exceed the matmul rate;
- the same two for the same network as plain PyTorch (``conv.stock_copy`` under
  ``onednn_conv(False)``: ``nn.Conv3d`` with contiguous weights and inputs, ``nn.Linear``), the
  baseline this package improves on;
- the compact model's batch-1 latency (target <= 5 ms), at 1 thread and at the default threads,
  and its speed-up over C3D-VTFN.

The machine may be shared with other jobs: rerun for stable figures (``--repeats`` more).

    .venv/bin/python benchmarks/bench_models.py
    .venv/bin/python benchmarks/bench_models.py --repeats 10 --threads 2
"""

from __future__ import annotations

import argparse

import torch

from graspstate.models import create_model
from graspstate.models.conv import onednn_conv, stock_copy
from graspstate.models.profile import count_flops, forward_seconds, matmul_flop_rate, unpadded_flops

THROUGHPUT_TARGET = 0.80  # share of the matmul rate at batch 8
LATENCY_TARGET = 2.0  # multiple of the floor at batch 1
COMPACT_TARGET_S = 5e-3


def _verdict(ok: bool) -> str:
    return "PASS" if ok else "MISS"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per figure (median)")
    parser.add_argument("--threads", type=int, default=torch.get_num_threads(), help="intra-op threads for C3D-VTFN")
    parser.add_argument("--skip-baseline", action="store_true", help="skip PyTorch's stock convolution path")
    args = parser.parse_args(argv)

    torch.set_num_threads(args.threads)
    print(f"torch {torch.__version__}, {args.threads} threads, median of {args.repeats} runs")
    rate = matmul_flop_rate(repeats=args.repeats)
    print(f"dense fp32 matmul rate: {rate / 1e9:.1f} GFLOP/s")

    torch.manual_seed(0)
    model = create_model("c3d_vtfn").eval()
    flops = count_flops(model, batch_size=1)
    real_flops = unpadded_flops(model, batch_size=1)
    print(
        f"C3D-VTFN (112x112, 5 frames): {flops / 1e9:.3f} GFLOPs per sample (FlopCounterMode), "
        f"{real_flops / 1e9:.3f} without multiplications by padding"
    )
    floor = flops / rate

    paths = [("graspstate kernels (per-shape oneDNN)", True)]
    paths += [] if args.skip_baseline else [("plain PyTorch network (stock dispatch)", False)]
    missed = []
    plain = None if args.skip_baseline else stock_copy(model)
    for label, enabled in paths:
        net = model if enabled else plain
        with onednn_conv(enabled):
            batch8 = forward_seconds(net, 8, args.repeats)
            batch1 = forward_seconds(net, 1, args.repeats)
        achieved = 8 * flops / batch8
        share, multiple = achieved / rate, batch1 / floor
        print(f"\n[{label}]")
        print(
            f"  batch 8: {batch8 * 1e3:.1f} ms, {achieved / 1e9:.1f} GFLOP/s = {share:.2f} x matmul rate "
            f"(target >= {THROUGHPUT_TARGET:.2f}) {_verdict(share >= THROUGHPUT_TARGET) if enabled else ''}"
        )
        print(
            f"  batch 1: {batch1 * 1e3:.1f} ms = {multiple:.2f} x the floor {floor * 1e3:.1f} ms "
            f"(target <= {LATENCY_TARGET:.1f}) {_verdict(multiple <= LATENCY_TARGET) if enabled else ''}"
        )
        print(
            f"  without padding taps: batch 8 at {8 * real_flops / batch8 / rate:.2f} x matmul rate, "
            f"batch 1 at {batch1 / (real_flops / rate):.2f} x its floor {real_flops / rate * 1e3:.1f} ms"
        )
        if enabled:
            c3d_batch1 = batch1
            missed += [n for n, ok in (("throughput", share >= THROUGHPUT_TARGET), ("latency", multiple <= LATENCY_TARGET)) if not ok]

    compact = create_model("compact_c3d").eval()
    compact_flops = count_flops(compact, batch_size=1)
    print(f"\ncompact_c3d: {compact_flops / 1e6:.1f} MFLOPs per sample = {flops / compact_flops:.0f}x fewer than C3D-VTFN")
    for threads in sorted({1, args.threads}):
        torch.set_num_threads(threads)
        latency = forward_seconds(compact, 1, max(args.repeats, 50), warmup=5)
        ok = latency <= COMPACT_TARGET_S
        print(
            f"  batch 1, {threads} thread(s): {latency * 1e3:.2f} ms (target <= {COMPACT_TARGET_S * 1e3:.0f} ms) "
            f"{_verdict(ok)}; {c3d_batch1 / latency:.0f}x faster than C3D-VTFN at batch 1"
        )
        if not ok:
            missed.append(f"compact latency ({threads} threads)")
    print("\nall targets met" if not missed else f"\nmissed: {', '.join(missed)} (a shared machine can cause this: rerun)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
