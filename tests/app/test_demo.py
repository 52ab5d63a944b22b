"""The main job at a tiny scale: every stage runs, the report holds every section, data is cached."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml

from graspstate.cli import main
from graspstate.app.demo import DemoConfig, choose_objects, run_demo, simulate_cached
from graspstate.sim import camera as camera_module
from graspstate.sim.objects import load_catalogue
from tests.conftest import shared_dir

TINY = dict(train_objects=2, val_objects=1, held_out=("tofu_box",), trials_per_object=3, image_size=16, workers=1,
            trial={"lift_mm": 10.0, "hold_s": 0.05}, model_width=4, epochs=1, batch_size=32,
            controllers=("paper-corrected",), starts=("excessive",), loop_draws=1, tactile_redraw=0.5, progress=False)


@pytest.fixture(scope="module")
def demo(tmp_path_factory):
    out = tmp_path_factory.mktemp("demo")
    config = DemoConfig(out=str(out), **TINY)
    return config, run_demo(config)


def test_demo_writes_one_report_with_every_section(demo, capsys):
    config, report = demo
    text = report.read_text()
    for heading in ("## Dataset", "## Grasp state assessment on held-out objects", "### Confusion matrices",
                    "## Closed-loop grasp adjustment", "### Control curves"):
        assert heading in text
    for modality in ("fusion", "visual", "tactile"):
        model = "compact_experts" if modality == "fusion" else "compact_c3d"  # DemoConfig.fusion: experts
        assert re.search(rf"\| {model} \| {modality} \| \d+\.\d \|", text), f"no metrics row for {modality}"
    assert re.search(r"Assessor latency per camera tick .*: median of the trials' medians \d+\.\d\d ms", text)
    assert "| hold | excessive | 1 |" in text and "| paper-corrected | excessive | 1 |" in text
    assert re.search(r"Model in the loop: \*\*compact_(c3d|experts) \((fusion|visual|tactile)\)\*\* \((prefer-tactile|best validation F1)", text)
    assert "assembled from their trained weights" in text
    # the experts' tactile weight was chosen on the validation split, as its record says
    import json
    from graspstate.app.demo import FUSION_WEIGHTS
    from graspstate.training.config import TrainConfig
    (fused,) = Path(config.out, "runs").glob("compact_experts_fusion-*")
    choice = json.loads((fused / "tactile_weight.json").read_text())
    scores = {float(w): f for w, f in choice["val_f1"].items()}
    assert choice["split"] == "val" and sorted(scores) == sorted(FUSION_WEIGHTS)
    assert choice["tactile_weight"] == max(scores, key=lambda w: (scores[w], -w))
    assert TrainConfig.from_yaml(fused / "config.yaml").model_config["tactile_weight"] == choice["tactile_weight"]
    assert f"weighted by {choice['tactile_weight']} (chosen on the validation split)" in text
    for png in re.findall(r"\]\(([^)]+\.png)\)", text):
        assert (report.parent / png).read_bytes()[:4] == b"\x89PNG", png
    assert {"dataset.png", "modalities.png", "success.png", "confusion_fusion.png",
            "control_tofu_box_excessive.png"} <= {p.name for p in report.parent.glob("*.png")}
    if shared_dir() is not None:  # the sim-trained tactile-only model scored on the real recordings
        assert "### Sim-to-real: the tactile-only model" in text
        for obj in ("appbox", "bingho", "cokele"):
            assert re.search(rf"\| real {obj} \| \d+ \| \d+\.\d \| \d+\.\d \|", text), obj


def test_a_second_run_reuses_the_dataset_and_the_trained_runs(demo, capsys):
    config, report = demo
    first = sorted(p.name for p in Path(config.out, "runs").iterdir())
    weights = {p: p.stat().st_mtime_ns for p in Path(config.out, "runs").glob("*/best/*")}
    assert weights
    assert run_demo(config) == report
    out = capsys.readouterr().out
    assert "reused from cache" in out and "report:" in out
    assert sorted(p.name for p in Path(config.out, "runs").iterdir()) == first
    assert {p: p.stat().st_mtime_ns for p in weights} == weights  # finished runs resumed, not retrained
    assert "dataset reused from cache" in report.read_text()


def test_demo_trains_with_augmentation_and_its_model_options(demo):
    config, _ = demo
    for run in Path(config.out, "runs").iterdir():
        saved = yaml.safe_load((run / "config.yaml").read_text())
        assert saved["augment"] == {} and saved["model_config"]["modality_dropout"] == 0.4, run.name
        assert saved["start_offset"] == 2, run.name  # lift at 0.45 s (frame 13.5 -> 14), recording from frame 12
        assert saved["tactile_norm"] == "global", run.name
        # the pad redraw reaches the variants that read the tactile stream (the experts are assembled, not trained)
        assert saved["tactile_redraw"] == (0.5 if "_tactile-" in run.name else 0.0), run.name


def test_window_start_offset_is_the_first_lift_frame_unless_given():
    # counted from the first recorded frame (record_start_s = 0.4 s: frame 12 at 30 Hz)
    assert DemoConfig().window_start_offset() == 2  # the lift starts at 0.45 s: frame 13.5 -> 14
    assert DemoConfig(trial={"lift_start_s": 0.5}).window_start_offset() == 3  # exactly on frame 15
    assert DemoConfig(trial={"lift_start_s": 0.5, "camera_hz": 20.0}).window_start_offset() == 2
    assert DemoConfig(start_offset=0).window_start_offset() == 0
    for bad in (-1, 1.5, True):
        with pytest.raises(ValueError, match="start_offset: expected an integer >= 0 or null"):
            DemoConfig(start_offset=bad)


def test_dataset_cache_key(demo, monkeypatch):
    config, _ = demo
    objects, held = choose_objects(config)
    assert held == ["tofu_box"] and len(objects) == 3
    root, cached = simulate_cached(config, objects, held)
    assert cached and (root / "tofu_box").is_dir()
    other = DemoConfig(**{**config.__dict__, "trials_per_object": 4})
    assert other.data_key(objects, held) != config.data_key(objects, held)  # another scale, another folder
    # the whole trial config is in the key: another sensor model (or new defaults) never reuses a dataset
    noisier = DemoConfig(**{**config.__dict__, "trial": {**config.trial, "tactile_noise_x": 4.0}})
    assert noisier.data_key(objects, held) != config.data_key(objects, held)
    assert config.data_key(objects, held)["trial"]["tactile_half_force_x"] == config.trial_config().tactile_half_force_x
    # the demo's appearance randomisation is on under the test's own trial overrides
    assert config.data_key(objects, held)["trial"]["random_colours"] == 1.0
    assert config.trial_config().photo_textures == 1.0  # the photo-like objects, not the checker
    checker = DemoConfig(**{**config.__dict__, "trial": {**config.trial, "photo_textures": 0.0}})
    assert checker.trial_config().photo_textures == 0.0 and checker.data_key(objects, held) != config.data_key(objects, held)
    plain = DemoConfig(**{**config.__dict__, "trial": {**config.trial, "random_colours": 0.0}})
    assert plain.trial_config().random_colours == 0.0 and plain.trial_config().size_jitter == 0.1
    assert plain.data_key(objects, held) != config.data_key(objects, held)
    # so are the data files the simulator reads: an edited camera.yaml or catalogue entry is another dataset
    key = config.data_key(objects, held)
    json.dumps(key)  # the key is hashed as JSON
    ranges = camera_module.camera_ranges()
    wider = dataclasses.replace(ranges, jitter={**ranges.jitter, "pitch_deg": ranges.jitter["pitch_deg"] + 4.0})
    monkeypatch.setattr(camera_module, "_RANGES", wider)
    assert config.data_key(objects, held) != key
    monkeypatch.setattr(camera_module, "_RANGES", ranges)
    assert config.data_key(objects, held) == key
    assert key["object_specs"]["tofu_box"]["damage_limit_mm"] == load_catalogue().get("tofu_box").damage_limit_mm


def test_control_cli_on_the_demo_run(demo, tmp_path, capsys):
    config, _ = demo
    (run,) = [str(p) for p in Path(config.out, "runs").glob("compact_experts_fusion-*")]
    assert main(["control", "--run", run, "--object", "yogurt_cup", "--start", "sliding",
                 "--controller", "paper", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "'controller': 'hold'" in out and "'controller': 'paper'" in out
    assert (tmp_path / "yogurt_cup_sliding.png").is_file() and (tmp_path / "yogurt_cup_sliding.json").is_file()
    assert main(["control", "--run", run, "--object", "yogurt_cup"]) == 2  # --start is required
    capsys.readouterr()
    assert main(["control", "--run", run, "--object", "teapot", "--start", "sliding"]) == 2
    assert "unknown object 'teapot'" in capsys.readouterr().err
    assert main(["control", "--run", str(tmp_path / "nowhere")]) == 2
    assert "not a training run folder" in capsys.readouterr().err


def test_demo_config_validation_and_yaml(tmp_path):
    path = tmp_path / "demo.yaml"
    path.write_text(yaml.safe_dump({"epochs": 2, "image_size": 32}))
    assert DemoConfig.from_yaml(path, out="x").epochs == 2
    path.write_text(yaml.safe_dump({"epoch": 2}))
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['epoch'\] of DemoConfig"):
        DemoConfig.from_yaml(path)
    with pytest.raises(ValueError, match="needs val_objects >= 1"):
        DemoConfig(val_objects=0)
    assert DemoConfig(val_objects=0, fusion_tactile_weight=0.5).fusion_tactile_weight == 0.5
    with pytest.raises(ValueError, match="modalities"):
        DemoConfig(modalities=("visual", "smell"))
    with pytest.raises(ValueError, match="closed_loop_model"):
        DemoConfig(modalities=("visual",), closed_loop_model="fusion")
    with pytest.raises(ValueError, match="unknown TrialConfig field"):
        DemoConfig(trial={"lift": 3})
    with pytest.raises(ValueError, match="val_objects"):
        DemoConfig(train_objects=2, val_objects=2)
    with pytest.raises(ValueError, match="augment: unknown key"):
        DemoConfig(augment={"hue": 0.2})
    assert DemoConfig().augment is True
    with pytest.raises(ValueError, match="model_options"):
        DemoConfig(model_options={"width": 4})


def test_the_loop_runs_several_draws_per_preset_unless_told():
    """One scene/sensor draw per object and start decided the loop's figures by luck (docs/control.md)."""
    assert DemoConfig().experiment_config().draws == 4
    assert DemoConfig(loop_draws=2, seed=3).experiment_config().draws == 2
    assert DemoConfig(loop_draws=2, control={"draws": 5}).experiment_config().draws == 5  # control overrides win
    with pytest.raises(ValueError, match="loop_draws"):
        DemoConfig(loop_draws=0)


