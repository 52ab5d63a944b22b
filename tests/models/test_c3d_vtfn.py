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
# fc2 16,781,312 + tactile convs 5,696 + fc3 528,512 + fc4 387 (the reference: no tactile FCs).
TABLE_I_FUSION = 78_530_371
TACTILE_FCS = 2 * (32 * 32 + 32)  # the text's two 32-wide tactile FC layers (tactile_fc=True)


def _meta(**config) -> torch.nn.Module:
    with torch.device("meta"):
        return create_model("c3d_vtfn", **config)


def _convs(features: torch.nn.Module) -> list[torch.nn.Conv3d]:
    return [m for m in features if isinstance(m, torch.nn.Conv3d)]


def test_fusion_parameter_count_is_table_i():
    assert count_parameters_of("c3d_vtfn") == TABLE_I_FUSION
    assert count_parameters_of("c3d_vtfn", tactile_fc=True) == TABLE_I_FUSION + TACTILE_FCS


@pytest.mark.parametrize("modality, paper_millions", [("fusion", 78.53), ("visual", 78.52), ("tactile", 0.01)])
def test_modality_sizes_match_table_v(modality, paper_millions):
    assert round(count_parameters_of("c3d_vtfn", modality=modality) / 1e6, 2) == paper_millions


def test_layers_are_table_i():
    model = _meta()
    convs = _convs(model.visual.features)
    assert [c.out_channels for c in convs] == [64, 128, 256, 256, 512, 512, 512, 512]
    assert all(c.kernel_size == (3, 3, 3) and c.padding == (1, 1, 1) for c in convs)
    pools = [m for m in model.visual.features if isinstance(m, torch.nn.MaxPool3d)]
    assert [p.kernel_size for p in pools] == [(1, 2, 2), (2, 2, 2), (2, 2, 2), (1, 2, 2), (1, 2, 2)]
    assert pools[-1].padding == (0, 1, 1)  # Table I prints (1,0,0); 7x7 -> 4x4 needs (0,1,1)
    assert model.visual.feature_shape == (512, 1, 4, 4)  # Table I: pool5 output 4x4x1x512
    assert model.visual.fc.fc0.in_features == 8192 and model.visual.fc.fc1.out_features == 4096
    tactile_convs = _convs(model.tactile.features)
    assert [c.out_channels for c in tactile_convs] == [8, 16, 32]
    assert tactile_convs[-1].kernel_size == (3, 1, 1)
    assert model.tactile.feature_shape == (32, 1, 1, 1)
    assert (model.fc3.in_features, model.fc3.out_features) == (4096 + 32, 128)
    assert (model.fc4.in_features, model.fc4.out_features) == (128, 3)


def test_both_architectures_are_one_network_at_the_default():
    paper, table1 = _meta().state_dict(), _meta(architecture="table1").state_dict()
    assert {k: v.shape for k, v in paper.items()} == {k: v.shape for k, v in table1.items()}


# Table IV (image size, 5 frames) and Table II (visual length m, tactile 2m, 112 px), as printed.
TABLE_IV = {32: 55.53, 64: 64.37, 112: 78.53, 224: 92.69, 512: 106.84}
TABLE_II = {3: 78.53, 4: 78.53, 5: 78.53, 6: 78.54, 7: 78.54, 8: 78.54}


@pytest.mark.parametrize("image_size", sorted(TABLE_IV))
def test_table_iv_sizes(image_size):
    model = _meta(image_size=image_size)
    assert round(count_parameters(model) / 1e6, 2) == TABLE_IV[image_size]
    assert model.visual.feature_shape == (512, 1, 4, 4)  # fc1 stays at 8,192 inputs
    visual, tactile = model.example_inputs(2)
    assert model(visual, tactile).shape == (2, 3)


