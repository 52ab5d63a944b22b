"""The package's CPU inference kernels: ``Conv3d`` and ``Linear`` on oneDNN, chosen per shape.

For float32 inference on CPU (no autograd, not exporting) each layer picks, per call shape, the
faster of two kernels by a fixed rule measured on this project's CPUs (``benchmarks/
bench_conv_layers.py``, docs/models.md): oneDNN's direct kernel (``"direct"``) or PyTorch's stock
dispatch on a contiguous weight (``"stock"``, exactly what a plain ``nn.Conv3d`` / ``nn.Linear``
runs). Training, other devices and dtypes, and exporters always see the stock module.

Everything can be switched off with :func:`onednn_conv` (to benchmark against PyTorch's own choice,
``benchmarks/bench_models.py``); the switch is a context variable, so it is scoped to the ``with``
block of the thread that set it.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from contextvars import ContextVar
from copy import deepcopy
from typing import Iterable, Iterator

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.flop_counter import conv_flop_count, register_flop_formula

_ONEDNN_CONV: ContextVar[bool] = ContextVar("onednn_conv", default=True)
_CONV_POINTWISE = torch.ops.mkldnn._convolution_pointwise.default  # the overload itself: less Python per call
_LINEAR_POINTWISE = torch.ops.mkldnn._linear_pointwise.default

# Below about 2 M multiply-adds per call oneDNN's fixed cost per call (~30-50 us) exceeds the work
# and PyTorch's unfold+GEMM wins (tactile convs: 6-25 us stock vs 40-100 us direct); from ~3.5 M
# up the direct kernel won every shape measured, by 1.1-3.5x (docs/models.md).
DIRECT_MIN_MACS = 2_000_000
# With fewer than 64 input values per output (C_in x kernel taps, e.g. a 1x4x4 stem on 3 channels)
# the direct kernel lost at every batch size measured (0.5-0.8x stock).
DIRECT_MIN_REDUCTION = 64
# oneDNN's blocked weight layout, prepared once, pays from 64 input channels (conv5 at batch 1:
# 1.4 vs 6 ms per call, the per-call reorder of a 28 MB weight); with few channels it was slower.
PACK_MIN_IN_CHANNELS = 64
# Linear: oneDNN's matmul beat MKL's GEMM for fc1/fc2 (8192/4096 -> 4096) from 4 rows (batch 4:
# 18 vs 26 ms, batch 8: 22 vs 40 ms) and lost at 1-2 rows (batch 2: 17 vs 14 ms); small layers
# stay on MKL (the difference is the call's fixed cost).
LINEAR_DIRECT_MIN_ROWS = 4
LINEAR_DIRECT_MIN_WEIGHTS = 1_000_000


@contextmanager
def onednn_conv(enabled: bool) -> Iterator[None]:
    """Switch the package's CPU inference kernels on or off (off: PyTorch's own dispatch everywhere)."""
    token = _ONEDNN_CONV.set(enabled)
    try:
        yield
    finally:
        _ONEDNN_CONV.reset(token)


def fast_inference(x: torch.Tensor, params: Iterable[torch.Tensor] = ()) -> bool:
    """Whether the package's kernels may run on ``x``: float32 CPU inference, not exporting or compiling.

    ``params`` (the layer's parameters) are only looked at while autograd is on.
    """
    return (
        x.dtype == torch.float32
        and x.is_cpu
        and _ONEDNN_CONV.get()
        and not (torch.is_grad_enabled() and (x.requires_grad or any(p.requires_grad for p in params)))
        and not torch.jit.is_tracing()
        and not torch.jit.is_scripting()
        and not torch.compiler.is_compiling()
    )


def conv_kernel(batch: int, in_channels: int, out_channels: int, out_positions: int, taps: int) -> str:
    """``"direct"`` (oneDNN) or ``"stock"`` (PyTorch's dispatch) for one conv call of this shape.

    ``out_positions`` is the output's T x H x W, ``taps`` the kernel's volume (27 for 3x3x3).
    """
    macs = batch * out_positions * out_channels * in_channels * taps
    return "direct" if macs >= DIRECT_MIN_MACS and in_channels * taps >= DIRECT_MIN_REDUCTION else "stock"


def linear_kernel(rows: int, in_features: int, out_features: int) -> str:
    """``"direct"`` (oneDNN matmul) or ``"stock"`` (MKL via ``F.linear``) for ``rows`` x ``in_features``."""
    big = in_features * out_features >= LINEAR_DIRECT_MIN_WEIGHTS
    return "direct" if big and rows >= LINEAR_DIRECT_MIN_ROWS else "stock"


# Registered where the ops are introduced: any FlopCounterMode (models.profile, or a caller's own)
# must count the oneDNN calls made directly, or CPU FLOPs would read as zero.
@register_flop_formula(torch.ops.mkldnn._convolution_pointwise)
def _pointwise_conv_flop(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
    """Let PyTorch's FLOP counter see the oneDNN convolutions ``Conv3d`` calls directly on CPU."""
    return conv_flop_count(x_shape, w_shape, out_shape, transposed=False)


@register_flop_formula(torch.ops.mkldnn._linear_pointwise)
def _pointwise_linear_flop(x_shape, w_shape, *args, out_shape=None, **kwargs) -> int:
    return 2 * math.prod(x_shape) * w_shape[0]


class _DerivedWeights:
    """Copies of a weight in another layout, rebuilt when the weight is replaced or changed in place."""

    def __init__(self) -> None:
        self._key: tuple[int, int] | None = None
        self._copies: dict[str, torch.Tensor] = {}

    def __deepcopy__(self, memo: dict) -> "_DerivedWeights":
        return _DerivedWeights()  # a cache: a copied module rebuilds its own (oneDNN tensors cannot be copied)

    def __getstate__(self) -> dict:
        return {"_key": None, "_copies": {}}

    def get(self, weight: torch.Tensor, name: str, make) -> torch.Tensor:
        key = (weight.data_ptr(), weight._version)
        if key != self._key:
            self._key, self._copies = key, {}
        if name not in self._copies:
            with torch.no_grad():
                self._copies[name] = make(weight.detach())
        return self._copies[name]


class Conv3d(nn.Conv3d):
    """``nn.Conv3d`` that takes the faster of oneDNN's direct kernel and PyTorch's dispatch per shape.

    PyTorch's dispatcher sends 3x3x3 convolutions of a single small sample to its unfold+GEMM
    fallback (``slow_conv3d``), which on this project's CPUs runs C3D-VTFN at batch 1 about 3x
    slower than oneDNN does; tiny convs (the tactile branch) are the other way round. The weight is
    kept channels-last, the layout oneDNN computes in; from 64 input channels a copy in oneDNN's
    own blocked layout is made on first use (it costs the weight's size once more in memory).
    Same weights, same maths: autograd, other devices and exporters see a plain ``nn.Conv3d``.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.weight.data = self.weight.data.contiguous(memory_format=torch.channels_last_3d)
        self._derived = _DerivedWeights()
        self._kernels: dict[tuple[int, ...], str] = {}  # conv_kernel's answer per input shape

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self._run(x, relu=False)

    def forward_relu(self, x: torch.Tensor) -> torch.Tensor:
        """``relu(self(x))``; the direct kernel applies the ReLU as it writes the output (one pass fewer)."""
        return self._run(x, relu=True)

    def kernel_for(self, x: torch.Tensor) -> str:
        """The kernel this layer runs ``x`` with: ``"direct"``, ``"stock"`` or ``"module"`` (not a fast-path call)."""
        if not fast_inference(x, (self.weight,)) or self.padding_mode != "zeros" or isinstance(self.padding, str):
            return "module"
        kernel = self._kernels.get(x.shape)
        if kernel is None:
            if x.dim() != 5:
                return "module"
            positions = 1
            for axis, size in enumerate(x.shape[2:]):
                span = self.dilation[axis] * (self.kernel_size[axis] - 1) + 1
                positions *= (size + 2 * self.padding[axis] - span) // self.stride[axis] + 1
            kernel = conv_kernel(x.shape[0], self.in_channels // self.groups, self.out_channels, positions,
                                 math.prod(self.kernel_size))
            self._kernels[x.shape] = kernel
        return kernel

    def _run(self, x: torch.Tensor, relu: bool) -> torch.Tensor:
        kernel = self.kernel_for(x)
        if kernel == "direct":
            return _CONV_POINTWISE(
                x, self._direct_weight(), self.bias, self.padding, self.stride, self.dilation, self.groups,
                "relu" if relu else "none", [], "",
            )
        if kernel == "stock":  # what a plain nn.Conv3d with a contiguous weight runs
            weight = self._derived.get(self.weight, "dense", lambda w: w.contiguous())
            y = F.conv3d(x, weight, self.bias, self.stride, self.padding, self.dilation, self.groups)
        else:
            y = super().forward(x)
        return torch.relu_(y) if relu else y

    def _direct_weight(self) -> torch.Tensor:
        if self.in_channels // self.groups < PACK_MIN_IN_CHANNELS:
            return self.weight
        return self._derived.get(self.weight, "packed", lambda w: torch.ops.aten.mkldnn_reorder_conv3d_weight(
            w.contiguous().to_mkldnn(), self.padding, self.stride, self.dilation, self.groups))


class Linear(nn.Linear):
    """``nn.Linear`` that runs large layers on oneDNN's matmul for batches of 4 and more (CPU inference)."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (x.dim() == 2 and fast_inference(x, (self.weight,))
                and linear_kernel(x.shape[0], self.in_features, self.out_features) == "direct"):
            return _LINEAR_POINTWISE(x, self.weight, self.bias, "none", [], "")
        return super().forward(x)


def stock_copy(model: nn.Module) -> nn.Module:
    """A copy of ``model`` with contiguous conv weights: under ``onednn_conv(False)`` a plain PyTorch network.

    With the switch off every layer here runs its ``torch.nn`` base class's forward and
    :func:`channels_last` leaves CPU inputs alone, so this is the stock baseline the benchmarks and
    tests compare against: ``nn.Conv3d`` on contiguous weights and inputs, ``nn.Linear``.
    """
    copy = deepcopy(model)
    for module in copy.modules():
        if isinstance(module, nn.Conv3d):
            module.weight.data = module.weight.data.contiguous()
    return copy


def channels_last(x: torch.Tensor) -> torch.Tensor:
    """``x`` in channels-last-3d layout (oneDNN's and cuDNN's fast path).

    Unchanged while exporting (ONNX has no memory formats) and, on CPU, with :func:`onednn_conv`
    off, so that the stock baseline is a plain contiguous network.
    """
    if torch.jit.is_tracing() or torch.jit.is_scripting():
        return x
    if x.device.type == "cpu" and not _ONEDNN_CONV.get():
        return x
    return x.contiguous(memory_format=torch.channels_last_3d)
