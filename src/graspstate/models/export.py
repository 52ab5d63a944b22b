"""ONNX export of any registered model, and a check of onnxruntime against PyTorch.

The graph's inputs are named ``visual`` and ``tactile`` (only those the model's modality uses),
its output ``logits``; the batch axis is dynamic. Export uses PyTorch's TorchScript-based exporter
(the torch.export-based one needs the ``onnxscript`` package, which this project does not ship).
"""

from __future__ import annotations

import copy
import warnings
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import torch
from torch import nn

from graspstate import atomic
from graspstate.models.base import GraspStateModel
from graspstate.models.checkpoint import load_model
from graspstate.models.registry import create_model

DEFAULT_OPSET = 17
TOLERANCE = 1e-4
ONNX_SIZE_LIMIT = 2**31 - 1  # a protobuf file cannot exceed 2 GiB


class _OnnxAdapter(nn.Module):
    """Positional inputs for exactly the modalities used (ONNX has no notion of a None input)."""

    def __init__(self, model: GraspStateModel) -> None:
        super().__init__()
        self.model = model
        self.uses_visual = model.cfg.uses_visual
        self.uses_tactile = model.cfg.uses_tactile

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        it = iter(inputs)
        visual = next(it) if self.uses_visual else None
        tactile = next(it) if self.uses_tactile else None
        return self.model(visual, tactile)


@contextmanager
def _eval_on_cpu(model: GraspStateModel) -> Iterator[GraspStateModel]:
    """The model in eval mode on CPU, leaving the caller's model as it was (a copy only if off CPU)."""
    if any(t.device.type != "cpu" for t in model.state_dict().values()):
        yield copy.deepcopy(model).to("cpu").eval()
        return
    was_training = model.training
    model.eval()
    try:
        yield model
    finally:
        model.train(was_training)


def input_names(model: GraspStateModel) -> list[str]:
    return [n for n, used in (("visual", model.cfg.uses_visual), ("tactile", model.cfg.uses_tactile)) if used]


def export_onnx(model: GraspStateModel, path: str | Path, opset: int = DEFAULT_OPSET, batch_size: int = 1) -> Path:
    """Write ``model`` (in eval mode, on CPU) as ONNX to ``path`` via a temporary file."""
    if not isinstance(model, GraspStateModel):
        raise TypeError(f"export_onnx needs a registered graspstate model, received {type(model).__name__}")
    size = sum(p.numel() * p.element_size() for p in model.parameters())
    if size > ONNX_SIZE_LIMIT:
        raise ValueError(f"{model.name}: {size / 2**30:.2f} GiB of weights exceed ONNX's 2 GiB single-file limit")
    with atomic.temp_file(path) as tmp:
        _export_to(model, tmp, opset, batch_size)
    return Path(path)


def _export_to(model: GraspStateModel, tmp: Path, opset: int, batch_size: int) -> None:
    """Trace ``model`` into the file ``tmp`` (the caller renames it into place)."""
    with _eval_on_cpu(model) as cpu_model, warnings.catch_warnings():
        names = input_names(cpu_model)
        inputs = tuple(x for x in cpu_model.example_inputs(batch_size, device="cpu") if x is not None)
        # The legacy exporter warns that it is legacy, and about shape checks that it traces as
        # constants; both are expected here (the shapes other than the batch are fixed).
        warnings.simplefilter("ignore")
        torch.onnx.export(
            _OnnxAdapter(cpu_model),
            inputs,
            tmp,
            dynamo=False,
            input_names=names,
            output_names=["logits"],
            dynamic_axes={name: {0: "batch"} for name in [*names, "logits"]},
            opset_version=opset,
        )


def onnx_max_abs_error(model: GraspStateModel, path: str | Path, batch_size: int = 2, seed: int = 0) -> float:
    """Largest |onnxruntime - PyTorch| over the logits of one random batch."""
    import onnxruntime as ort  # lazy: the optional [export] extra

    generator = torch.Generator().manual_seed(seed)
    with _eval_on_cpu(model) as cpu_model, torch.inference_mode():
        visual, tactile = cpu_model.example_inputs(batch_size, device="cpu", generator=generator)
        expected = cpu_model(visual, tactile).numpy()
        names = input_names(cpu_model)
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    feeds = {name: x.numpy() for name, x in zip(names, [t for t in (visual, tactile) if t is not None])}
    (received,) = session.run(["logits"], feeds)
    if received.shape != expected.shape:
        raise ValueError(f"{path}: onnxruntime returned logits of shape {list(received.shape)}, expected {list(expected.shape)}")
    return float(np.max(np.abs(received - expected)))


def export_and_verify(
    model: GraspStateModel, path: str | Path, opset: int = DEFAULT_OPSET, tolerance: float = TOLERANCE, batch_size: int = 2
) -> float:
    """Export, then check onnxruntime against PyTorch; raise if they differ by more than ``tolerance``."""
    # Checked on the temporary file: a model that does not reproduce PyTorch is never renamed into
    # place, and whatever ``path`` held before (a good export) stays.
    with atomic.temp_file(path) as tmp:
        _export_to(model, tmp, opset, 1)
        error = onnx_max_abs_error(model, tmp, batch_size=batch_size)
        if not error <= tolerance:
            raise ValueError(f"{path}: onnxruntime differs from PyTorch by {error:.3g} (max abs), more than "
                             f"{tolerance:g}; nothing was written")
    return error


def export_command(
    out: str | Path,
    checkpoint: str | Path | None = None,
    name: str | None = None,
    opset: int = DEFAULT_OPSET,
    verify: bool = True,
    **config,
) -> int:
    """``graspstate export``: write a checkpoint's model (or a freshly initialised one) as ONNX."""
    if (checkpoint is None) == (name is None):
        raise ValueError("export: give exactly one of a checkpoint directory or a model name")
    if checkpoint is not None:
        if config:
            raise ValueError(f"export: options {sorted(config)} come from the checkpoint's config.json, not the command line")
        model = load_model(checkpoint)
    else:
        model = create_model(name, **config)
        print(f"note: exporting {name} with freshly initialised (untrained) weights")
    if verify:
        error: float | None = export_and_verify(model, out, opset=opset)  # raises beyond TOLERANCE
    else:
        error = None
        export_onnx(model, out, opset=opset)
    path = Path(out)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, inputs {input_names(model)}, dynamic batch)")
    if error is not None:
        print(f"onnxruntime matches PyTorch: max abs difference {error:.3g} <= {TOLERANCE:g}")
    return 0
