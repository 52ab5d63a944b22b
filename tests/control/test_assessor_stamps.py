"""The stamp policy: future, non-finite and reset clocks cost a few frames, never the stream for good."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from graspstate.control.assessor import AssessorConfig, GraspStateAssessor
from graspstate.control.experiments import ExperimentConfig, run_closed_loop
from graspstate.control.policies import create_controller
from graspstate.data.normalize import ChannelStats
from graspstate.data.windows import WindowSpec
from graspstate.sim.objects import load_catalogue
from graspstate.sim.trial import TrialConfig
from tests.control.test_experiments import SHORT, _Constant

SPEC = WindowSpec(length=3, interval=1)
VIS, TAC = np.zeros((8, 8, 3), np.uint8), np.zeros((4, 4, 3), np.uint8)


class _Always(torch.nn.Module):
    def forward(self, visual, tactile):
        return torch.tensor([[0.0, 5.0, 0.0]])


def _feed(ticks: int, visual_stamp=lambda i, t: t, tactile_stamp=lambda i, t: t, config=None):
    """Real-time order: two tactile frames, then the camera frame, per 33.3 ms tick; stamps may be bent."""
    a = GraspStateAssessor(_Always(), None, SPEC, config, image_size=8)
    decided = []
    for i in range(ticks):
        t = 1e6 + 33.3 * i
        for j, dt in enumerate((-25.0, -8.3)):
            a.push_tactile(TAC, tactile_stamp(2 * i + j, t + dt))
        decided.append(a.push_visual(VIS, visual_stamp(i, t)) is not None)
    return a, decided


def _blind_after(decided, start):
    """Camera ticks from ``start`` until the next decision (len when none)."""
    later = decided[start:]
    return later.index(True) if True in later else len(later)


def test_clean_stream_decides_every_tick_after_filling():
    a, decided = _feed(40)
    assert decided[:SPEC.span] == [False] * SPEC.span and all(decided[SPEC.span:])


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_a_non_finite_camera_stamp_costs_one_frame(bad):
    a, decided = _feed(60, visual_stamp=lambda i, t: bad if i == 20 else t)
    assert a.counters["visual_bad_stamp"] == 1 and decided[20] is False
    # a dropped camera frame: the window refills (on_visual_gap="restart"), then every tick decides
    assert all(decided[20 + SPEC.span + 1:]) and a.counters["visual_gap"] == 1


@pytest.mark.parametrize("bad", [math.inf, math.nan])
def test_a_non_finite_tactile_stamp_is_dropped(bad):
    a, decided = _feed(60, tactile_stamp=lambda i, t: bad if i == 41 else t)
    assert a.counters["tactile_bad_stamp"] == 1 and all(decided[20 + SPEC.span + 1:])


def test_one_camera_stamp_far_in_the_future_costs_one_frame():
    a, decided = _feed(60, visual_stamp=lambda i, t: t + 3.6e6 if i == 20 else t)
    assert a.counters["visual_jump"] == 1 and a.counters["visual_resync"] == 0
    assert decided[20] is False and all(decided[20 + SPEC.span + 1:])


def test_a_stamp_slightly_in_the_future_is_recovered_after_resync_frames():
    cfg = AssessorConfig(resync_frames=5)  # +0.5 s: within max_jump_s, taken as a gap, then re-synced
    a, decided = _feed(80, visual_stamp=lambda i, t: t + 500.0 if i == 20 else t, config=cfg)
    assert a.counters["visual_resync"] == 1
    assert _blind_after(decided, 21) <= cfg.resync_frames + SPEC.span and all(decided[40:])


@pytest.mark.parametrize("stream", ["visual", "tactile"])
def test_a_sensor_clock_reset_re_syncs_after_k_consistent_frames(stream):
    cfg = AssessorConfig(resync_frames=4)
    reset = (lambda i, t: t - 1e6 + 7.0 if i >= 20 else t) if stream == "visual" else None
    treset = (lambda i, t: t - 1e6 + 7.0 if i >= 40 else t) if stream == "tactile" else (lambda i, t: t)
    a, decided = _feed(300, visual_stamp=reset or (lambda i, t: t), tactile_stamp=treset, config=cfg)
    assert a.counters[f"{stream}_resync"] == 1
    assert _blind_after(decided, 20) <= cfg.resync_frames + SPEC.span + 2
    assert sum(decided[20:]) >= 280 - cfg.resync_frames - SPEC.span - 2  # 300 - 20 ticks, minus the re-sync


def test_two_clocks_that_disagree_from_the_start_are_re_anchored():
    cfg = AssessorConfig(resync_frames=3)
    a, decided = _feed(60, tactile_stamp=lambda i, t: t - 5e5, config=cfg)  # tactile clock 500 s behind
    # filling, then resync_frames stalled ticks, then the tactile part of one window refills
    assert a.counters["clock_resync"] == 1 and all(decided[2 * SPEC.span + cfg.resync_frames:])


def test_reset_forgets_the_clock_offsets():
    a, _ = _feed(40, visual_stamp=lambda i, t: t - 1e6 if i >= 10 else t)
    assert a._clocks["visual"].offset != 0
    a.reset()
    assert a._clocks["visual"].offset == 0 and a.buffered == (0, 0)


def test_the_closed_loop_survives_bad_stamps():
    """Inf, NaN, a future stamp and a camera clock reset during one simulated trial: no exception,
    and the assessor decides again after each."""

    class Faulty(GraspStateAssessor):
        ticks = 0

        def push_visual(self, frame, t):
            i, Faulty.ticks = Faulty.ticks, Faulty.ticks + 1
            bent = {5: math.inf, 7: math.nan, 9: t + 1e7}.get(i, t - 5e5 if i >= 14 else t)
            return super().push_visual(frame, bent)

    spec = load_catalogue().get("tofu_box")
    model = _Constant(2)
    assessor = Faulty(model, ChannelStats.identity(), WindowSpec(length=3),
                      AssessorConfig(time_units_per_second=1000.0, resync_frames=3))
    trace = run_closed_loop(spec, assessor, create_controller("hold"), "excessive",
                            ExperimentConfig(jpeg_quality=95, adjust_before_lift=True), SHORT)
    pred = np.asarray(trace.predicted)
    assert assessor.counters["visual_bad_stamp"] == 2 and assessor.counters["visual_resync"] == 1
    assert (pred[14 + 3 + 3 + 1:] == 2).all()  # decisions again after the reset (k frames + a window)
    assert isinstance(SHORT, TrialConfig)


def test_a_jittery_but_healthy_stream_is_never_shifted():
    rng = np.random.default_rng(0)
    jitter = rng.uniform(-4.0, 4.0, 500)
    a, decided = _feed(150, tactile_stamp=lambda i, t: t + jitter[i], visual_stamp=lambda i, t: t + jitter[300 + i] / 2)
    assert a.counters["clock_resync"] == 0 and a._clocks["tactile"].offset == 0
    assert all(decided[SPEC.span:])


def test_tactile_frames_arriving_a_period_late_are_re_anchored_instead_of_blind():
    # every window is one tactile frame short at its tick: without re-anchoring no decision would come
    a, decided = _feed(60, tactile_stamp=lambda i, t: t - 15.0)
    assert a.counters["clock_resync"] == 1 and all(decided[SPEC.span + 5:])
