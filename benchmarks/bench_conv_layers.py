"""C3D-VTFN's layers and whole network: the package's per-shape kernels against a plain PyTorch network.

For every conv layer of C3D-VTFN (112x112, 5 frames) at batch 1 and batch 8, in one run:

- ``package``: ``models.conv.Conv3d`` on the channels-last input the model feeds it, with the
  kernel its per-shape rule picks (``direct``: oneDNN, ``stock``: PyTorch's dispatch);
- ``plain``: a plain ``nn.Conv3d`` with contiguous weights on a contiguous input (PyTorch's own
  dispatch: oneDNN at batch 8, its unfold+GEMM fallback for one small sample), the baseline;
- ``plain, cl input``: the same module on the channels-last input.

Then the whole network (fusion, 112x112, 5 frames): where the batch-8 time goes (conv stacks,
FC layers, the rest), and the package against the same network run as plain PyTorch
(``conv.stock_copy`` under ``onednn_conv(False)``: ``nn.Conv3d`` with contiguous weights and
inputs, ``nn.Linear``) at batch 1, 2, 4, 8 and 16, on the FLOPs that touch real input
(``profile.unpadded_flops``), against this thread's dense fp32 matmul rate. Targets: batch 8 >=
0.80 of the matmul rate, batch 1 <= 1.5x its floor (real FLOPs / matmul rate), no batch size
slower than the plain network.

Times are the best of ``--repeats`` runs in CPU time of this thread (``time.thread_time``) with one
intra-op thread, so jobs competing for the cores do not enter the figure (wall time would count the
time another process held the core); the ratios compare like with like. The load average is
printed at the start and the end.

Run: .venv/bin/python benchmarks/bench_conv_layers.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import time

import torch
from torch import nn

from graspstate.models import create_model
from graspstate.models.conv import Conv3d, channels_last, onednn_conv, stock_copy
from graspstate.models.profile import count_flops, unpadded_flops

BATCHES = (1, 2, 4, 8, 16)


def load_average() -> str:
    return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())


def cpu_seconds(fn, repeats: int) -> float:
    """Best of ``repeats`` in this thread's CPU time; calls under a millisecond are timed in loops of 1 ms."""
    start = time.thread_time()
    fn()  # warm-up (oneDNN builds its primitive on the first call)
    loops = max(1, min(1000, int(1e-3 / max(time.thread_time() - start, 1e-6))))
    best = float("inf")
    for _ in range(repeats):
        start = time.thread_time()
        for _ in range(loops):
            fn()
        best = min(best, (time.thread_time() - start) / loops)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = create_model("c3d_vtfn").eval()
    seen: list[tuple[Conv3d, tuple[int, ...], bool]] = []  # layer, input shape, channels-last input
    hooks = [m.register_forward_hook(lambda mod, inp, out: seen.append(
                 (mod, tuple(inp[0].shape), inp[0].is_contiguous(memory_format=torch.channels_last_3d))))
             for m in model.modules() if isinstance(m, Conv3d)]
    with torch.no_grad():
        model(*model.example_inputs(1))
    for h in hooks:
        h.remove()
    print(f"torch {torch.__version__}, 1 thread, best of {args.repeats} in thread CPU time; {load_average()}")
    print(f"{'layer (out, in) at input':40} {'batch':>5} {'kernel':>7} {'package ms':>10} {'plain ms':>9} "
          f"{'plain/package':>13} {'plain, cl input ms':>18}")
    totals = {1: [0.0, 0.0], 8: [0.0, 0.0]}
    for conv, shape, cl in seen:
        plain = nn.Conv3d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding).eval()
        with torch.no_grad():
            plain.weight.copy_(conv.weight.contiguous())
            plain.bias.copy_(conv.bias)
        for batch in (1, 8):
            x = torch.randn(batch, *shape[1:])
            if cl:  # the layout the model feeds this layer (the visual branch: channels-last)
                x = x.contiguous(memory_format=torch.channels_last_3d)
            flat = x.contiguous()
            with torch.no_grad():
                kernel = conv.kernel_for(x)
                direct = cpu_seconds(lambda: conv(x), args.repeats)
                stock = cpu_seconds(lambda: plain(flat), args.repeats)
                stock_cl = cpu_seconds(lambda: plain(x), args.repeats)
            totals[batch][0] += direct
            totals[batch][1] += stock
            name = f"{tuple(conv.weight.shape[:2])} at {list(shape[1:])}"
            print(f"{name:40} {batch:>5} {kernel:>7} {1e3 * direct:>10.2f} {1e3 * stock:>9.2f} {stock / direct:>13.2f} "
                  f"{1e3 * stock_cl:>18.2f}")
    for batch, (direct, stock) in totals.items():
        print(f"all convs, batch {batch}: package {1e3 * direct:.0f} ms, plain nn.Conv3d {1e3 * stock:.0f} ms "
              f"(plain/package x{stock / direct:.2f})")
    whole_network(args.repeats)
    print(load_average())


