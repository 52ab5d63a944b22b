"""C3D-VTFN's convolutions one by one: the package's direct oneDNN path against a plain ``nn.Conv3d``.

For every visual conv layer of C3D-VTFN (112x112, 5 frames) at batch 1 and batch 8, in one run:

- ``direct``: ``models.conv.Conv3d`` (channels-last input and weight, ``torch.mkldnn_convolution``);
- ``plain``: a plain ``nn.Conv3d`` with contiguous weights on a contiguous input (PyTorch's own
  dispatch: oneDNN at batch 8, its unfold+GEMM fallback for one small sample), the baseline;
- ``plain, channels-last input``: the same module on the channels-last input the model feeds it.

Times are the best of ``--repeats`` runs in CPU time of this thread (``time.thread_time``) with one
intra-op thread, so jobs competing for the cores do not enter the figure (wall time would count the
time another process held the core); the ratios compare like with like. This is the per-shape
evidence for choosing a kernel per shape (docs/models.md).

It ends with the whole network (fusion, 112x112, 5 frames) at batch 1 and 8, direct against the
same network with plain contiguous-weight convolutions, on the FLOPs that touch real input
(``profile.unpadded_flops``), against this thread's dense fp32 matmul rate, all in CPU time:
targets batch 8 >= 0.80 of the matmul rate, batch 1 <= 1.5x its floor (real FLOPs / matmul rate).

Run: .venv/bin/python benchmarks/bench_conv_layers.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import torch
from torch import nn

from graspstate.models import create_model
from graspstate.models.conv import Conv3d, onednn_conv
from graspstate.models.profile import count_flops, unpadded_flops


def cpu_seconds(fn, repeats: int) -> float:
    fn()  # warm-up (oneDNN builds its primitive on the first call)
    best = float("inf")
    for _ in range(repeats):
        start = time.thread_time()
        fn()
        best = min(best, time.thread_time() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    model = create_model("c3d_vtfn", modality="visual").eval()
    seen: list[tuple[Conv3d, tuple[int, ...]]] = []
    hooks = [m.register_forward_hook(lambda mod, inp, out: seen.append((mod, tuple(inp[0].shape))))
             for m in model.modules() if isinstance(m, Conv3d)]
    with torch.no_grad():
        model(*model.example_inputs(1))
    for h in hooks:
        h.remove()
    print(f"torch {torch.__version__}, 1 thread, best of {args.repeats} in thread CPU time")
    print(f"{'layer (out, in) at input':40} {'batch':>5} {'direct ms':>10} {'plain ms':>9} {'plain/direct':>12} "
          f"{'plain, cl input ms':>18}")
    totals = {1: [0.0, 0.0], 8: [0.0, 0.0]}
    for conv, shape in seen:
        plain = nn.Conv3d(conv.in_channels, conv.out_channels, conv.kernel_size, conv.stride, conv.padding).eval()
        with torch.no_grad():
            plain.weight.copy_(conv.weight.contiguous())
            plain.bias.copy_(conv.bias)
        for batch in (1, 8):
            x = torch.randn(batch, *shape[1:]).contiguous(memory_format=torch.channels_last_3d)
            flat = x.contiguous()
            with torch.no_grad():
                direct = cpu_seconds(lambda: conv(x), args.repeats)
                stock = cpu_seconds(lambda: plain(flat), args.repeats)
                stock_cl = cpu_seconds(lambda: plain(x), args.repeats)
            totals[batch][0] += direct
            totals[batch][1] += stock
            name = f"{tuple(conv.weight.shape[:2])} at {list(shape[1:])}"
            print(f"{name:40} {batch:>5} {1e3 * direct:>10.1f} {1e3 * stock:>9.1f} {stock / direct:>12.2f} "
                  f"{1e3 * stock_cl:>18.1f}")
    for batch, (direct, stock) in totals.items():
        print(f"all visual convs, batch {batch}: direct {1e3 * direct:.0f} ms, plain nn.Conv3d {1e3 * stock:.0f} ms "
              f"(plain/direct x{stock / direct:.2f})")
    whole_network(args.repeats)


def whole_network(repeats: int) -> None:
    rate = 0.0
    for n in (1024, 2048):
        a, b = torch.randn(n, n), torch.randn(n, n)
        rate = max(rate, 2.0 * n**3 / cpu_seconds(lambda: torch.mm(a, b), repeats))
    model = create_model("c3d_vtfn").eval()
    plain = create_model("c3d_vtfn").eval()
    plain.load_state_dict(model.state_dict())
    for m in plain.modules():
        if isinstance(m, Conv3d):
            m.weight.data = m.weight.data.contiguous()
    real, counted = unpadded_flops(model), count_flops(model)
    print(f"dense fp32 matmul, 1 thread: {rate / 1e9:.1f} GFLOP/s (CPU time); C3D-VTFN {real / 1e9:.2f} GFLOPs per "
          f"window touching real input ({counted / 1e9:.2f} counted, padding included)")
    for batch in (1, 8):
        visual, tactile = model.example_inputs(batch, generator=torch.Generator().manual_seed(0))
        with torch.inference_mode():
            direct = cpu_seconds(lambda: model(visual, tactile), repeats)
            with onednn_conv(False):
                stock = cpu_seconds(lambda: plain(visual, tactile), repeats)
        if batch == 1:
            floor = real / rate
            print(f"batch 1: direct {1e3 * direct:.0f} ms = {direct / floor:.2f}x the floor {1e3 * floor:.0f} ms "
                  f"(target <= 1.5: {'PASS' if direct / floor <= 1.5 else 'MISS'}); plain {1e3 * stock:.0f} ms "
                  f"= {stock / floor:.2f}x; padded count: floor {1e3 * counted / rate:.0f} ms")
        else:
            achieved = batch * real / direct
            print(f"batch 8: direct {1e3 * direct:.0f} ms = {achieved / 1e9:.1f} GFLOP/s real = {achieved / rate:.2f} of "
                  f"the matmul rate (target >= 0.80: {'PASS' if achieved / rate >= 0.8 else 'MISS'}); plain "
                  f"{1e3 * stock:.0f} ms = {batch * real / stock / rate:.2f}; padded count: "
                  f"{batch * counted / direct / rate:.2f}")


if __name__ == "__main__":
    main()
