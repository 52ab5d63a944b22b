"""Building blocks of the model families: a shape-tracked 3D conv stack, MLP heads, the init."""

from __future__ import annotations

from collections import OrderedDict
from typing import Sequence

from torch import nn

from graspstate.models.conv import Conv3d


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
        self.source = source
        self._layers: OrderedDict[str, nn.Module] = OrderedDict()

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

    def build(self) -> nn.Sequential:
        return nn.Sequential(self._layers)


def mlp(sizes: Sequence[int], dropout: float = 0.0, final_activation: bool = True) -> nn.Sequential:
    """Linear layers of the given widths with ReLU (and dropout) after each hidden one."""
    layers: OrderedDict[str, nn.Module] = OrderedDict()
    count = len(sizes) - 1
    for i in range(count):
        layers[f"fc{i}"] = nn.Linear(sizes[i], sizes[i + 1])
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
