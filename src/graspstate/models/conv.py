"""``Conv3d`` on oneDNN's direct kernels for CPU inference, and the channels-last layout.

The direct path can be switched off with :func:`onednn_conv` (to benchmark against PyTorch's own
choice, ``benchmarks/bench_models.py``); the switch is a context variable, so it is scoped to the
``with`` block of the thread that set it.
"""

from __future__ import annotations

from contextlib import contextmanager
from contextvars import ContextVar
from typing import Iterator

import torch
from torch import nn
from torch.utils.flop_counter import conv_flop_count, register_flop_formula

_ONEDNN_CONV: ContextVar[bool] = ContextVar("onednn_conv", default=True)


@contextmanager
def onednn_conv(enabled: bool) -> Iterator[None]:
    """Switch ``Conv3d``'s direct oneDNN path on or off (to benchmark against PyTorch's own choice)."""
    token = _ONEDNN_CONV.set(enabled)
    try:
        yield
    finally:
        _ONEDNN_CONV.reset(token)


# Registered where the op is introduced: any FlopCounterMode (models.profile, or a caller's own)
# must count the oneDNN convolutions that Conv3d calls directly, or CPU FLOPs would read as zero.
@register_flop_formula(torch.ops.aten.mkldnn_convolution)
def _mkldnn_conv_flop(x_shape, w_shape, _bias, _padding, _stride, _dilation, _groups, out_shape=None, **kwargs) -> int:
    """Let PyTorch's FLOP counter see the oneDNN convolutions ``Conv3d`` calls directly on CPU."""
    return conv_flop_count(x_shape, w_shape, out_shape, transposed=False)


class Conv3d(nn.Conv3d):
    """``nn.Conv3d`` that always takes oneDNN's kernels for float32 inference on CPU.

    PyTorch's dispatcher sends 3x3x3 convolutions of a single small sample to its unfold+GEMM
    fallback (``slow_conv3d``), which on this project's CPUs runs C3D-VTFN at batch 1 about 4x
    slower than oneDNN does. Only inference takes the direct path (training batches already get
    oneDNN from the dispatcher, with its tested backward); other devices, dtypes and exporters
    (ONNX tracing) see a plain ``nn.Conv3d``. Same weights, same maths. The weight is kept
    channels-last, the layout oneDNN computes in, so it is not copied on every call.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.weight.data = self.weight.data.contiguous(memory_format=torch.channels_last_3d)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if (
            _ONEDNN_CONV.get()
            and x.device.type == "cpu"
            and x.dtype == torch.float32
            and self.padding_mode == "zeros"
            and not isinstance(self.padding, str)
            and not (torch.is_grad_enabled() and (x.requires_grad or self.weight.requires_grad))
            and not torch.jit.is_tracing()
            and not torch.jit.is_scripting()
            and not torch.compiler.is_compiling()
        ):
            return torch.mkldnn_convolution(x, self.weight, self.bias, self.padding, self.stride, self.dilation, self.groups)
        return super().forward(x)


def channels_last(x: torch.Tensor) -> torch.Tensor:
    """``x`` in channels-last-3d layout (oneDNN's and cuDNN's fast path); unchanged while exporting."""
    if torch.jit.is_tracing() or torch.jit.is_scripting():
        return x  # ONNX has no memory formats; the layout does not change the maths
    return x.contiguous(memory_format=torch.channels_last_3d)
