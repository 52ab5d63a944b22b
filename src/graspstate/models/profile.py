"""Measured model costs: parameters, FLOPs (PyTorch's FLOP counter), latency, throughput, matmul rate.

FLOPs are counted on the ``meta`` device, so even a 650 M-parameter variant is costed without
allocating its weights. Times are medians of repeated calls after warm-up, in inference mode.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

import torch
from torch.utils.flop_counter import FlopCounterMode
from tqdm import tqdm

from graspstate.domain import PAPER_SIZES_M
from graspstate.models.base import GraspStateModel
from graspstate.models.registry import build_config, create_model, list_models


def count_parameters(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def count_parameters_of(name: str, **config: Any) -> int:
    """Parameters of a registered model, built on the meta device (no memory, no init cost)."""
    with torch.device("meta"):
        return count_parameters(create_model(name, **config))


def count_flops(model: GraspStateModel, batch_size: int = 1) -> int:
    """FLOPs of one forward pass at ``batch_size``, as PyTorch's FlopCounterMode counts them.

    The counter counts matmuls and convolutions (2 FLOPs per multiply-add), not element-wise ops.
    """
    with torch.device("meta"):
        skeleton = create_model(**model.config)
    skeleton.eval()
    visual, tactile = skeleton.example_inputs(batch_size, device="meta")
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        skeleton(visual, tactile)
    return int(counter.get_total_flops())


def _valid_taps(size: int, kernel: int, stride: int, padding: int, dilation: int) -> int:
    """Number of (output position, kernel tap) pairs along one axis that read real input, not padding."""
    out = (size + 2 * padding - dilation * (kernel - 1) - 1) // stride + 1
    return sum(
        1 for i in range(out) for j in range(kernel) if 0 <= i * stride - padding + j * dilation < size
    )


def unpadded_flops(model: GraspStateModel, batch_size: int = 1) -> int:
    """Conv and linear FLOPs that touch real input, skipping multiplications by zero padding.

    PyTorch's FLOP counter charges every kernel tap, including those that fall on padding; oneDNN
    skips them. In C3D-VTFN, conv4 and conv5 see one frame through a 3-frame kernel, so two thirds
    of their counted FLOPs are multiplications by padding. This is the work a CPU must really do.
    Models with other matmul-bearing layers (LSTM) are not covered and raise.
    """
    with torch.device("meta"):
        skeleton = create_model(**model.config)
    skeleton.eval()
    total = 0

    def conv_hook(module: torch.nn.Module, inputs: tuple[torch.Tensor, ...], output: torch.Tensor) -> None:
        nonlocal total
        x = inputs[0]
        taps = 1
        for axis, size in enumerate(x.shape[2:]):
            taps *= _valid_taps(size, module.kernel_size[axis], module.stride[axis], module.padding[axis], module.dilation[axis])
        total += 2 * x.shape[0] * taps * module.out_channels * module.in_channels // module.groups

    def linear_hook(module: torch.nn.Linear, inputs: tuple[torch.Tensor, ...], output: torch.Tensor) -> None:
        nonlocal total
        total += 2 * inputs[0].shape[0] * module.in_features * module.out_features

    for module in skeleton.modules():
        if isinstance(module, (torch.nn.RNNBase,)):
            raise ValueError(f"{model.name}: unpadded_flops covers conv and linear layers only, not {type(module).__name__}")
        if isinstance(module, (torch.nn.Conv2d, torch.nn.Conv3d)):
            module.register_forward_hook(conv_hook)
        elif isinstance(module, torch.nn.Linear):
            module.register_forward_hook(linear_hook)
    with torch.no_grad():
        skeleton(*skeleton.example_inputs(batch_size, device="meta"))
    return total


def flops_per_sample(name: str, **config: Any) -> int:
    with torch.device("meta"):
        model = create_model(name, **config)
    return count_flops(model, batch_size=1)


def median_seconds(fn: Callable[[], object], repeats: int, warmup: int = 2) -> float:
    """Median wall time of ``fn()`` over ``repeats`` calls after ``warmup`` calls (GPU-synchronised)."""
    if repeats < 1:
        raise ValueError(f"repeats: expected >= 1, received {repeats}")
    sync = torch.cuda.synchronize if torch.cuda.is_available() else (lambda: None)
    for _ in range(warmup):
        fn()
    sync()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        sync()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def forward_seconds(model: GraspStateModel, batch_size: int, repeats: int, warmup: int = 2) -> float:
    """Median seconds of one inference forward pass at ``batch_size`` on the model's device."""
    was_training = model.training
    model.eval()
    generator = torch.Generator().manual_seed(0)
    visual, tactile = model.example_inputs(batch_size, generator=generator)
    try:
        with torch.inference_mode():
            return median_seconds(lambda: model(visual, tactile), repeats, warmup)
    finally:
        model.train(was_training)


def matmul_flop_rate(sizes: Sequence[int] = (1024, 2048, 3072), repeats: int = 5, device: str = "cpu") -> float:
    """This machine's dense fp32 matmul rate (FLOP/s): the best median over square sizes."""
    best = 0.0
    for n in sizes:
        a = torch.randn(n, n, device=device)
        b = torch.randn(n, n, device=device)
        seconds = median_seconds(lambda: torch.mm(a, b), repeats, warmup=2)
        best = max(best, 2.0 * n**3 / seconds)
    return best


