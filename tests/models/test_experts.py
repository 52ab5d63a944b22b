"""compact_experts: the product of a visual and a tactile compact expert."""

from __future__ import annotations

import pytest
import torch

from graspstate.models import create_model
from graspstate.models.experts import CompactExperts


def _pair():
    torch.manual_seed(0)
    options = dict(width=4, length=3, image_size=16, reference_frame=True)
    return (create_model("compact_c3d", modality="visual", **options).eval(),
            create_model("compact_c3d", modality="tactile", **options).eval())


def test_experts_add_the_log_probabilities_tactile_weighted():
    visual, tactile = _pair()
    fused = CompactExperts.from_experts(visual, tactile, tactile_weight=0.5)
    v, t = fused.example_inputs(4)
    with torch.no_grad():
        expected = torch.log_softmax(visual(v, None), 1) + 0.5 * torch.log_softmax(tactile(None, t), 1)
        assert torch.allclose(fused(v, t), expected, atol=1e-6)
        rebuilt = create_model(**fused.config)  # the registry rebuilds it from its config
        rebuilt.load_state_dict(fused.state_dict())
        assert torch.allclose(rebuilt.eval()(v, t), expected, atol=1e-6)
    assert fused.visual_shape() == (3, 4, 16, 16)  # the visual expert's reference frame
    scratch = create_model("compact_experts", width=4, length=3, image_size=16).train()  # trainable from scratch too
    assert scratch(*scratch.example_inputs(2)).shape == (2, 3)


def test_experts_refuse_mismatched_or_wrong_models():
    visual, tactile = _pair()
    with pytest.raises(ValueError, match="a visual and a tactile"):
        CompactExperts.from_experts(tactile, visual)
    other = create_model("compact_c3d", modality="tactile", width=8, length=3, image_size=16)
    with pytest.raises(ValueError, match="width differ"):
        CompactExperts.from_experts(visual, other)
    with pytest.raises(ValueError, match="tactile_weight"):
        create_model("compact_experts", tactile_weight=-1.0)
    with pytest.raises(ValueError, match="modality"):
        create_model("compact_experts", modality="visual")


def test_the_tactile_weight_is_the_best_on_the_given_split():
    from graspstate.app.demo import choose_tactile_weight
    from graspstate.training.metrics import compute_metrics

    visual, tactile = _pair()
    fused = CompactExperts.from_experts(visual, tactile)
    v, t = fused.example_inputs(24)
    labels = torch.arange(24) % 3
    dataset = [(v[i], t[i], labels[i]) for i in range(24)]
    weights = (0.25, 1.0, 4.0)
    best, scores = choose_tactile_weight(fused, dataset, weights, batch_size=5)
    with torch.no_grad():
        lv, lt = torch.log_softmax(visual(v, None), 1), torch.log_softmax(tactile(None, t), 1)
    expected = {w: compute_metrics(labels.numpy(), (lv + w * lt).argmax(1).numpy()).f1 for w in weights}
    assert scores == pytest.approx(expected)
    assert best == max(weights, key=lambda w: (expected[w], -w))
    with pytest.raises(ValueError, match="validation split is empty"):
        choose_tactile_weight(fused, [])
