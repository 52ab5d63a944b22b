"""The compact real-time model: cheap, both modalities matter, and it can learn."""

from __future__ import annotations

import torch

from graspstate.models import create_model
from graspstate.models.profile import count_parameters, flops_per_sample


def test_at_least_100x_fewer_flops_than_c3d_vtfn_at_the_default_input():
    assert flops_per_sample("c3d_vtfn") >= 100 * flops_per_sample("compact_c3d")
    with torch.device("meta"):
        assert count_parameters(create_model("compact_c3d")) < 300_000


def test_both_modalities_change_the_output():
    torch.manual_seed(0)
    model = create_model("compact_c3d", image_size=32).eval()
    visual, tactile = model.example_inputs(2)
    with torch.no_grad():
        base = model(visual, tactile)
        assert not torch.allclose(base, model(visual, tactile + 1.0))
        assert not torch.allclose(base, model(visual.roll(1, dims=2), tactile))  # frame order matters


def test_learns_a_task_that_needs_both_modalities():
    """Label = (tactile normal force high) + (visual frames moving): neither input alone suffices."""
    generator = torch.Generator().manual_seed(0)
    n = 48
    force = torch.randint(0, 2, (n,), generator=generator)
    moving = torch.randint(0, 2, (n,), generator=generator)
    labels = torch.clamp(force + moving, max=2)
    tactile = torch.randn(n, 3, 10, 4, 4, generator=generator) * 0.1
    tactile[:, 2] += force.view(n, 1, 1, 1).float()
    base = torch.randn(n, 3, 1, 16, 16, generator=generator)
    steps = torch.arange(5).view(1, 1, 5, 1, 1)
    shift = (moving.view(n, 1, 1, 1, 1) * steps).long()
    visual = torch.stack([base[i, :, 0].roll(int(shift[i, 0, t]), dims=-1) for i in range(n) for t in range(5)])
    visual = visual.view(n, 5, 3, 16, 16).transpose(1, 2).contiguous()
    torch.manual_seed(0)
    model = create_model("compact_c3d", image_size=16, width=8)
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    for _ in range(25):
        optimizer.zero_grad()
        torch.nn.functional.cross_entropy(model(visual, tactile), labels).backward()
        optimizer.step()
    model.eval()
    with torch.no_grad():
        accuracy = (model(visual, tactile).argmax(1) == labels).float().mean().item()
    assert accuracy >= 0.9


def test_modality_dropout_zeroes_exactly_one_branch_in_training_only():
    model = create_model("compact_c3d", image_size=16, modality_dropout=1.0)
    visual, tactile = torch.ones(64, 6), torch.ones(64, 4)
    v, t = model.train()._drop_one_modality(visual, tactile)
    lost_visual, lost_tactile = v.sum(1) == 0, t.sum(1) == 0
    assert torch.all(lost_visual ^ lost_tactile)  # every sample lost exactly one modality
    assert 10 < int(lost_visual.sum()) < 54  # both kinds happen
    v, t = model.eval()._drop_one_modality(visual, tactile)
    assert torch.equal(v, visual) and torch.equal(t, tactile)
    none = create_model("compact_c3d", image_size=16, modality_dropout=0.0).train()
    assert torch.equal(none._drop_one_modality(visual, tactile)[0], visual)
