"""Building blocks of the model families: a shape-tracked 3D conv stack, MLP heads, the init."""

from __future__ import annotations

from collections import OrderedDict
from typing import Sequence

import torch
from torch import nn

from graspstate.models.conv import Conv3d, Linear, fast_inference

# In CPU inference a leading run of blocks whose activations at this batch exceed CHUNK_BYTES runs a
# few samples at a time, so each layer reads its input while it is still in cache: conv1 + pool1
# of C3D-VTFN (16 MB of conv1 output per sample) took 52 ms per batch of 8 this way, 128 ms at once.
CHUNK_BYTES = 16 * 2**20


def _out_size(size: int, kernel: int, stride: int, padding: int) -> int:
    return (size + 2 * padding - kernel) // stride + 1


def _triple(value: int | Sequence[int]) -> tuple[int, int, int]:
    if isinstance(value, int):
        return (value, value, value)
    t = tuple(value)
    if len(t) != 3:
        raise ValueError(f"expected an int or 3 ints (frames, height, width), received {value!r}")
    return t  # type: ignore[return-value]


class Conv3dStack:
    """Builds an ``nn.Sequential`` of named 3D layers while tracking the feature shape (C, T, H, W).

    Tracking the shape at build time lets a head size itself from the real feature shape (fc1 of
    C3D-VTFN at any image size) and lets a pool skip an axis that is already 1 long: halving one
    frame is impossible, and short windows (m = 3) would otherwise end with zero frames.
    """

    def __init__(self, in_shape: tuple[int, int, int, int], source: str) -> None:
        self.shape = tuple(in_shape)
        self.in_shape = self.shape
        self.source = source
        self._layers: OrderedDict[str, nn.Module] = OrderedDict()
        self._sizes: list[int] = []  # elements of each layer's output for one sample

    def conv(
        self,
        name: str,
        out_channels: int,
        kernel: int | Sequence[int] = 3,
        padding: int | Sequence[int] = 1,
        stride: int | Sequence[int] = 1,
        batch_norm: bool = False,
    ) -> "Conv3dStack":
        k, p, s = _triple(kernel), _triple(padding), _triple(stride)
        channels, *sizes = self.shape
        self._layers[name] = Conv3d(channels, out_channels, k, stride=s, padding=p, bias=not batch_norm)
        if batch_norm:
            self._layers[f"{name}_bn"] = nn.BatchNorm3d(out_channels)
        self._layers[f"{name}_relu"] = nn.ReLU(inplace=True)
        sizes = [_out_size(n, k[i], s[i], p[i]) for i, n in enumerate(sizes)]
        self._set_shape((out_channels, *sizes), name)
        self._sizes += [self.numel] * (3 if batch_norm else 2)
        return self

    def pool(
        self, name: str, kernel: int | Sequence[int], stride: int | Sequence[int] | None = None, padding: int | Sequence[int] = 0
    ) -> "Conv3dStack":
        k, p = list(_triple(kernel)), list(_triple(padding))
        s = list(_triple(stride if stride is not None else kernel))
        channels, *sizes = self.shape
        for axis, size in enumerate(sizes):
            if size + 2 * p[axis] < k[axis]:  # nothing left to pool on this axis: keep it as it is
                k[axis], s[axis], p[axis] = 1, 1, 0
        self._layers[name] = nn.MaxPool3d(tuple(k), stride=tuple(s), padding=tuple(p))
        sizes = [_out_size(n, k[i], s[i], p[i]) for i, n in enumerate(sizes)]
        self._set_shape((channels, *sizes), name)
        self._sizes.append(self.numel)
        return self

    def _set_shape(self, shape: tuple[int, ...], layer: str) -> None:
        if min(shape) < 1:
            raise ValueError(f"{self.source}: layer {layer} would output shape {list(shape)}; the input is too small")
        self.shape = shape

    @property
    def numel(self) -> int:
        n = 1
        for s in self.shape:
            n *= s
        return n

    def build(self) -> "ConvStack":
        return ConvStack(self._layers, self.in_shape, self._sizes)


