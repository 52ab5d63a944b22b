"""Blocks shared by the model families: the common config, input checks, shape-tracked 3D stacks.

Every model maps ``visual [N, 3, m, H, W]`` and ``tactile [N, 3, 2m, 4, 4]`` to logits ``[N, C]``.
The shared base class owns that contract (shape checks, modality handling, ``model.config``) so
that each family only writes its branches.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar, Iterator, Sequence

import torch
from torch import nn
from torch.utils.flop_counter import conv_flop_count, register_flop_formula

MODALITIES = ("fusion", "visual", "tactile")
INPUT_CHANNELS = 3  # RGB for the camera, (x, y, z) for the taxels
TACTILE_GRID = 4  # the XELA pad is 4 x 4 taxels
TACTILE_RATE_FACTOR = 2  # tactile runs at twice the camera rate, so 2m tactile frames per window


@dataclass
class ModelConfig:
    """Options every model family accepts; families subclass it to add their own.

    ``modality`` picks the inputs used, ``seq_len`` is the number of visual frames ``m`` (the
    tactile window has ``2m``), ``image_size`` the square visual frame side.
    """

    modality: str = "fusion"
    seq_len: int = 5
    image_size: int = 112
    num_classes: int = 3

    # Families narrow these; checked in __post_init__ so a bad config fails before any allocation.
    supported_modalities: ClassVar[tuple[str, ...]] = MODALITIES
    min_image_size: ClassVar[int] = 1

    def __post_init__(self) -> None:
        if self.modality not in self.supported_modalities:
            raise ValueError(
                f"{type(self).__name__}.modality: expected one of {list(self.supported_modalities)}, "
                f"received {self.modality!r}"
            )
        for field, minimum in (("seq_len", 1), ("image_size", self.min_image_size), ("num_classes", 2)):
            value = getattr(self, field)
            if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
                raise ValueError(
                    f"{type(self).__name__}.{field}: expected an integer >= {minimum}, received {value!r}"
                )

    @property
    def uses_visual(self) -> bool:
        return self.modality in ("fusion", "visual")

    @property
    def uses_tactile(self) -> bool:
        return self.modality in ("fusion", "tactile")

    @property
    def tactile_len(self) -> int:
        return TACTILE_RATE_FACTOR * self.seq_len

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any], source: str = "config") -> "ModelConfig":
        """Build from a mapping, naming any key the family does not know (typos fail loudly)."""
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(
                f"{source}: unknown option(s) {unknown} for {cls.__name__}; expected a subset of {sorted(known)}"
            )
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | Path) -> "ModelConfig":
        import yaml

        path = Path(path)
        values = yaml.safe_load(path.read_text()) or {}
        if not isinstance(values, dict):
            raise ValueError(f"{path}: expected a mapping of model options, received {type(values).__name__}")
        return cls.from_dict(values, source=str(path))


def _shape_text(shape: Sequence[int | str]) -> str:
    return "[" + ", ".join(str(s) for s in shape) + "]"


class GraspStateModel(nn.Module):
    """Base of every registered model: checks inputs, drops the unused modality, then ``_logits``."""

    name: ClassVar[str] = ""  # set by the registry
    config_class: ClassVar[type[ModelConfig]] = ModelConfig

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        if not isinstance(cfg, self.config_class):
            raise TypeError(f"{type(self).__name__} needs a {self.config_class.__name__}, received {type(cfg).__name__}")
        self.cfg = cfg

    @property
    def config(self) -> dict[str, Any]:
        """JSON-able; ``create_model(**model.config)`` rebuilds this model."""
        return {"name": self.name, **self.cfg.to_dict()}

    def visual_shape(self) -> tuple[int, int, int, int]:
        """Per-sample visual shape (channels, frames, height, width)."""
        size = self.cfg.image_size
        return (INPUT_CHANNELS, self.cfg.seq_len, size, size)

    def tactile_shape(self) -> tuple[int, int, int, int]:
        """Per-sample tactile shape (axes, frames, rows, columns)."""
        return (INPUT_CHANNELS, self.cfg.tactile_len, TACTILE_GRID, TACTILE_GRID)

    def example_inputs(
        self, batch_size: int = 1, device: torch.device | str | None = None, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Random inputs of the right shapes (None for an unused modality), for profiling and export."""
        device = device if device is not None else _module_device(self)

        def draw(shape: tuple[int, ...]) -> torch.Tensor:
            if torch.device(device).type == "meta":
                return torch.empty((batch_size, *shape), device=device)
            return torch.randn((batch_size, *shape), generator=generator).to(device)

        visual = draw(self.visual_shape()) if self.cfg.uses_visual else None
        tactile = draw(self.tactile_shape()) if self.cfg.uses_tactile else None
        return visual, tactile

    def _check(self, which: str, x: torch.Tensor | None, shape: tuple[int, ...]) -> torch.Tensor:
        expected = _shape_text(("N", *shape))
        if x is None:
            raise ValueError(
                f"{self.name} ({self.cfg.modality}): {which} input is required; expected shape {expected}, received None"
            )
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{self.name}: {which} input must be a torch.Tensor of shape {expected}, received {type(x).__name__}")
        if x.dim() != len(shape) + 1 or tuple(x.shape[1:]) != shape:
            raise ValueError(f"{self.name}: {which} input: expected shape {expected}, received {_shape_text(x.shape)}")
        if not x.is_floating_point():
            raise ValueError(f"{self.name}: {which} input: expected a floating-point tensor, received {x.dtype}")
        return x

    def forward(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        visual = self._check("visual", visual, self.visual_shape()) if self.cfg.uses_visual else None
        tactile = self._check("tactile", tactile, self.tactile_shape()) if self.cfg.uses_tactile else None
        if visual is not None and tactile is not None and visual.shape[0] != tactile.shape[0]:
            raise ValueError(
                f"{self.name}: batch sizes differ: visual has {visual.shape[0]} samples, tactile has {tactile.shape[0]}"
            )
        return self._logits(visual, tactile)

    def _logits(self, visual: torch.Tensor | None, tactile: torch.Tensor | None) -> torch.Tensor:
        raise NotImplementedError


def _module_device(module: nn.Module) -> torch.device:
    for tensor in module.parameters():
        return tensor.device
    return torch.device("cpu")


@register_flop_formula(torch.ops.aten.mkldnn_convolution)
def _mkldnn_conv_flop(x_shape, w_shape, _bias, _padding, _stride, _dilation, _groups, out_shape=None, **kwargs) -> int:
    """Let PyTorch's FLOP counter see the oneDNN convolutions ``Conv3d`` calls directly on CPU."""
    return conv_flop_count(x_shape, w_shape, out_shape, transposed=False)


_ONEDNN_CONV = True


@contextmanager
def onednn_conv(enabled: bool) -> Iterator[None]:
    """Switch ``Conv3d``'s direct oneDNN path on or off (to benchmark against PyTorch's own choice)."""
    global _ONEDNN_CONV
    previous, _ONEDNN_CONV = _ONEDNN_CONV, enabled
    try:
        yield
    finally:
        _ONEDNN_CONV = previous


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
            _ONEDNN_CONV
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


def check_probability(cfg: ModelConfig, field: str, allow_one: bool = False) -> None:
    value = getattr(cfg, field)
    number = isinstance(value, (int, float)) and not isinstance(value, bool)
    if not number or not (0.0 <= value and (value <= 1.0 if allow_one else value < 1.0)):
        interval = "[0, 1]" if allow_one else "[0, 1)"
        raise ValueError(f"{type(cfg).__name__}.{field}: expected a probability in {interval}, received {value!r}")


def check_dropout(cfg: ModelConfig, value: float) -> None:
    check_probability(cfg, "dropout")


def check_positive_int(cfg: ModelConfig, field: str) -> None:
    value = getattr(cfg, field)
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{type(cfg).__name__}.{field}: expected a positive integer, received {value!r}")