def test_the_closed_loop_prefers_the_tactile_variant_unless_told_otherwise():
    from graspstate.app.demo import closed_loop_variant

    variants = [{"modality": m, "best_val": {"f1": f}} for m, f in (("fusion", 0.9), ("visual", 0.8), ("tactile", 0.7))]
    assert closed_loop_variant(DemoConfig(), variants)[0]["modality"] == "tactile"
    assert closed_loop_variant(DemoConfig(closed_loop_model="best-val"), variants)[0]["modality"] == "fusion"
    assert closed_loop_variant(DemoConfig(closed_loop_model="visual"), variants)[0]["modality"] == "visual"
    without = DemoConfig(modalities=("fusion", "visual"))  # no tactile variant: the best validation F1
    chosen, why = closed_loop_variant(without, variants[:2])
    assert chosen["modality"] == "fusion" and why.startswith("best validation F1")


def test_joint_fusion_trains_one_network_and_experts_need_the_compact_model(tmp_path):
    from graspstate.app.demo import compose_experts, train_variant
    from graspstate.app.demo import choose_objects, simulate_cached

    config = DemoConfig(out=str(tmp_path), **{**TINY, "fusion": "joint", "modalities": ("fusion",)})
    objects, held = choose_objects(config)
    data, _ = simulate_cached(config, objects, held)
    joint = train_variant(config, data, held, "fusion")
    assert Path(joint["run"]).name.startswith("compact_c3d_fusion-") and joint["epochs_run"] >= 1
    with pytest.raises(ValueError, match="experts needs model compact_c3d"):
        compose_experts(DemoConfig(out=str(tmp_path), **{**TINY, "model": "cnn_lstm"}), data, held)


