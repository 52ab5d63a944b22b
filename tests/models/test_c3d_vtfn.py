"""C3D-VTFN against the paper's Table I and the sizes of Tables II, IV and V."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F

from graspstate.models import create_model
from graspstate.models.conv import Conv3d
from graspstate.models.profile import count_parameters, count_parameters_of

# Table I at 112x112 / 5 frames, counted by hand: visual convs 27,655,936 + fc1 33,558,528 +
# fc2 16,781,312 + tactile 7,808 + fc3 528,512 + fc4 387.
TABLE_I_FUSION = 78_532_483


def _meta(**config) -> torch.nn.Module:
    with torch.device("meta"):
        return create_model("c3d_vtfn", **config)


def test_fusion_parameter_count_is_table_i():
    assert count_parameters_of("c3d_vtfn") == TABLE_I_FUSION


@pytest.mark.parametrize("modality, paper_millions", [("fusion", 78.53), ("visual", 78.52), ("tactile", 0.01)])
def test_modality_sizes_match_table_v(modality, paper_millions):
    assert round(count_parameters_of("c3d_vtfn", modality=modality) / 1e6, 2) == paper_millions


def test_layers_are_table_i():
    model = _meta()
    convs = [m for m in model.visual.features if isinstance(m, torch.nn.Conv3d)]
    assert [c.out_channels for c in convs] == [64, 128, 256, 256, 512, 512, 512, 512]
    assert all(c.kernel_size == (3, 3, 3) and c.padding == (1, 1, 1) for c in convs)
    pools = [m for m in model.visual.features if isinstance(m, torch.nn.MaxPool3d)]
    assert [p.kernel_size for p in pools] == [(1, 2, 2), (2, 2, 2), (2, 2, 2), (1, 2, 2), (1, 2, 2)]
    assert pools[-1].padding == (0, 1, 1)
    assert model.visual.feature_shape == (512, 1, 4, 4)  # Table I: pool5 output 4x4x1x512
    assert model.visual.fc.fc0.in_features == 8192 and model.visual.fc.fc1.out_features == 4096
    tactile_convs = [m for m in model.tactile.features if isinstance(m, torch.nn.Conv3d)]
    assert [c.out_channels for c in tactile_convs] == [8, 16, 32]
    assert tactile_convs[-1].kernel_size == (3, 1, 1)
    assert model.tactile.feature_shape == (32, 1, 1, 1)
    assert (model.fc3.in_features, model.fc3.out_features) == (4096 + 32, 128)
    assert (model.fc4.in_features, model.fc4.out_features) == (128, 3)


def _pool5_side(image_size: int) -> int:
    side = image_size
    for _ in range(4):  # pool1..pool4 halve
        side //= 2
    return (side + 2 - 2) // 2 + 1  # pool5: kernel 2, stride 2, padding 1


@pytest.mark.parametrize("image_size", [32, 64, 112, 224, 512])
def test_fc1_input_follows_the_real_feature_shape(image_size):
    model = _meta(image_size=image_size)
    side = _pool5_side(image_size)
    assert model.visual.feature_shape == (512, 1, side, side)
    assert model.visual.fc.fc0.in_features == 512 * side * side
    expected = TABLE_I_FUSION + (512 * side * side - 8192) * 4096
    assert count_parameters(model) == expected
    visual, tactile = model.example_inputs(2)
    assert model(visual, tactile).shape == (2, 3)


@pytest.mark.parametrize("seq_len", [3, 4, 5, 6, 7, 8])
def test_sequence_lengths_run_with_twice_as_many_tactile_frames(seq_len):
    model = _meta(seq_len=seq_len)
    visual, tactile = model.example_inputs(2)
    assert tactile.shape[2] == 2 * seq_len
    assert model(visual, tactile).shape == (2, 3)
    frames = 2 if seq_len == 8 else 1  # 8 frames survive pool2 and pool3 as 2; fewer end as 1
    assert model.visual.feature_shape == (512, frames, 4, 4)
    assert model.tactile.feature_shape == (32, frames, 1, 1)


def test_forward_backward_on_cpu_small():
    torch.manual_seed(0)
    model = create_model("c3d_vtfn", image_size=16)
    visual, tactile = model.example_inputs(3)
    logits = model(visual, tactile)
    assert logits.shape == (3, 3) and torch.isfinite(logits).all()
    logits.sum().backward()
    missing = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert missing == []


def test_xavier_initialisation():
    model = create_model("c3d_vtfn", modality="tactile")
    for name, module in model.named_modules():
        if isinstance(module, (torch.nn.Conv3d, torch.nn.Linear)):
            fan_out = module.weight.shape[0] * module.weight[0, 0].numel()
            bound = math.sqrt(6.0 / (module.weight[0].numel() + fan_out))
            assert module.weight.abs().max() <= bound, name
            assert module.weight.abs().max() > 0.8 * bound, name  # uniform over the whole range
            assert torch.count_nonzero(module.bias) == 0, name


def test_dropout_active_only_in_training():
    model = create_model("c3d_vtfn", modality="tactile")  # fc3's dropout; the cheap variant
    visual, tactile = model.example_inputs(2)
    model.eval()
    with torch.no_grad():
        assert torch.equal(model(visual, tactile), model(visual, tactile))
    model.train()
    with torch.no_grad():
        assert not torch.equal(model(visual, tactile), model(visual, tactile))


def test_fast_conv_matches_reference_and_trains():
    from torch.utils.flop_counter import FlopCounterMode

    torch.manual_seed(0)
    conv = Conv3d(4, 6, 3, padding=1)
    x = torch.randn(1, 4, 3, 9, 9, requires_grad=True)
    reference = F.conv3d(x, conv.weight.contiguous(), conv.bias, padding=1)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        fast = conv(x)
    assert "aten.mkldnn_convolution" in {str(op) for op in counter.get_flop_counts()["Global"]}
    assert torch.allclose(fast, reference, atol=1e-5)
    with FlopCounterMode(display=False) as counter:
        trained = conv(x)  # with autograd: PyTorch's own dispatch and backward
    assert "aten.mkldnn_convolution" not in {str(op) for op in counter.get_flop_counts()["Global"]}
    assert torch.allclose(trained, reference, atol=1e-5)
    trained.sum().backward()
    assert x.grad is not None and conv.weight.grad is not None


def test_onednn_switch_gives_the_same_outputs():
    from graspstate.models.conv import onednn_conv

    torch.manual_seed(0)
    model = create_model("compact_c3d", image_size=32).eval()
    visual, tactile = model.example_inputs(1)
    from torch.utils.flop_counter import FlopCounterMode

    def run() -> tuple[torch.Tensor, set[str]]:
        with FlopCounterMode(display=False) as counter, torch.no_grad():
            out = model(visual, tactile)
        return out, {str(op) for op in counter.get_flop_counts()["Global"]}

    fast, fast_ops = run()
    with onednn_conv(False):
        stock, stock_ops = run()
    assert "aten.mkldnn_convolution" in fast_ops and "aten.convolution" not in fast_ops
    assert "aten.mkldnn_convolution" not in stock_ops
    assert torch.allclose(fast, stock, atol=1e-5)
