"""Closed-loop experiments: trial scores, the loop's wiring to sim + assessor + controller, outputs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from graspstate.control.experiments import (
    ExperimentConfig,
    TrialTrace,
    compare_on_object,
    run_assessor,
    run_batch,
    run_closed_loop,
    session_seed,
    summarise,
    summary_markdown,
)
from graspstate.control.policies import create_controller
from graspstate.data.normalize import ChannelStats
from graspstate.data.windows import WindowSpec
from graspstate.models.base import ModelConfig
from graspstate.runs import Run, load_run
from graspstate.sim.objects import load_catalogue
from graspstate.sim.trial import TrialConfig

SHORT = TrialConfig(lift_mm=6.0, hold_s=0.1)  # ~1.1 s of simulated time: 34 camera ticks


class _Constant(torch.nn.Module):
    """Always the same state, whatever it sees: isolates the loop's wiring from model quality."""

    def __init__(self, state: int):
        super().__init__()
        self.state, self.cfg, self.calls = state, ModelConfig(image_size=16, length=3), 0

    def forward(self, visual, tactile):
        assert visual.shape == (1, 3, 3, 16, 16) and tactile.shape == (1, 3, 6, 4, 4)
        self.calls += 1
        logits = torch.zeros(1, 3)
        logits[0, self.state] = 5.0
        return logits


def _run(state: int) -> Run:
    return Run(Path("unused"), _Constant(state), ChannelStats.identity(), WindowSpec(length=3), ("tofu_box",))


def _trace(true_state, predicted, phase=None, final_def=1.0, lift=19.0, label=1) -> TrialTrace:
    n = len(true_state)
    return TrialTrace("obj", "sliding", "paper", time_s=list(np.arange(n) / 30.0), command_width_mm=[50.0] * n,
                      command_force_n=[5.0] * n, gap_mm=[50.0] * n, predicted=predicted, true_state=true_state,
                      phase=phase or [2] * n, latency_ms=[1.0] * n, lift_mm=20.0,
                      outcome={"final_object_lift_mm": lift, "final_deformation_mm": final_def,
                               "damage_limit_mm": 5.0, "label": label})


def test_trial_scores():
    tr = _trace([1, 0, 0, 1, 1, 1], [-1, 0, 1, 1, 1, 2], phase=[1, 2, 2, 2, 3, 3])
    assert tr.time_to_appropriate_s == pytest.approx(3 / 30.0)
    assert tr.agreement == pytest.approx(3 / 5)  # tick 0 unscored (before lift and unassessed)
    assert tr.success and tr.clean
    assert not _trace([1, 1, 2], [1, 1, 1]).time_to_appropriate_s  # ends excessive: never settled
    assert not _trace([1], [1], final_def=6.0).success  # crushed at the end
    assert not _trace([1], [1], lift=4.0).success  # dropped: not carried at the end
    assert not _trace([1, 0], [1, 0]).success  # still slipping at the last tick
    caught = _trace([0, 1], [0, 1], label=0)  # slipped first, carried at the end
    assert caught.success and not caught.clean
    rows = [tr.scores(), _trace([1], [1], lift=4.0).scores()]
    (summary,) = summarise(rows)
    assert summary["success_rate"] == 0.5 and summary["clean_rate"] == 1.0
    assert summary["settled"] == 2 and summary["trials"] == 2
    assert "| paper | sliding | 2 | 50 % | 100 % | 2/2 |" in summary_markdown([summary])


@pytest.mark.parametrize("controller, width_sign, force_sign", [
    ("paper", +1, +1),  # the printed rule raises force on excessive
    ("paper-corrected", +1, -1),
    ("hold", 0, 0),
])
def test_closed_loop_applies_the_controller_at_every_assessed_tick(controller, width_sign, force_sign):
    spec = load_catalogue().get("tofu_box")
    run = _run(state=2)  # always "excessive"
    threads_before = torch.get_num_threads()
    config = ExperimentConfig(jpeg_quality=95, adjust_before_lift=True)
    trace = run_closed_loop(spec, run_assessor(run), create_controller(controller), "excessive", config, SHORT)
    pred = np.asarray(trace.predicted)
    assessed = int((pred == 2).sum())
    assert set(pred.tolist()) <= {-1, 2} and assessed == run.model.calls > 20
    assert list(pred[:3]) == [-1, -1, -1]  # m*s ticks to fill the first window
    w0, f0 = config.preset(spec, "excessive")
    assert trace.command_width_mm[-1] == pytest.approx(w0 + width_sign * assessed)
    expected_force = min(40.0, max(3.0, f0 + force_sign * assessed))
    assert trace.command_force_n[-1] == pytest.approx(expected_force)
    assert len(trace.true_state) == len(trace.time_s) == len(trace.gap_mm) == len(pred)
    assert {"label", "max_slip_mm", "final_deformation_mm", "damage_limit_mm"} <= set(trace.outcome)
    assert trace.lift_mm == SHORT.lift_mm and torch.get_num_threads() == threads_before  # restored


def test_adjustment_can_wait_for_the_lift():
    spec = load_catalogue().get("tofu_box")
    run = _run(state=2)  # always "excessive"
    config = ExperimentConfig()  # the default: adjust only once the lift has begun
    trace = run_closed_loop(spec, run_assessor(run), create_controller("paper-corrected"), "excessive", config, SHORT)
    phase, width = np.asarray(trace.phase), np.asarray(trace.command_width_mm)
    w0, _ = config.preset(spec, "excessive")
    assert np.all(width[phase < 2] == w0) and (np.asarray(trace.predicted)[phase < 2] == 2).any()
    acted = int(((np.asarray(trace.predicted) == 2) & (phase >= 2)).sum())  # predictions made during the lift
    assert acted > 10 and width[-1] == pytest.approx(w0 + acted)
    with pytest.raises(ValueError, match="adjust_before_lift"):
        ExperimentConfig(adjust_before_lift="no")


