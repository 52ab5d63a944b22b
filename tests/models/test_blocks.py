"""ConvStack's fast CPU inference (fused conv+ReLU, chunked leading blocks) against the stock network."""

from __future__ import annotations

import pytest
import torch
from torch.utils.flop_counter import FlopCounterMode

from graspstate.models import blocks, create_model
from graspstate.models.blocks import chunk_plan
from graspstate.models.conv import Conv3d, onednn_conv, stock_copy
from tests.models.helpers import lively

MIB = 2**20


def test_chunk_plan_of_c3d_vtfn():
    with torch.device("meta"):
        model = create_model("c3d_vtfn")
    per_sample = model.visual.features._segment_bytes
    assert per_sample[:2] == [64 * 5 * 112 * 112 * 4, 128 * 5 * 56 * 56 * 4]  # conv1, conv2 outputs
    assert chunk_plan(8, per_sample) == (2, 1)  # blocks 1-2 one sample at a time
    assert chunk_plan(2, per_sample) == (1, 1)  # conv2's 2 x 8 MB fit in 16 MiB
    assert chunk_plan(1, per_sample) == (0, 1)  # one sample: nothing to split
    assert chunk_plan(8, per_sample, limit=64 * MIB) == (1, 4)
    assert chunk_plan(8, per_sample, limit=2**40) == (0, 8)


def test_chunk_plan_rules():
    assert chunk_plan(8, [4 * MIB, 1 * MIB, 8 * MIB], limit=16 * MIB) == (1, 4)  # stops at the first light segment
    assert chunk_plan(8, [40 * MIB, 3 * MIB], limit=16 * MIB) == (2, 1)  # a sample over the limit: one at a time
    assert chunk_plan(3, [8 * MIB], limit=16 * MIB) == (1, 2)
    assert chunk_plan(2, [8 * MIB], limit=16 * MIB) == (0, 2)
    assert chunk_plan(8, [], limit=16 * MIB) == (0, 8)


def _ops(fn) -> set[str]:
    with FlopCounterMode(display=False) as counter, torch.inference_mode():
        fn()
    return {str(op) for op in counter.get_flop_counts()["Global"]}


@pytest.mark.parametrize("architecture", ["paper", "table1"])
def test_fast_path_equals_the_stock_network(monkeypatch, architecture):
    # a small limit so that the leading blocks are chunked at 64 px as they are at 112 px
    monkeypatch.setattr(blocks, "CHUNK_BYTES", 2 * MIB)
    model = lively(create_model("c3d_vtfn", architecture=architecture, image_size=64, length=4))
    stock = stock_copy(model)
    for batch in (1, 8):
        visual, tactile = model.example_inputs(batch, generator=torch.Generator().manual_seed(batch))
        heavy, _ = chunk_plan(batch, model.visual.features._segment_bytes)
        assert heavy == 0 if batch == 1 else 1 <= heavy < len(model.visual.features._segment_bytes)
        with torch.inference_mode():
            fast = model(visual, tactile)
            with onednn_conv(False):
                reference = stock(visual, tactile)
        assert reference.abs().max() > 0.1  # O(1) logits, so the tolerance means something
        torch.testing.assert_close(fast, reference, rtol=1e-4, atol=1e-4)
        assert "mkldnn._convolution_pointwise" in _ops(lambda: model(visual, tactile))
        with onednn_conv(False):
            assert not {op for op in _ops(lambda: stock(visual, tactile)) if op.startswith("mkldnn")}


def test_fast_path_at_the_paper_size_equals_the_stock_network():
    model = lively(create_model("c3d_vtfn"))
    visual, tactile = model.example_inputs(2, generator=torch.Generator().manual_seed(0))
    assert chunk_plan(2, model.visual.features._segment_bytes) == (1, 1)  # chunked at the default limit
    with torch.inference_mode():
        fast = model(visual, tactile)
        with onednn_conv(False):
            reference = stock_copy(model)(visual, tactile)
    torch.testing.assert_close(fast, reference, rtol=1e-4, atol=1e-4)


def test_hooks_and_training_see_every_layer():
    model = create_model("c3d_vtfn", image_size=32, length=4).eval()
    seen: list[str] = []
    for name, module in model.visual.features.named_children():
        module.register_forward_hook(lambda mod, inp, out, name=name: seen.append(name))
    visual, tactile = model.example_inputs(2)
    with torch.inference_mode():
        model(visual, tactile)
    assert seen == list(model.visual.features._modules)  # hooked layers are not fused away
    model.train()
    out = model(visual, tactile)
    out.sum().backward()
    conv = next(m for m in model.visual.features if isinstance(m, Conv3d))
    assert conv.weight.grad is not None