@pytest.mark.parametrize("length", sorted(TABLE_II))
def test_table_ii_sizes(length):
    model = _meta(length=length)
    assert round(count_parameters(model) / 1e6, 2) == TABLE_II[length]
    visual, tactile = model.example_inputs(2)
    assert tactile.shape[2] == 2 * length
    assert model(visual, tactile).shape == (2, 3)
    assert model.visual.feature_shape == (512, 1, 4, 4)
    # the reference's tactile branch: no conv8 below 8 frames, a 64-channel conv9 from 12
    widths = {6: [8, 16], 8: [8, 16, 32], 10: [8, 16, 32]}.get(2 * length, [8, 16, 32, 64])
    assert [c.out_channels for c in _convs(model.tactile.features)] == widths
    assert model.tactile.feature_shape == (widths[-1], 1, 1, 1)
    assert model.fc3.in_features == 4096 + widths[-1]


def test_size_variants_add_and_remove_blocks_like_the_reference():
    small = _meta(image_size=32)  # three blocks; conv3b widens to 512
    assert [c.out_channels for c in _convs(small.visual.features)] == [64, 128, 256, 512]
    large = _meta(image_size=224)  # six blocks; the pool that meets 7x7 pads
    assert [c.out_channels for c in _convs(large.visual.features)] == [64, 128, 256, 256] + [512] * 6
    pools = [m for m in large.visual.features if isinstance(m, torch.nn.MaxPool3d)]
    assert [p.padding for p in pools][-2:] == [(0, 0, 0), (0, 1, 1)]
    assert len(_convs(_meta(image_size=512).visual.features)) == 12
    with_fcs = _meta(length=8, tactile_fc=True)  # the text's tactile FCs keep fc3 at 4096 + 32
    assert with_fcs.fc3.in_features == 4096 + 32 and with_fcs.tactile.fc.fc0.in_features == 64


@pytest.mark.parametrize("image_size", [32, 64, 112, 224, 512])
def test_table1_architecture_lets_fc1_follow_pool5(image_size):
    model = _meta(image_size=image_size, architecture="table1")
    side = image_size // 16
    side = (side + 2 - 2) // 2 + 1  # pool1..pool4 halve; pool5: kernel 2, stride 2, padding 1
    assert model.visual.feature_shape == (512, 1, side, side)
    assert count_parameters(model) == TABLE_I_FUSION + (512 * side * side - 8192) * 4096
    assert round(count_parameters(_meta(length=8, architecture="table1")) / 1e6, 2) == 112.09


def test_fusion_dropout_is_its_own_option():
    model = _meta(fusion_dropout=0.2)
    assert model.dropout.p == 0.2
    assert [m.p for m in model.visual.fc if isinstance(m, torch.nn.Dropout)] == [0.5, 0.5]
    assert _meta().dropout.p == 0.5
    with pytest.raises(ValueError, match="fusion_dropout"):
        _meta(fusion_dropout=1.5)
    with pytest.raises(ValueError, match="architecture"):
        _meta(architecture="c3d")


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
    conv = Conv3d(16, 32, 3, padding=1)  # 3.5 M multiply-adds: the direct kernel's side of the rule
    x = torch.randn(1, 16, 4, 8, 8, requires_grad=True)
    reference = F.conv3d(x, conv.weight.contiguous(), conv.bias, padding=1)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        fast = conv(x)
    assert "mkldnn._convolution_pointwise" in {str(op) for op in counter.get_flop_counts()["Global"]}
    assert torch.allclose(fast, reference, atol=1e-5)
    with FlopCounterMode(display=False) as counter:
        trained = conv(x)  # with autograd: PyTorch's own dispatch and backward
    assert {str(op) for op in counter.get_flop_counts()["Global"]} == {"aten.convolution"}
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
    assert "mkldnn._convolution_pointwise" in fast_ops  # and stock dispatch for the tiny convs
    assert not {op for op in stock_ops if op.startswith("mkldnn")}
    assert torch.allclose(fast, stock, atol=1e-5)
