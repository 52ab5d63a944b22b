"""Controllers: the paper's rule as printed, its corrected variant, the adaptive one, the limits."""

from __future__ import annotations

import pytest

from graspstate.control.policies import (
    APPROPRIATE,
    EXCESSIVE,
    SLIDING,
    AdaptiveConfig,
    GripperCommand,
    GripperLimits,
    RuleConfig,
    create_controller,
    list_controllers,
)


def test_paper_rule_as_printed():
    c = create_controller("paper")
    assert c.reset(66, 5) == GripperCommand(66, 5)
    assert c.step(SLIDING) == GripperCommand(65, 6)
    assert c.step(APPROPRIATE) == GripperCommand(65, 6)
    assert c.step(EXCESSIVE) == GripperCommand(66, 7)  # the printed rule raises force on excessive
    assert c.step(None) == GripperCommand(66, 7)  # no assessment: hold


def test_corrected_rule_lowers_force_on_excessive():
    c = create_controller("paper-corrected")
    c.reset(48, 32)
    assert c.step(EXCESSIVE) == GripperCommand(49, 31)
    assert c.step(SLIDING) == GripperCommand(48, 32)


def test_hold_never_moves():
    c = create_controller("hold")
    c.reset(66, 5)
    for s in (SLIDING, EXCESSIVE, APPROPRIATE, None):
        assert c.step(s) == GripperCommand(66, 5)


def test_limits_clamp_and_do_not_wind_up():
    c = create_controller("paper")
    c.reset(1.5, 39.0)
    for _ in range(5):
        cmd = c.step(SLIDING)
    assert cmd == GripperCommand(0.0, 40.0)
    # after saturating, one excessive step moves away from the limit at once (no wind-up)
    c2 = create_controller("paper-corrected")
    c2.reset(1.0, 39.0)
    for _ in range(10):
        c2.step(SLIDING)
    assert c2.step(EXCESSIVE) == GripperCommand(1.0, 39.0)
    assert GripperLimits().clamp(500, 1) == GripperCommand(110, 3)


def test_force_quantisation_of_the_old_rg2():
    lim = GripperLimits(force_quantum_n=2.0)
    assert lim.clamp(50, 5.2).force_n == 6.0
    assert lim.clamp(50, 2.0).force_n == 4.0  # 3 N minimum rounds up to the first 2 N step
    assert lim.clamp(50, 41.0).force_n == 40.0
    c = create_controller("paper", limits=lim)
    c.reset(66, 5)  # quantised command 4 N, internal target 5 N
    assert c.command.force_n in (4.0, 6.0)
    forces = [c.step(SLIDING).force_n for _ in range(4)]
    assert forces == [6.0, 8.0, 8.0, 10.0]  # targets 6, 7, 8, 9 N rounded half up to the 2 N grid
    assert all(f % 2 == 0 for f in forces)


def test_adaptive_hysteresis_waits_for_confirmation():
    c = create_controller("adaptive", confirm_ticks=2, settle_ticks=0)
    c.reset(60, 10)
    assert c.step(SLIDING) == GripperCommand(60, 10)  # first sighting: no action
    assert c.step(SLIDING) == GripperCommand(58, 12)  # confirmed
    assert c.step(SLIDING) == GripperCommand(56, 14)
    assert c.step(EXCESSIVE) == GripperCommand(56, 14)  # a single flipped window is ignored
    assert c.step(SLIDING) == GripperCommand(56, 14)  # run restarted
    assert c.step(APPROPRIATE) == GripperCommand(56, 14)


def test_adaptive_steps_shrink_when_the_state_flips():
    c = create_controller("adaptive", confirm_ticks=1, width_step_mm=2, force_step_n=2, shrink=0.5,
                          settle_ticks=0)
    c.reset(60, 10)
    assert c.step(SLIDING) == GripperCommand(58, 12)
    assert c.step(EXCESSIVE) == GripperCommand(59, 11)  # flip: steps halve to 1
    assert c.step(SLIDING) == GripperCommand(58.5, 11.5)  # flip again: 0.5
    for _ in range(5):
        cmd = c.step(EXCESSIVE if c.command.width_mm < 59 else SLIDING)
    assert c.width_step_mm == AdaptiveConfig().min_width_step_mm  # floors hold
    c.reset(60, 10)  # a new trial restores the full step
    assert c.width_step_mm == 2.0


