"""Streaming a recorded trial through the assessor gives exactly the loader's windows and tensors."""

from __future__ import annotations

import numpy as np
import torch

from graspstate.control.assessor import GraspStateAssessor
from graspstate.data.dataset import GSAWindowDataset
from graspstate.data.layout import read_case
from graspstate.data.normalize import ChannelStats
from graspstate.data.windows import WindowSpec
from graspstate.models import create_model
from tests.control.capture import Capture as _Capture
from tests.factories import write_tiny_dataset


def _stream_case(assessor, recording):
    events = sorted([(t, 0, i) for i, t in enumerate(recording.tactile_times)]
                    + [(t, 1, i) for i, t in enumerate(recording.visual_times)])
    decisions = []
    for t, kind, i in events:
        if kind == 0:
            assessor.push_tactile(recording.tactile[i], t)
        else:
            decisions.append(assessor.push_visual(recording.visual[i], t))
    return decisions


def test_recorded_trial_streams_into_the_loaders_exact_tensors(tmp_path):
    root = write_tiny_dataset(tmp_path / "gsa", objects=("appbox",), cases_per_label=1, n_visual=14, image_size=24)
    spec = WindowSpec(length=3, interval=2, interval_mode="frame-step")
    stats = ChannelStats((0.4, 0.5, 0.3), (0.2, 0.25, 0.3), (0.45, 0.4, 0.35), (0.1, 0.12, 0.2))
    ds = GSAWindowDataset(root, ["appbox"], spec, image_size=16, stats=stats, progress=False)
    torch.manual_seed(0)
    model = _Capture(create_model("compact_c3d", length=3, image_size=16, width=4).eval())
    for case_index, key in enumerate(ds.case_keys):
        recording = read_case(root / key)
        assessor = GraspStateAssessor(model, stats, spec)
        model.seen.clear()
        decisions = _stream_case(assessor, recording)
        windows = np.flatnonzero(ds.window_case == case_index)
        assert len(windows) > 0 and len(model.seen) == len(windows)
        assert sum(d is not None for d in decisions) == len(windows)
        for k, (visual, tactile) in zip(windows, model.seen):
            v_ref, t_ref, _ = ds[int(k)]
            assert torch.equal(visual[0], v_ref), f"{key}: visual window {k} differs from the loader's"
            assert torch.equal(tactile[0], t_ref), f"{key}: tactile window {k} differs from the loader's"
        with torch.no_grad():
            ref = torch.softmax(model.model(*(x[None] for x in ds[int(windows[-1])][:2])), 1)[0].numpy()
        last = [d for d in decisions if d is not None][-1]
        np.testing.assert_allclose(last.probabilities, ref, rtol=1e-5, atol=1e-6)
        assert last.state == int(np.argmax(ref))


def test_single_modality_model_gets_only_its_input(tmp_path):
    root = write_tiny_dataset(tmp_path / "gsa", objects=("appbox",), cases_per_label=1, n_visual=8, image_size=16)
    spec = WindowSpec(length=3)
    model = _Capture(create_model("compact_c3d", modality="tactile", length=3, image_size=16, width=4).eval())
    recording = read_case(next(p for p in sorted((root / "appbox").iterdir()) if p.is_dir()))
    decisions = _stream_case(GraspStateAssessor(model, None, spec), recording)
    assert any(d is not None for d in decisions)
    assert all(v is None and t is not None for v, t in model.seen)


def test_simulated_trial_streams_into_the_loaders_exact_tensors(tmp_path):
    from graspstate.data.layout import write_case
    from graspstate.sim.objects import load_catalogue
    from graspstate.sim.trial import TrialConfig, run_trial

    spec = load_catalogue().get("yogurt_cup")
    result = run_trial(spec, 60.0, 12.0, seed=3, image_size=16, config=TrialConfig(lift_mm=4.0, hold_s=0.05))
    write_case(tmp_path, spec.name, result.case_name, result.recording)
    spec_w = WindowSpec(length=5)
    ds = GSAWindowDataset(tmp_path, None, spec_w, image_size=16, progress=False)
    stats = ds.compute_stats()
    ds.set_stats(stats)
    model = _Capture(create_model("compact_c3d", image_size=16, width=4).eval())
    decisions = _stream_case(GraspStateAssessor(model, stats, spec_w), read_case(tmp_path / ds.case_keys[0]))
    assert len(model.seen) == len(ds) > 10 and sum(d is not None for d in decisions) == len(ds)
    for k, (visual, tactile) in enumerate(model.seen):
        v_ref, t_ref, _ = ds[k]
        assert torch.equal(visual[0], v_ref) and torch.equal(tactile[0], t_ref), f"window {k} differs"
