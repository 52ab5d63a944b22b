"""The closed loop feeds the assessor exactly what the generator records and the loader builds.

A generated case (``run_trial`` -> ``write_case``) and a closed-loop session under ``hold`` with the
same object, preset, seed and trial settings (the demo's random colours and size jitter, the real
timeline that records from ``record_start_s``, the fitted pad) must give the model the same tensors
for every window the loader builds from the lift on, with the window tactile normalisation: the
same sensor draws, the same timing, the same JPEG encoding and the same normalisation. (The
closed-loop regression of seeds 1-2 was checked this way on the demo's own data: no difference;
its cause is the per-trial sensor draw, docs/control.md "One draw per seed".)
"""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from graspstate.control.assessor import AssessorConfig, GraspStateAssessor
from graspstate.control.experiments import ExperimentConfig, run_closed_loop
from graspstate.control.policies import Controller, create_controller
from graspstate.data.dataset import GSAWindowDataset
from graspstate.data.layout import write_case
from graspstate.data.windows import WindowSpec
from graspstate.models import create_model
from graspstate.sim.objects import load_catalogue
from graspstate.sim.trial import TrialConfig, run_trial
from tests.control.capture import Capture


@pytest.mark.parametrize("reference", [False, True])
def test_closed_loop_session_gives_the_model_the_generated_cases_windows(tmp_path, reference):
    """With ``reference`` the window also leads with the frame at the lift start (the loop's
    ``set_reference_time``; the loader's frame at the start offset)."""
    spec = load_catalogue().get("yogurt_cup")
    trial = TrialConfig(lift_mm=3.0, hold_s=0.05, random_colours=1.0, size_jitter=0.1)
    seed, size, force = 11, 16, 30.0
    loop_config = ExperimentConfig(seed=seed, camera_size=size, sliding_force_n=force,
                                   sliding_width_margin_mm=-2 * spec.damage_limit_mm)
    width, force = loop_config.preset(spec, "sliding")  # a crushing grasp, through the sliding preset's fields
    result = run_trial(spec, width, force, seed=seed, image_size=size, config=trial)
    assert result.label == 2  # the start that regressed in the demo's loop
    write_case(tmp_path, spec.name, result.case_name, result.recording)

    first_recorded = math.ceil(trial.record_start_s * trial.camera_hz - 1e-9)
    lift_offset = math.ceil(trial.lift_start_s * trial.camera_hz - 1e-9) - first_recorded  # the demo's start_offset
    window = WindowSpec(length=5, reference=reference)
    ds = GSAWindowDataset(tmp_path, None, window, image_size=size, start_offsets=lift_offset, progress=False)
    stats = dataclasses.replace(ds.compute_stats(), tactile_norm="window")
    ds.set_stats(stats)
    assert len(ds) >= 5

    torch.manual_seed(0)
    model = Capture(create_model("compact_c3d", image_size=size, width=4, reference_frame=reference).eval())
    assessor = GraspStateAssessor(model, stats, window, AssessorConfig(time_units_per_second=1000.0))
    trace = run_closed_loop(spec, assessor, create_controller("hold"), "sliding", loop_config, trial)
    assert trace.seed == seed and trace.outcome["label"] == result.label

    # the loop decides at session tick i on the window opening at tick i - span; the case records
    # from tick first_recorded, so recorded frame s opens the window decided at s + first_recorded + span
    assessed = [i for i, p in enumerate(trace.predicted) if p >= 0]
    seen = dict(zip(assessed, model.seen))
    for k, start in enumerate(ds.window_start):
        tick = int(start) + first_recorded + window.span
        assert tick in seen, f"the loop made no decision on the window opening at recorded frame {start}"
        visual, tactile = seen[tick]
        v_ref, t_ref, label = ds[k]
        assert torch.equal(visual[0], v_ref), f"visual window at recorded frame {start} differs from the loader's"
        assert torch.equal(tactile[0], t_ref), f"tactile window at recorded frame {start} differs from the loader's"
        assert label == 2


class _OneChange(Controller):
    """A controller that tightens the grip once, at its 12th tick, and holds otherwise."""

    name = "one-change"

    def __init__(self):
        super().__init__()
        self.ticks = 0

    def reset(self, width_mm, force_n):
        from graspstate.control.policies import GripperCommand

        self.first = GripperCommand(width_mm, force_n)
        self.later = GripperCommand(width_mm - 2.0, force_n + 2.0)
        return self.first

    def step(self, state):
        self.ticks += 1
        return self.first if self.ticks < 12 else self.later


def test_a_new_grip_during_the_lift_retakes_the_reference_frame(monkeypatch):
    """After a grip change in the lift, the reference frame is the next camera frame: the slip
    since that grip, not since the lift start (a corrected slip would read as sliding for good)."""
    spec = load_catalogue().get("yogurt_cup")
    trial = TrialConfig(lift_mm=3.0, hold_s=0.05)
    model = Capture(create_model("compact_c3d", image_size=16, width=4, reference_frame=True).eval())
    assessor = GraspStateAssessor(model, None, WindowSpec(length=5, reference=True), AssessorConfig(time_units_per_second=1000.0))
    calls = []
    original = assessor.set_reference_time
    monkeypatch.setattr(assessor, "set_reference_time", lambda t: (calls.append(t), original(t)))
    controller = _OneChange()
    config = ExperimentConfig(seed=3, camera_size=16, adjust_before_lift=True)
    trace = run_closed_loop(spec, assessor, controller, "sliding", config, trial)
    lift_ms = trial.time_base_ms + 1000.0 * trial.lift_start_s
    assert calls[0] == lift_ms and len(calls) == 2  # the lift start, then once after the grip change
    change = trace.command_width_mm.index(trace.command_width_mm[-1])
    assert calls[1] == pytest.approx(trial.time_base_ms + 1000.0 * trace.time_s[change] + 500.0 / trial.camera_hz)
    assert assessor._reference[0] > calls[1]  # the frame after the change leads the windows now


class _GapRecorder(Controller):
    """Holds, and records the gaps the loop hands it before each step."""

    name = "gap-recorder"

    def __init__(self):
        super().__init__()
        self.gaps = []

    def observe_gap(self, gap_mm):
        self.gaps.append(gap_mm)

    def _delta(self, state):
        return 0.0, 0.0


def test_the_loop_hands_the_controller_the_measured_gap_before_each_step():
    """``run_closed_loop`` gives the controller the simulated finger gap of every tick (what the
    trace records as ``gap_mm``) before its step: a probe of the adaptive controller opens from it."""
    spec = load_catalogue().get("yogurt_cup")
    model = create_model("compact_c3d", image_size=16, width=4).eval()
    assessor = GraspStateAssessor(model, None, WindowSpec(length=5), AssessorConfig(time_units_per_second=1000.0))
    controller = _GapRecorder()
    trace = run_closed_loop(spec, assessor, controller, "excessive", ExperimentConfig(seed=1, camera_size=16),
                            TrialConfig(lift_mm=3.0, hold_s=0.05))
    assert controller.gaps == trace.gap_mm and len(controller.gaps) == len(trace.time_s)
    assert trace.gap_mm[0] > trace.gap_mm[-1] + 5  # the fingers closed on the object from outside it
