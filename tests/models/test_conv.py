"""The per-shape kernel rule of models/conv.py, and that every kernel computes the same thing."""

from __future__ import annotations

import copy

import pytest
import torch
import torch.nn.functional as F
from torch.utils.flop_counter import FlopCounterMode

from graspstate.models.conv import Conv3d, Linear, conv_kernel, linear_kernel, onednn_conv


def _ops(fn) -> set[str]:
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        fn()
    return {str(op) for op in counter.get_flop_counts()["Global"]}


# (batch, in, out, output T*H*W, taps) of C3D-VTFN's layers at 112x112, 5 frames
VISUAL = [(1, 3, 64, 5 * 112 * 112, 27), (1, 64, 128, 5 * 56 * 56, 27), (1, 512, 512, 7 * 7, 27),
          (8, 3, 64, 5 * 112 * 112, 27), (8, 512, 512, 7 * 7, 27)]
TACTILE = [(1, 3, 8, 10 * 4 * 4, 27), (8, 3, 8, 10 * 4 * 4, 27), (8, 8, 16, 5 * 2 * 2, 27), (8, 16, 32, 2, 3)]


@pytest.mark.parametrize("shape", VISUAL)
def test_visual_convs_take_the_direct_kernel(shape):
    assert conv_kernel(*shape) == "direct"


@pytest.mark.parametrize("shape", TACTILE)
def test_tiny_convs_take_stock_dispatch(shape):
    assert conv_kernel(*shape) == "stock"  # oneDNN's fixed cost per call exceeds the work


def test_a_short_reduction_takes_stock_dispatch():
    # the compact model's stem: 3 channels x 1x4x4 taps = 48 values per output, at any batch
    assert conv_kernel(8, 3, 16, 5 * 28 * 28, 16) == "stock"
    assert conv_kernel(8, 4, 16, 5 * 28 * 28, 16) == "direct"


def test_the_mac_threshold_is_the_boundary():
    assert conv_kernel(1, 64, 64, 1, 27) == "stock"  # 110,592 multiply-adds
    assert conv_kernel(1, 64, 64, 18, 27) == "stock"  # 1,990,656 < 2 M
    assert conv_kernel(1, 64, 64, 19, 27) == "direct"  # 2,101,248


def test_linear_rule_rows_and_size():
    assert [linear_kernel(rows, 8192, 4096) for rows in (1, 2, 3, 4, 8, 64)] == ["stock"] * 3 + ["direct"] * 3
    assert linear_kernel(8, 4128, 128) == "stock"  # fc3: 0.5 M weights, MKL's call is cheaper


def _conv_pair(in_channels: int, out_channels: int, kernel, stride=1, padding=1) -> tuple[Conv3d, torch.nn.Conv3d]:
    torch.manual_seed(0)
    fast = Conv3d(in_channels, out_channels, kernel, stride=stride, padding=padding)
    plain = torch.nn.Conv3d(in_channels, out_channels, kernel, stride=stride, padding=padding)
    with torch.no_grad():
        plain.weight.copy_(fast.weight)
        plain.bias.copy_(fast.bias)
    return fast, plain


@pytest.mark.parametrize("in_channels, out_channels, kernel, stride, padding, input_shape, kernel_name", [
    (16, 32, 3, 1, 1, (1, 16, 4, 8, 8), "direct"),
    (64, 64, 3, 1, 1, (2, 64, 2, 9, 9), "direct"),  # packed weight (>= 64 input channels)
    (3, 8, 3, 1, 1, (1, 3, 10, 4, 4), "stock"),
    (3, 16, (1, 4, 4), (1, 4, 4), 0, (2, 3, 5, 16, 16), "stock"),
])
def test_every_kernel_matches_a_plain_conv(in_channels, out_channels, kernel, stride, padding, input_shape, kernel_name):
    fast, plain = _conv_pair(in_channels, out_channels, kernel, stride, padding)
    x = torch.randn(input_shape)
    with torch.no_grad():
        assert fast.kernel_for(x) == kernel_name
        reference = plain(x)
        torch.testing.assert_close(fast(x), reference, rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(fast.forward_relu(x), torch.relu(reference), rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(fast(x.contiguous(memory_format=torch.channels_last_3d)), reference, rtol=1e-4, atol=1e-5)
    ops = _ops(lambda: fast(x))
    if kernel_name == "direct":
        assert "mkldnn._convolution_pointwise" in ops and "aten.convolution" not in ops
    else:
        assert ops == {"aten.convolution"}


def test_autograd_and_the_switch_take_the_module():
    fast, plain = _conv_pair(16, 32, 3)
    x = torch.randn(1, 16, 4, 8, 8, requires_grad=True)
    assert fast.kernel_for(x) == "module"  # autograd on: PyTorch's dispatch and its backward
    out = fast(x)
    torch.testing.assert_close(out, plain(x), rtol=1e-4, atol=1e-5)
    out.sum().backward()
    assert x.grad is not None and fast.weight.grad is not None
    with onednn_conv(False), torch.no_grad():
        assert fast.kernel_for(x) == "module"
        assert "mkldnn._convolution_pointwise" not in _ops(lambda: fast(x))


def test_a_changed_weight_is_repacked():
    fast, plain = _conv_pair(64, 64, 3)
    x = torch.randn(1, 64, 2, 9, 9)
    with torch.no_grad():
        fast(x)  # builds the packed copy
        fast.weight.mul_(-2.0)  # in place, as an optimiser step or load_state_dict does
        plain.weight.mul_(-2.0)
        torch.testing.assert_close(fast(x), plain(x), rtol=1e-4, atol=1e-5)
        fast.load_state_dict({"weight": torch.ones_like(fast.weight), "bias": fast.bias.clone()})
        plain.weight.fill_(1.0)
        torch.testing.assert_close(fast(x), plain(x), rtol=1e-4, atol=1e-4)


def test_a_module_with_packed_weights_can_be_copied():
    fast, _ = _conv_pair(64, 64, 3)
    x = torch.randn(1, 64, 2, 9, 9)
    with torch.no_grad():
        before = fast(x)
        twin = copy.deepcopy(fast)
        torch.testing.assert_close(twin(x), before)


def test_linear_kernels_match_plain_linear():
    torch.manual_seed(0)
    fast = Linear(2048, 512)
    for rows, ops in ((2, {"aten.addmm"}), (8, {"mkldnn._linear_pointwise"})):
        x = torch.randn(rows, 2048)
        with torch.no_grad():
            torch.testing.assert_close(fast(x), F.linear(x, fast.weight, fast.bias), rtol=1e-4, atol=1e-5)
        assert _ops(lambda: fast(x)) == ops