def chunk_plan(batch: int, segment_bytes: Sequence[int], limit: int | None = None) -> tuple[int, int]:
    """``(segments, samples)``: run the first ``segments`` segments ``samples`` at a time.

    ``segment_bytes`` is the largest activation of each segment (the layers up to and including a
    pool) for one sample. The leading segments whose activations at ``batch`` exceed ``limit``
    (default ``CHUNK_BYTES``) are chunked, as many samples at a time as fit in it (at least one);
    ``(0, batch)`` means run everything at once.
    """
    limit = CHUNK_BYTES if limit is None else limit
    heavy = 0
    while heavy < len(segment_bytes) and segment_bytes[heavy] * batch > limit:
        heavy += 1
    samples = max(1, limit // max(segment_bytes[:heavy])) if heavy else batch
    return (0, batch) if samples >= batch else (heavy, samples)


class ConvStack(nn.Sequential):
    """An ``nn.Sequential`` of 3D conv / batch-norm / ReLU / pool layers, faster in CPU inference.

    In float32 CPU inference (eval mode, no autograd, see ``conv.fast_inference``) a conv followed
    by its ReLU runs as one call (the ReLU applied as the output is written), and the leading blocks
    with large activations run a few samples at a time (``chunk_plan``). Per sample the maths is
    the same, so the outputs equal the plain ``nn.Sequential`` ones to float32 rounding. In training,
    on other devices, while exporting, and for layers with hooks it is the plain ``nn.Sequential``.
    """

    def __init__(self, layers: OrderedDict[str, nn.Module], in_shape: tuple[int, ...], sizes: Sequence[int]) -> None:
        super().__init__(layers)
        self.in_shape = tuple(in_shape)
        ends, largest, biggest = [], [], 0
        for i, (layer, size) in enumerate(zip(layers.values(), sizes)):
            biggest = max(biggest, size * 4)  # float32
            if isinstance(layer, nn.MaxPool3d) or i == len(sizes) - 1:
                ends.append(i + 1)
                largest.append(biggest)
                biggest = 0
        self._segment_ends, self._segment_bytes = ends, largest
        values = list(layers.values())
        self._fusable = any(isinstance(a, Conv3d) and isinstance(b, nn.ReLU) for a, b in zip(values, values[1:]))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.training or not fast_inference(x, self.parameters()):
            return super().forward(x)
        heavy, samples = (0, x.shape[0])
        if tuple(x.shape[1:]) == self.in_shape:
            heavy, samples = chunk_plan(x.shape[0], self._segment_bytes)
        if not (heavy or self._fusable):
            return super().forward(x)
        layers = tuple(self._modules.values())
        start = 0
        if heavy:
            start = self._segment_ends[heavy - 1]
            x = torch.cat([_run(layers[:start], part) for part in x.split(samples)])
        return _run(layers[start:], x)


def _run(layers: Sequence[nn.Module], x: torch.Tensor) -> torch.Tensor:
    """Apply ``layers`` in order, a conv and the ReLU after it as one fused call."""
    i = 0
    while i < len(layers):
        layer = layers[i]
        after = layers[i + 1] if i + 1 < len(layers) else None
        if isinstance(layer, Conv3d) and isinstance(after, nn.ReLU) and not _hooked(layer) and not _hooked(after):
            x = layer.forward_relu(x)
            i += 2
        else:
            x = layer(x)
            i += 1
    return x


def _hooked(module: nn.Module) -> bool:
    return bool(module._forward_hooks or module._forward_pre_hooks)


def mlp(sizes: Sequence[int], dropout: float = 0.0, final_activation: bool = True) -> nn.Sequential:
    """Linear layers of the given widths with ReLU (and dropout) after each hidden one."""
    layers: OrderedDict[str, nn.Module] = OrderedDict()
    count = len(sizes) - 1
    for i in range(count):
        layers[f"fc{i}"] = Linear(sizes[i], sizes[i + 1])
        if i < count - 1 or final_activation:
            layers[f"relu{i}"] = nn.ReLU(inplace=True)
            if dropout > 0:
                layers[f"dropout{i}"] = nn.Dropout(dropout)
    return nn.Sequential(layers)


def xavier_init(module: nn.Module) -> None:
    """Xavier-uniform weights and zero biases for every conv and linear layer (the paper's choice)."""
    for m in module.modules():
        if isinstance(m, (nn.Conv2d, nn.Conv3d, nn.Linear)):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)