def test_adaptive_settles_after_each_step():
    """After a release it holds settle_ticks ticks, assessed or not, then needs a fresh confirmation;
    a tightening step is not held."""
    c = create_controller("adaptive", confirm_ticks=2, settle_ticks=3)
    c.reset(60, 10)
    c.step(EXCESSIVE)
    assert c.step(EXCESSIVE) == GripperCommand(62, 8)  # confirmed: one step
    held = [c.step(s) for s in (EXCESSIVE, None, EXCESSIVE)]  # the stale window's verdicts are ignored
    assert held == [GripperCommand(62, 8)] * 3
    assert c.step(EXCESSIVE) == GripperCommand(62, 8)  # a fresh run starts after the settling
    assert c.step(EXCESSIVE) == GripperCommand(64, 6)
    with pytest.raises(ValueError, match="grasp state must be"):
        c.step(5)  # checked while settling too
    c.reset(60, 10)  # a new trial does not inherit the settling
    c.step(SLIDING)
    assert c.step(SLIDING) == GripperCommand(58, 12)
    assert c.step(SLIDING) == GripperCommand(56, 14)  # tightening: no settling
    with pytest.raises(ValueError, match="settle_ticks"):
        AdaptiveConfig(settle_ticks=-1)


def test_adaptive_probes_an_appropriate_grasp_until_the_first_slip():
    """A confirmed appropriate grasp is released by the probe step (then settled, as any release),
    until a slip is confirmed; from then on appropriate holds, and the slip after a probe is a flip."""
    c = create_controller("adaptive", confirm_ticks=2, settle_ticks=1, probe_width_mm=1, probe_force_n=1)
    c.reset(60, 20)
    assert c.probing
    assert c.step(APPROPRIATE) == GripperCommand(60, 20)  # not yet confirmed
    assert c.step(APPROPRIATE) == GripperCommand(61, 19)  # probe
    assert c.step(APPROPRIATE) == GripperCommand(61, 19)  # settling
    assert [c.step(APPROPRIATE) for _ in range(2)] == [GripperCommand(61, 19), GripperCommand(62, 18)]
    c.step(APPROPRIATE)  # settling
    c.step(SLIDING)
    assert c.probing  # one sliding window is not a slip
    assert c.step(SLIDING) == GripperCommand(61, 19)  # confirmed slip after a probe: halved step
    assert not c.probing
    assert [c.step(APPROPRIATE) for _ in range(4)] == [GripperCommand(61, 19)] * 4  # no more probing
    c.reset(60, 20)  # a new trial probes again
    assert c.probing
    few = create_controller("adaptive", confirm_ticks=1, settle_ticks=0, probe_max=2)
    few.reset(60, 20)
    assert [few.step(APPROPRIATE).width_mm for _ in range(4)] == [61, 62, 62, 62]  # at most probe_max probes
    assert not few.probing
    off = create_controller("adaptive", probe_width_mm=0, probe_force_n=0)
    off.reset(60, 20)
    assert not off.probing
    assert [off.step(APPROPRIATE) for _ in range(5)] == [GripperCommand(60, 20)] * 5
    with pytest.raises(ValueError, match="probe_force_n"):
        AdaptiveConfig(probe_force_n=-1)


