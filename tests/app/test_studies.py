"""The camera studies at a tiny scale: view shift, multi-seed ablation, occlusion map."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")

from graspstate.app.demo import DemoConfig  # noqa: E402
from graspstate.app.ablation import format_ablation, run_ablation, summarise  # noqa: E402
from graspstate.app.occlusion import occlusion_maps, run_occlusion  # noqa: E402
from graspstate.app import view_shift as view_shift_module  # noqa: E402
from graspstate.app.view_shift import format_view_shift, run_view_shift  # noqa: E402
from graspstate.sim.camera import load_camera_ranges  # noqa: E402
from graspstate.training.config import TrainConfig  # noqa: E402
from tests.app.test_demo import TINY  # noqa: E402

VIEWS = {"nominal": {}, "pitch +8 deg": {"camera_pitch_deg": 8.0}}


@pytest.fixture(scope="module")
def view_shift(tmp_path_factory):
    out = tmp_path_factory.mktemp("view")
    base = DemoConfig(out=str(out), **{**TINY, "trial": {**TINY["trial"], "photo_textures": 1.0}})
    return out, run_view_shift(base, out, modalities=("visual",), views=VIEWS, regimes={"fixed view": 0.0})


def test_view_shift_scores_every_view_on_the_same_trials(view_shift):
    out, result = view_shift
    f1 = result["f1"]["fixed view"]["visual"]
    assert set(f1) == set(VIEWS) and all(0.0 <= v <= 1.0 for v in f1.values())
    assert json.loads((out / "view_shift.json").read_text())["f1"] == result["f1"]
    table = (out / "view_shift.md").read_text()
    assert "| fixed view | visual |" in table and "pitch +8 deg" in table
    # the shifted test set holds the same trials as the nominal one: same cases, other camera poses
    nominal = load_camera_ranges().nominal.pitch_deg
    sets = {}
    for root in (p for p in (out / "data").iterdir() if (p / "tofu_box").is_dir()):
        cases = sorted(p.name for p in (root / "tofu_box").iterdir() if not p.name.startswith("."))
        pitch = float(np.load(root / "tofu_box" / cases[0] / "camera_pose.npy")[3])
        if pitch in (nominal, nominal + 8.0):
            sets[pitch] = cases
    assert len(sets) == 2 and len({tuple(c) for c in sets.values()}) == 1
    pitches = sorted(sets)
    assert pitches[1] - pitches[0] == pytest.approx(8.0)


def test_view_shift_cli_sets_the_randomised_regimes_jitter(monkeypatch, tmp_path):
    seen = {}

    def fake(base, out, modalities, regimes):
        seen.update(regimes)
        return {"held_out": ["x"], "views": {"nominal": {}}, "f1": {}, "seed": base.seed}

    monkeypatch.setattr(view_shift_module, "run_view_shift", fake)
    assert view_shift_module.main(["--jitter", "1.5", "--out", str(tmp_path)]) == 0
    assert seen == {"fixed view": 0.0, "randomised view": 1.5}
    with pytest.raises(SystemExit):
        view_shift_module.main(["--jitter", "0"])


def test_view_shift_configs_in_the_docs_load_and_the_turned_one_reaches_training(monkeypatch):
    from pathlib import Path
    seen = []
    monkeypatch.setattr(view_shift_module, "run_view_shift",
                        lambda base, out, modalities, regimes: seen.append(base) or
                        {"held_out": ["x"], "views": {"nominal": {}}, "f1": {}, "seed": base.seed})
    docs = Path(__file__).resolve().parents[2] / "docs" / "results"
    for name in ("view-shift-48.yaml", "view-shift-48-aug.yaml", "view-shift-48-aug-photo.yaml"):
        assert view_shift_module.main(["--config", str(docs / name), "--seed", "3", "--jitter", "1.5"]) == 0
    plain, turned, photo = seen
    assert plain.trials_per_object == turned.trials_per_object == 48 and turned.seed == 3
    assert plain.augment is True and turned.augment == {"rotate": 0.15, "zoom": 0.1}
    augment = TrainConfig(augment=turned.augment).visual_augment()
    assert (augment.rotate, augment.zoom, augment.shift) == (0.15, 0.1, 0.1)
    # both studies stay on the checker scene they were measured on, whatever the demo's default look
    assert plain.trial_config().photo_textures == turned.trial_config().photo_textures == 0.0
    assert photo.trial_config().photo_textures == 1.0 and photo.augment == turned.augment


def test_view_shift_table_reports_the_gap_to_nominal():
    result = {"held_out": ["a"], "seed": 0, "views": VIEWS,
              "f1": {"fixed view": {"visual": {"nominal": 0.8, "pitch +8 deg": 0.62}}}}
    assert "| fixed view | visual | 80.0 | 62.0 (-18.0) | -18.0 |" in format_view_shift(result)


def test_occlusion_map_finds_the_pixels_the_model_reads():
    class Corner(torch.nn.Module):  # class 0's logit is the mean of the top-left 4x4 pixels
        def forward(self, visual, tactile):
            s = visual[:, :, :, :4, :4].mean((1, 2, 3, 4))
            return torch.stack([s, torch.zeros_like(s), torch.zeros_like(s)], 1)

    visual = torch.ones(2, 3, 5, 16, 16)
    grids = occlusion_maps(Corner(), visual, torch.zeros(2, 3, 10, 4, 4), torch.tensor([0, 0]), patch=4, stride=4)
    assert grids.shape == (2, 4, 4)
    assert grids[:, 0, 0].min() > 0.1 and np.abs(grids[:, 1:, :]).max() < 1e-6 and np.abs(grids[:, :, 1:]).max() < 1e-6


def test_occlusion_png_of_a_trained_visual_run(view_shift, tmp_path):
    out, result = view_shift
    run = result["runs"]["fixed view"]["visual"]
    data = next(p for p in (out / "data").iterdir() if p.is_dir() and (p / "foam_cube").exists())
    summary = run_occlusion(run, data, tmp_path / "occ.png", per_class=2)
    assert (tmp_path / "occ.png").stat().st_size > 1000 and summary["classes"]
    with pytest.raises(FileNotFoundError):
        run_occlusion(tmp_path, data, tmp_path / "x.png")


def test_ablation_summary_and_table():
    per_seed = {0: {"fusion": 0.9, "visual": 0.7, "tactile": 0.8}, 1: {"fusion": 0.8, "visual": 0.6, "tactile": 0.82}}
    s = summarise(per_seed)
    assert s["mean"]["fusion"] == pytest.approx(85.0) and s["std"]["fusion"] == pytest.approx(np.std([90, 80], ddof=1))
    assert s["fusion_minus_best_single"] == pytest.approx([10.0, -2.0])
    table = format_ablation({"f1": {str(k): v for k, v in per_seed.items()}, "summary": s})
    assert "| 1 | 80.0 | 60.0 | 82.0 | -2.0 |" in table and "**85.0** +- 7.1" in table


def test_ablation_runs_each_modality_per_seed(view_shift, tmp_path):
    out, _ = view_shift  # the fixed regime's dataset is reused: only the three models are trained
    trial = {**TINY["trial"], "photo_textures": 1.0, "view_jitter": 0.0}
    base = DemoConfig(out=str(tmp_path), **{**TINY, "trial": trial}, data_cache=str(out / "data"))
    datasets = sorted((out / "data").iterdir())
    result = run_ablation(base, [0], tmp_path)
    assert sorted((out / "data").iterdir()) == datasets
    assert set(result["f1"]["0"]) == {"fusion", "visual", "tactile"}
    assert (tmp_path / "ablation.md").read_text().count("| 0 |") == 1