def test_fusion_errors_splits_the_product_by_window_position(demo, capsys):
    """``app.fusion_errors`` on the demo's two experts: its product, at the demo's chosen weight, is
    the fused run's own F1 on the held-out objects; early and late windows partition the split."""
    from graspstate.app.fusion_errors import main as fusion_errors, score_windows, window_position_errors

    config, _ = demo
    runs = Path(config.out, "runs")
    (visual,), (tactile,), (fused,) = (list(runs.glob(f"{p}-*")) for p in
                                       ("compact_c3d_visual", "compact_c3d_tactile", "compact_experts_fusion"))
    weight = json.loads((fused / "tactile_weight.json").read_text())["tactile_weight"]
    v, t = score_windows(visual), score_windows(tactile)
    result = window_position_errors(v, t, weight, boundary=5)
    product = result["rows"][2]
    assert product["f1"] == pytest.approx(100 * json.loads((fused / "eval_test.json").read_text())["metrics"]["f1"])
    assert result["windows"] == len(v.labels) and 0 < result["early_windows"] < result["windows"]
    assert result["early_windows"] == int((v.start_frame < 5).sum())
    assert fusion_errors(["--visual", str(visual), "--tactile", str(tactile), "--weight", str(weight),
                          "--boundary", "5"]) == 0
    assert "| visual |" in capsys.readouterr().out
    shifted = dataclasses.replace(t, start_frame=t.start_frame + 1)
    with pytest.raises(ValueError, match="different windows"):
        window_position_errors(v, shifted, weight)
    assert fusion_errors(["--visual", str(visual), "--tactile", str(tactile), "--split", "val", "--boundary", "5"]) == 0