def test_a_probe_on_a_force_limited_grip_opens_from_the_measured_gap():
    """The fingers stand wider than the command (a force-limited crush): until an excessive grasp is
    confirmed, a probe opens past the measured gap, not the command; without a gap, or once the
    model has confirmed a crush, or with probe_from_gap off, it opens from the command."""
    c = create_controller("adaptive", confirm_ticks=1, settle_ticks=0, probe_width_mm=1, probe_force_n=1, probe_stop_mm=0)
    c.reset(33, 32)
    c.observe_gap(43.0)
    assert c.step(APPROPRIATE) == GripperCommand(44, 31)  # past the fingers, not 34 mm
    c.observe_gap(43.5)  # the command is now the wider: a plain 1 mm probe
    assert c.step(APPROPRIATE) == GripperCommand(45, 30)
    c.observe_gap(float("nan"))  # an unreadable gap is no gap
    assert c.step(APPROPRIATE) == GripperCommand(46, 29)
    crushed = create_controller("adaptive", confirm_ticks=1, settle_ticks=0)
    crushed.reset(33, 32)
    crushed.observe_gap(43.0)
    assert crushed.step(EXCESSIVE) == GripperCommand(35, 30)  # a release opens from the command
    assert crushed.step(APPROPRIATE) == GripperCommand(36, 29)  # after a confirmed crush: from the command
    off = create_controller("adaptive", confirm_ticks=1, settle_ticks=0, probe_from_gap=False)
    off.reset(33, 32)
    off.observe_gap(43.0)
    assert off.step(APPROPRIATE) == GripperCommand(34, 31)
    c.reset(33, 32)  # a new trial forgets the gap and the crush
    assert c.step(APPROPRIATE) == GripperCommand(34, 31)
    for rule in ("hold", "paper", "paper-corrected"):
        r = create_controller(rule)
        r.reset(33, 32)
        r.observe_gap(43.0)  # the fixed rules ignore it
        assert r.step(APPROPRIATE) == GripperCommand(33, 32)


def test_probing_stops_once_the_object_no_longer_pushes_the_fingers_open():
    """After a probe, the next one comes only while the gap stands probe_stop_mm or more past the
    command (a squeezed object springing back); the first probe never waits for it."""
    c = create_controller("adaptive", confirm_ticks=1, settle_ticks=0, probe_width_mm=1, probe_force_n=1)
    assert c.config.probe_stop_mm == 1.25
    c.reset(33, 32)
    c.observe_gap(40.0)
    assert c.step(APPROPRIATE) == GripperCommand(41, 31)  # the first probe, from the gap
    c.observe_gap(45.0)  # the sponge sprang back 4 mm past the command: still squeezed
    assert c.probing and c.step(APPROPRIATE) == GripperCommand(46, 30)
    c.observe_gap(47.0)  # 1 mm past the command: it no longer holds the fingers open
    assert not c.probing
    assert [c.step(APPROPRIATE) for _ in range(3)] == [GripperCommand(46, 30)] * 3
    c.observe_gap(49.0)  # pushing again (a reading, not a new trial): probing resumes
    assert c.probing
    c.reset(33, 32)  # a new trial: no probe yet, so the gap does not stop the first one
    c.observe_gap(33.5)
    assert c.probing and c.step(APPROPRIATE) == GripperCommand(34.5, 31)
    blind = create_controller("adaptive", confirm_ticks=1, settle_ticks=0)
    blind.reset(60, 20)  # no gap reading: probing as before, up to probe_max
    assert [blind.step(APPROPRIATE).width_mm for _ in range(3)] == [61, 62, 63]
    off = create_controller("adaptive", confirm_ticks=1, settle_ticks=0, probe_stop_mm=0)
    off.reset(33, 32)
    off.observe_gap(40.0)
    off.step(APPROPRIATE)
    off.observe_gap(41.2)
    assert off.probing
    with pytest.raises(ValueError, match="probe_stop_mm"):
        AdaptiveConfig(probe_stop_mm=-1)


def test_bad_inputs_raise_clear_errors():
    with pytest.raises(ValueError, match="unknown controller 'pid'"):
        create_controller("pid")
    with pytest.raises(ValueError, match="grasp state must be"):
        c = create_controller("paper")
        c.reset(50, 10)
        c.step(3)
    with pytest.raises(RuntimeError, match="reset"):
        create_controller("adaptive").step(SLIDING)
    with pytest.raises(ValueError, match="shrink"):
        AdaptiveConfig(shrink=0)
    with pytest.raises(ValueError, match="RuleConfig.excessive"):
        RuleConfig(excessive=(1.0,))
    with pytest.raises(ValueError, match="min_force_n < max_force_n"):
        GripperLimits(min_force_n=50)
    assert set(list_controllers()) == {"hold", "paper", "paper-corrected", "adaptive"}