def test_compare_on_object_writes_plot_and_traces(tmp_path):
    spec = load_catalogue().get("yogurt_cup")
    traces = compare_on_object(_run(state=0), spec, "sliding", ["adaptive"], tmp_path,
                               ExperimentConfig(jpeg_quality=None), SHORT)
    assert [t.controller for t in traces] == ["hold", "adaptive"]
    assert traces[1].command_width_mm[-1] < traces[0].command_width_mm[-1]  # sliding closes the gripper
    assert traces[1].command_force_n[-1] > traces[0].command_force_n[-1]
    png = tmp_path / "yogurt_cup_sliding.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    saved = json.loads((tmp_path / "yogurt_cup_sliding.json").read_text())
    assert [s["scores"]["controller"] for s in saved] == ["hold", "adaptive"]
    assert not list(tmp_path.glob(".*tmp*"))


def test_presets_and_bad_inputs():
    spec = load_catalogue().get("tofu_box")
    c = ExperimentConfig()
    assert c.preset(spec, "sliding") == (spec.width_mm + 2.0, 5.0)
    assert c.preset(spec, "excessive") == (spec.width_mm - 2 * spec.damage_limit_mm, 32.0)
    with pytest.raises(ValueError, match="start must be one of"):
        c.preset(spec, "gentle")
    with pytest.raises(ValueError, match="jpeg_quality"):
        ExperimentConfig(jpeg_quality=0)
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['sliding_force'\] of ExperimentConfig"):
        ExperimentConfig.from_dict({"sliding_force": 3})
    with pytest.raises(FileNotFoundError, match="not a training run folder"):
        load_run(Path("/nonexistent/run"))


def test_session_seeds_are_one_per_object_start_and_draw():
    seeds = {(o, s, d): session_seed(0, o, s, d) for o in ("tofu_box", "yogurt_cup") for s in ("sliding", "excessive")
             for d in range(3)}
    assert len(set(seeds.values())) == len(seeds)  # no two trials share a scene and sensor draw
    assert session_seed(0, "tofu_box", "sliding", 1) == seeds[("tofu_box", "sliding", 1)]  # a pure function
    assert session_seed(1, "tofu_box", "sliding") != seeds[("tofu_box", "sliding", 0)]
    with pytest.raises(ValueError, match="start must be one of"):
        session_seed(0, "tofu_box", "gentle")
    with pytest.raises(ValueError, match="draw must be in"):
        session_seed(0, "tofu_box", "sliding", -1)
    with pytest.raises(ValueError, match="draws"):
        ExperimentConfig(draws=0)


def test_batch_draws_each_object_and_start_its_own_grasp_shared_by_the_controllers(tmp_path):
    """The demo's seeds 1-2 regressed because one seed gave every trial of a batch the same sensor
    draw (docs/control.md, "One draw per seed"): each (object, start, draw) now has its own."""
    result = run_batch("unused", ["yogurt_cup", "tofu_box"], ["sliding"], ["paper"], tmp_path,
                       ExperimentConfig(jpeg_quality=None, draws=2), TrialConfig(lift_mm=2.0, hold_s=0.05),
                       progress=False, loaded=_run(state=0))
    rows = result["trials"]
    assert len(rows) == 2 * 2 * 2
    by_grasp = {}
    for r in rows:
        by_grasp.setdefault((r["object"], r["start"], r["draw"]), set()).add(r["seed"])
        assert r["seed"] == session_seed(0, r["object"], r["start"], r["draw"])
    assert all(len(s) == 1 for s in by_grasp.values())  # hold and paper on the same grasp
    assert len({next(iter(s)) for s in by_grasp.values()}) == 4
    assert {r["trials"] for r in result["summary"]} == {4}
    saved = json.loads((tmp_path / "tofu_box_sliding_1.json").read_text())
    assert [t["seed"] for t in saved] == [session_seed(0, "tofu_box", "sliding", 1)] * 2
    assert len(result["pngs"]) == 4 and all(Path(p).is_file() for p in result["pngs"])


def test_fresh_draws_and_the_adaptive_controllers_settings(tmp_path):
    """first_draw runs draws a choice was not made on; adaptive overrides reach the adaptive controller only."""
    config = ExperimentConfig(jpeg_quality=None, draws=1, first_draw=5, adaptive={"settle_ticks": 0, "confirm_ticks": 3})
    assert list(config.draw_indices) == [5]
    adaptive = config.controller("adaptive")
    assert (adaptive.config.settle_ticks, adaptive.config.confirm_ticks) == (0, 3)
    assert ExperimentConfig().controller("adaptive").config.settle_ticks == 3  # its default
    assert config.controller("paper").name == "paper"
    result = run_batch("unused", ["yogurt_cup"], ["sliding"], ["adaptive"], tmp_path, config,
                       TrialConfig(lift_mm=2.0, hold_s=0.05), progress=False, loaded=_run(state=0))
    assert {r["draw"] for r in result["trials"]} == {5}
    assert {r["seed"] for r in result["trials"]} == {session_seed(0, "yogurt_cup", "sliding", 5)}
    assert (tmp_path / "yogurt_cup_sliding_5.json").is_file() and not (tmp_path / "yogurt_cup_sliding.json").exists()
    with pytest.raises(ValueError, match="AdaptiveConfig"):
        ExperimentConfig(adaptive={"settle": 2})
    with pytest.raises(ValueError, match="first_draw \\+ draws must be <= 1000"):
        ExperimentConfig(first_draw=999, draws=2)