def test_fusion_errors_by_class_counts_each_state_per_band(demo, capsys):
    """``--by-class``: each model's error on each true state per band of first frames, counted
    from the windows themselves (a band holds every window whose first frame falls in it)."""
    from graspstate.app.fusion_errors import class_position_errors, main as fusion_errors, score_windows

    config, _ = demo
    runs = Path(config.out, "runs")
    (visual,), (tactile,) = (list(runs.glob(f"{p}-*")) for p in ("compact_c3d_visual", "compact_c3d_tactile"))
    v, t = score_windows(visual), score_windows(tactile)
    result = class_position_errors(v, t, 0.5, bands=(4, 8))
    assert result["bands"] == ["< 4", "4-7", ">= 8"] and sum(result["windows"]) == len(v.labels)
    assert [r["state"] for r in result["rows"][:3]] == ["sliding", "appropriate", "excessive"] and len(result["rows"]) == 9
    predicted, first = v.log_probs.argmax(1), v.start_frame
    for state, row in enumerate(result["rows"][:3]):  # the visual rows, recomputed by hand
        for k, (lo, hi) in enumerate(((-1, 4), (4, 8), (8, 10 ** 6))):
            m = (v.labels == state) & (first >= lo) & (first < hi)
            expected = 100 * np.mean(predicted[m] != state) if m.any() else float("nan")
            assert row["errors"][k] == pytest.approx(expected, nan_ok=True)
    with pytest.raises(ValueError, match="increasing"):
        class_position_errors(v, t, 0.5, bands=(8, 4))
    assert fusion_errors(["--visual", str(visual), "--tactile", str(tactile), "--by-class", "--bands", "5"]) == 0
    out = capsys.readouterr().out
    assert "| tactile | excessive |" in out and "frames >= 5" in out
    assert fusion_errors(["--visual", str(visual), "--tactile", str(tactile), "--by-class", "--bands", "5", "3"]) == 2
