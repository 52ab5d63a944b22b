"""FLOP counting, timing helpers and the models table."""

from __future__ import annotations

import pytest
import torch

from graspstate.models import create_model
from graspstate.models.profile import (
    count_flops,
    flops_per_sample,
    format_table,
    forward_seconds,
    matmul_flop_rate,
    profile_model,
)


def _analytic_c3d_vtfn_flops(image_size: int = 112, frames: int = 5) -> int:
    """2 x multiply-adds of every conv and FC layer of Table I, from the layer output shapes."""
    s, t = image_size, frames
    convs = [  # (out T, out H=W, in channels, out channels, kernel volume)
        (t, s, 3, 64, 27), (t, s // 2, 64, 128, 27),
        (t // 2, s // 4, 128, 256, 27), (t // 2, s // 4, 256, 256, 27),
        (t // 4, s // 8, 256, 512, 27), (t // 4, s // 8, 512, 512, 27),
        (t // 4, s // 16, 512, 512, 27), (t // 4, s // 16, 512, 512, 27),
    ]
    tactile = [(2 * t, 4, 3, 8, 27), (t, 2, 8, 16, 27), (t // 2, 1, 16, 32, 3)]
    macs = sum(tt * hw * hw * cout * cin * k for tt, hw, cin, cout, k in convs + tactile)
    macs += 8192 * 4096 + 4096 * 4096 + 4128 * 128 + 128 * 3  # no tactile FCs (the reference's)
    return 2 * macs


def test_flop_counter_counts_c3d_vtfn_layer_by_layer():
    assert flops_per_sample("c3d_vtfn") == _analytic_c3d_vtfn_flops()


def test_flops_scale_with_batch_and_are_counted_on_cpu_too():
    model = create_model("compact_c3d", image_size=32)
    assert count_flops(model, batch_size=4) == 4 * count_flops(model, batch_size=1)
    # On CPU the convolutions run through oneDNN directly; the counter must still see them.
    from torch.utils.flop_counter import FlopCounterMode

    visual, tactile = model.example_inputs(1)
    with FlopCounterMode(display=False) as counter, torch.no_grad():
        model.eval()(visual, tactile)
    assert counter.get_total_flops() == count_flops(model, batch_size=1)


def test_timings_and_table():
    profile = profile_model("compact_c3d", repeats=1, image_size=32)
    assert profile.latency_b1_s > 0 and profile.throughput_b8 > 0
    assert profile.config["image_size"] == 32
    untimed = profile_model("c3d_vtfn", timing=False)
    assert untimed.parameters == 78_530_371 and untimed.latency_b1_s is None
    table = format_table([profile, untimed]).splitlines()
    assert table[0].split()[:2] == ["model", "params"]
    assert table[2].startswith("compact_c3d") and table[3].split()[:3] == ["c3d_vtfn", "78.53", "M"]
    assert table[3].split()[-2:] == ["-", "-"]


def test_forward_seconds_restores_training_mode():
    model = create_model("cnn_lstm", image_size=16).train()
    assert forward_seconds(model, 2, repeats=1, warmup=0) > 0
    assert model.training
    with pytest.raises(ValueError, match="repeats"):
        forward_seconds(model, 2, repeats=0)


def test_matmul_rate_is_plausible():
    rate = matmul_flop_rate(sizes=(256,), repeats=2)
    assert 1e8 < rate < 1e14


def test_unpadded_flops_skip_padding_taps():
    from graspstate.models.profile import unpadded_flops

    # Tactile C3D-VTFN, 10 frames: conv6 3x3x3 over 10x4x4 with padding 1 reads real input on
    # 28 of 30 temporal (output, tap) pairs and 10 of 12 per spatial axis.
    with torch.device("meta"):
        model = create_model("c3d_vtfn", modality="tactile")
    conv6 = 2 * (28 * 10 * 10) * 8 * 3
    conv7 = 2 * (13 * 4 * 4) * 16 * 8  # 5 frames x 2x2 after pool6
    conv8 = 2 * 4 * 32 * 16  # 2 frames, 3x1x1 kernel: 4 of 6 taps real
    linear = 2 * (32 * 128 + 128 * 3)
    assert unpadded_flops(model) == conv6 + conv7 + conv8 + linear
    assert unpadded_flops(model) < count_flops(model)
    with torch.device("meta"):
        full = create_model("c3d_vtfn")
    assert 0.55 < unpadded_flops(full) / count_flops(full) < 0.7  # conv4/5 are 2/3 padding in time