def breakdown(model: nn.Module, batch: int, repeats: int) -> None:
    """Where the time of one forward pass goes: the conv stacks (with their pools) against the rest."""
    visual, tactile = model.example_inputs(batch, generator=torch.Generator().manual_seed(0))
    with torch.inference_mode():
        x = channels_last(visual)
        flat = model.visual.features(x).contiguous().flatten(1)
        parts = {
            "whole": cpu_seconds(lambda: model(visual, tactile), repeats),
            "visual convs+pools": cpu_seconds(lambda: model.visual.features(channels_last(visual)), repeats),
            "fc1+fc2": cpu_seconds(lambda: model.visual.fc(flat), repeats),
            "tactile branch": cpu_seconds(lambda: model.tactile(tactile), repeats),
        }
    rest = parts["whole"] - sum(v for k, v in parts.items() if k != "whole")
    print(f"batch {batch} breakdown: " + ", ".join(f"{k} {1e3 * v:.1f} ms" for k, v in parts.items())
          + f", rest (whole minus the parts: input layout, fc3/fc4, checks; run-to-run noise ~1 %) {1e3 * rest:.1f} ms")


def whole_network(repeats: int) -> None:
    rate = 0.0
    for n in (1024, 2048):
        a, b = torch.randn(n, n), torch.randn(n, n)
        rate = max(rate, 2.0 * n**3 / cpu_seconds(lambda: torch.mm(a, b), repeats))
    model = create_model("c3d_vtfn").eval()
    plain = stock_copy(model)
    real, counted = unpadded_flops(model), count_flops(model)
    print(f"dense fp32 matmul, 1 thread: {rate / 1e9:.1f} GFLOP/s (CPU time); C3D-VTFN {real / 1e9:.2f} GFLOPs per "
          f"window touching real input ({counted / 1e9:.2f} counted, padding included); {load_average()}")
    for batch in (8, 1):
        breakdown(model, batch, repeats)
    slower = []
    for batch in BATCHES:
        visual, tactile = model.example_inputs(batch, generator=torch.Generator().manual_seed(0))
        with torch.inference_mode():
            direct = cpu_seconds(lambda: model(visual, tactile), repeats)
            with onednn_conv(False):
                stock = cpu_seconds(lambda: plain(visual, tactile), repeats)
        if stock < direct:
            slower.append(batch)
        line = (f"batch {batch:>2}: package {1e3 * direct:7.1f} ms, plain network {1e3 * stock:7.1f} ms "
                f"(plain/package x{stock / direct:.2f})")
        if batch == 1:
            floor = real / rate
            line += (f"; {direct / floor:.2f}x the floor {1e3 * floor:.0f} ms (target <= 1.5: "
                     f"{'PASS' if direct / floor <= 1.5 else 'MISS'}); plain {stock / floor:.2f}x; "
                     f"padded-count floor {1e3 * counted / rate:.0f} ms: {direct * rate / counted:.2f}x")
        elif batch == 8:
            achieved = batch * real / direct
            line += (f"; {achieved / 1e9:.1f} GFLOP/s real = {achieved / rate:.2f} of the matmul rate (target >= 0.80: "
                     f"{'PASS' if achieved / rate >= 0.8 else 'MISS'}); plain {batch * real / stock / rate:.2f}; "
                     f"padded count {batch * counted / direct / rate:.2f}")
        print(line, flush=True)
    print("no batch size slower than the plain network: " + ("PASS" if not slower else f"MISS at batch {slower}"))


if __name__ == "__main__":
    main()