@dataclass
class ModelProfile:
    name: str
    config: dict[str, Any]
    parameters: int
    flops_per_sample: int
    latency_b1_s: float | None  # None when timing was skipped
    throughput_b8: float | None  # samples per second at batch 8


def profile_model(
    name: str, repeats: int = 5, timing: bool = True, device: str = "cpu", **config: Any
) -> ModelProfile:
    """Parameters and FLOPs of a registered model, and (optionally) its latency and throughput."""
    with torch.device("meta"):
        skeleton = create_model(name, **config)
    profile = ModelProfile(
        name=name,
        config=skeleton.config,
        parameters=count_parameters(skeleton),
        flops_per_sample=count_flops(skeleton, batch_size=1),
        latency_b1_s=None,
        throughput_b8=None,
    )
    if timing:
        model = create_model(name, **config).to(device)
        profile.latency_b1_s = forward_seconds(model, 1, repeats)
        profile.throughput_b8 = 8 / forward_seconds(model, 8, repeats)
    return profile


def profile_all(
    names: Sequence[str] | None = None, repeats: int = 5, timing: bool = True, device: str = "cpu", **config: Any
) -> list[ModelProfile]:
    """Profile every registered model (or ``names``), with the common ``config`` options.

    An option a family does not support (e.g. ``modality='visual'`` for late fusion) raises.
    """
    names = list(names) if names else list_models()
    return [
        profile_model(n, repeats=repeats, timing=timing, device=device, **config)
        for n in tqdm(names, desc="profiling models", unit="model", leave=False)
    ]


def _millions(value: int) -> str:
    return f"{value / 1e6:.2f} M"


def format_table(profiles: Sequence[ModelProfile]) -> str:
    """Fixed-width table: params, GFLOPs per sample, batch-1 latency (ms), batch-8 throughput."""
    header = ("model", "params", "GFLOPs/sample", "latency b1 (ms)", "throughput b8 (samples/s)")
    rows = [header]
    for p in profiles:
        rows.append(
            (
                p.name,
                _millions(p.parameters),
                f"{p.flops_per_sample / 1e9:.3f}",
                "-" if p.latency_b1_s is None else f"{p.latency_b1_s * 1e3:.2f}",
                "-" if p.throughput_b8 is None else f"{p.throughput_b8:.1f}",
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(r, widths))) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _check_device(device: str) -> None:
    """A device string torch understands and can use here (a typo or a missing GPU is the user's to fix)."""
    from graspstate.errors import UserError

    try:
        kind = torch.device(device).type
    except RuntimeError as exc:
        raise UserError("--device", f"{device!r} is not a device torch knows ({exc})") from None
    if kind == "cuda" and not torch.cuda.is_available():
        raise UserError("--device", f"{device!r} was requested but torch sees no CUDA device; use cpu")


def print_models(
    names: Sequence[str] | None = None,
    repeats: int = 5,
    timing: bool = True,
    device: str = "cpu",
    threads: int | None = None,
    **config: Any,
) -> int:
    """``graspstate models``: print the cost table of every registered model; 0 on success.

    Families that do not support the requested options (say, late fusion with one modality) are
    left out of the table with a note rather than failing the whole command.
    """
    names = list(names) if names else list_models()
    usable, skipped = [], []
    for name in names:
        try:
            build_config(name, **config)
            usable.append(name)
        except ValueError as exc:
            skipped.append(f"{name}: {exc}")
    if not usable:
        raise ValueError("no model accepts these options:\n  " + "\n  ".join(skipped))
    if threads is not None and threads < 1:
        raise ValueError(f"threads: expected >= 1, received {threads}")
    if timing:
        _check_device(device)
    previous = torch.get_num_threads()
    try:
        if threads is not None:
            torch.set_num_threads(threads)  # on a busy machine, fewer threads than cores time more stably
        if timing:
            print(f"timing on {device} with {torch.get_num_threads()} threads, median of {repeats} runs", flush=True)
        print(format_table(profile_all(usable, repeats=repeats, timing=timing, device=device, **config)))
    finally:
        torch.set_num_threads(previous)
    for note in skipped:
        print(f"skipped {note}")
    return 0


def paper_size_rows(**options: Any) -> list[tuple[str, Any, int, float]]:
    """(option, value, our parameter count, the paper's size in M) for every paper setting."""
    return [
        (option, value, count_parameters_of("c3d_vtfn", **{**options, option: value}), paper)
        for option, settings in PAPER_SIZES_M.items()
        if option != "interval"  # not a model option: the frame interval does not change the network
        for value, paper in settings.items()
    ]


def format_paper_sizes() -> str:
    """C3D-VTFN's parameter counts beside the paper's, and Table I's literal network beside them."""
    lines = [
        "C3D-VTFN size vs the paper (Tables II, IV, V): the default architecture='paper' builds the",
        "reference's per-size networks; architecture='table1' keeps Table I's layers (docs/models.md)",
        "",
        f"{'setting':<22}{'ours':>16}{'ours (M)':>10}{'paper (M)':>11}  match{'table1 (M)':>12}",
    ]
    table1 = paper_size_rows(architecture="table1")
    for (option, value, ours, paper), (*_, literal, _) in zip(paper_size_rows(), table1):
        match = "yes" if round(ours / 1e6, 2) == paper else "no"
        lines.append(f"{option + '=' + str(value):<22}{ours:>16,}{ours / 1e6:>10.2f}{paper:>11.2f}  {match:<5}"
                     f"{literal / 1e6:>12.2f}")
    return "\n".join(lines)
