"""Physics checks of the simulated rig (issue 5): contact, deformation, slip, force tracking, determinism."""

import numpy as np
import pytest

from graspstate.sim.scene import MAX_FORCE_N, MAX_WIDTH_MM, MIN_FORCE_N, MIN_WIDTH_MM
from graspstate.sim.trial import (
    APPROPRIATE, EXCESSIVE, SLIDING, STATE_COLUMNS, GraspSession, TrialConfig, run_trial,
)

NOISE_BOUND = 6 * max(TrialConfig().tactile_noise_x, TrialConfig().tactile_noise_y, TrialConfig().tactile_noise_z)


def _x_course(result) -> tuple[float, float]:
    """Mean x (counts) over the first and last quarter of the recorded tactile rows."""
    x = result.recording.tactile[..., 0].reshape(len(result.recording.tactile), -1).mean(axis=1)
    q = len(x) // 4
    return float(x[:q].mean()), float(x[-q:].mean())


def test_no_reading_before_contact(cube):
    with GraspSession(cube, 0.0, 20.0, seed=1, render=False) as session:
        before, touched_at = [], None
        while touched_at is None and session.phase < 2:
            tick = session.step_camera_tick()
            if session.pad.contact_forces(session.data):
                touched_at = tick
            else:
                before.append(tick)
        assert touched_at is not None, "the pad never touched the object while closing"
        assert len(before) >= 1 and before[0].state.phase == 0
        readings = np.concatenate([t.tactile for t in before if len(t.tactile)])
        # no load: every axis sits at the zero floor, up to the noise
        assert readings.min() >= 0 and readings.max() < NOISE_BOUND
        assert not any(t.state.in_contact for t in before)
        for _ in range(4):
            tick = session.step_camera_tick()
        assert tick.tactile[-1][..., 0].mean() > 50  # well into the squeeze: a clear load on x


def test_more_force_gives_more_deformation(force_sweep):
    forces = sorted(force_sweep)
    peak = [force_sweep[f].outcome.peak_deformation_mm for f in forces]
    final = [force_sweep[f].outcome.final_deformation_mm for f in forces]
    assert np.all(np.diff(peak) > 0.5), peak
    assert np.all(np.diff(final) > 0.5), final


def test_sliding_lifts_partly_then_slips_and_the_load_fades(loose, cube):
    """A loose grip carries the object at first; as the object relaxes the grip loses force, the
    object slips back down and the taxel load falls during the lift (the real sliding cases)."""
    lift = np.array([st.object_lift_mm for st in loose.states])
    assert loose.label == SLIDING and loose.outcome.max_slip_mm > TrialConfig().slip_threshold_mm
    assert lift.max() > 1.5 and lift[-1] < lift.max() - 1.5  # up partly, then down
    normal = [st.normal_force_n for st in loose.states if st.phase >= 2]
    assert normal[-1] < 0.8 * normal[0]
    early, late = _x_course(loose)
    # the reading fades less than the force: the compressive response, and a tilted contact
    # keeps the nearest taxels loaded (the real sliding cases: -1 % to -30 % early to late)
    assert late < 0.98 * early, (early, late)


def test_appropriate_plateau_and_excessive_damage(held, cube):
    ok, crush = held[10.0], held[35.0]
    assert ok.label == APPROPRIATE and ok.outcome.lifted_without_slip and ok.outcome.final_object_lift_mm > 10.0
    early, late = _x_course(ok)
    assert 0.95 * early < late <= early + 1.0, (early, late)  # a plateau (the pad creeps a little)
    assert crush.label == EXCESSIVE and crush.outcome.damaged
    assert crush.outcome.peak_deformation_mm > cube.damage_limit_mm
    early_c, late_c = _x_course(crush)
    assert 0.95 * early_c < late_c <= early_c + 1.0
    assert early_c > early  # harder squeeze, more load
    assert (crush.recording.tactile == 255).mean() > (ok.recording.tactile == 255).mean()


def test_recording_timeline_matches_the_real_recordings(loose):
    """~66 Hz tactile clock with jitter, 30 Hz camera, ~1.5 s: 91-101 rows like the real CSVs."""
    rec, cfg = loose.recording, TrialConfig()
    steps = np.diff(rec.tactile_times)
    assert 91 <= len(rec.tactile) <= 101 and 40 <= len(rec.visual) <= 46
    assert abs(1000 / steps.mean() - cfg.tactile_hz) < 2.0 and steps.std() > 0.5
    assert steps.min() >= 10.0 and steps.max() <= 19.0
    assert abs(np.diff(rec.visual_times).mean() - 1000 / 30) < 0.1
    lift_frames = sum(st.phase == 2 for st in loose.states)
    assert 30 <= lift_frames <= 40  # the paper's 30-40 camera frames over the lift


def test_pad_normal_force_tracks_the_command(force_sweep):
    """Once the grip is steady (lift and hold), the pad's summed normal force is within 5 % + 0.3 N."""
    for f, result in force_sweep.items():
        steady = [s.normal_force_n for s in result.states if s.phase >= 2 and s.in_contact]
        assert len(steady) > 30
        assert np.max(np.abs(np.array(steady) - f)) <= 0.05 * f + 0.3, (f, min(steady), max(steady))


def test_instantaneous_states_follow_the_physics(force_sweep, loose):
    assert SLIDING in [s.state for s in loose.states if s.phase >= 2]
    assert all(s.state == APPROPRIATE for s in force_sweep[4.0].states)
    assert force_sweep[35.0].states[-1].state == EXCESSIVE
    assert all(s.state != SLIDING for s in loose.states if s.phase < 2)


def test_same_seed_same_trial_and_recording_shape(cube):
    a = run_trial(cube, 30.0, 12.0, seed=5, image_size=24)
    b = run_trial(cube, 30.0, 12.0, seed=5, image_size=24)
    c = run_trial(cube, 30.0, 12.0, seed=6, image_size=24, render=False)
    ra, rb = a.recording, b.recording
    for key in ("visual", "visual_times", "tactile", "tactile_times"):
        np.testing.assert_array_equal(getattr(ra, key), getattr(rb, key))
    for key in ra.extras:
        np.testing.assert_array_equal(ra.extras[key], rb.extras[key])
    assert a.outcome == b.outcome
    assert c.outcome.peak_deformation_mm != a.outcome.peak_deformation_mm
    # shapes, rates and the ground truth that goes into the GSA case
    cfg = TrialConfig()
    assert ra.visual.shape[1:] == (24, 24, 3) and ra.visual.dtype == np.uint8
    first = int(np.ceil(cfg.record_start_s * cfg.camera_hz - 1e-9))  # recording starts before the lift
    assert len(ra.visual) == int(cfg.duration_s * cfg.camera_hz) + 1 - first
    assert ra.extras["tactile_forces"].shape == (len(ra.tactile), 4, 4, 3)
    assert ra.extras["state_per_visual_frame"].shape == (len(ra.visual), len(STATE_COLUMNS))
    assert np.all(np.diff(ra.visual_times) > 0) and np.all(np.diff(ra.tactile_times) > 0)
    assert abs(np.diff(ra.visual_times).mean() - 1000 / 30) < 0.1
    assert abs(np.diff(ra.tactile_times).mean() - 1000 / cfg.tactile_hz) < 0.6
    # 5-frame visual windows hold 10-12 tactile frames strictly inside them (the window takes 10)
    vt, tt = ra.visual_times, ra.tactile_times
    counts = [np.sum((tt > vt[i]) & (tt < vt[i + 5])) for i in range(len(vt) - 5)]
    assert min(counts) >= 10 and max(counts) <= 12
    # the camera sees the scene change as the fingers squeeze the object
    assert ra.visual[0].std() > 5
    assert np.abs(ra.visual[0].astype(int) - ra.visual[-1].astype(int)).mean() > 2


def test_command_is_clamped_and_acts_during_the_lift(cube, loose):
    with GraspSession(cube, cube.width_mm - 1.0, 20.0, seed=3, render=False) as session:
        session.command(500.0, 100.0)
        assert (session.command_width_mm, session.command_force_n) == (MAX_WIDTH_MM, MAX_FORCE_N)
        session.command(-5.0, 0.0)
        assert (session.command_width_mm, session.command_force_n) == (MIN_WIDTH_MM, MIN_FORCE_N)
        session.command(cube.width_mm - 1.0, 20.0)
        while session.phase < 2:
            session.step_camera_tick()
        session.step_camera_tick()
        session.command(0.0, 25.0)  # the closed loop tightens the grip early in the lift
        while not session.done:
            tick = session.step_camera_tick()
        assert tick.state.command_force_n == 25.0
        rescued = session.outcome()
    assert rescued.max_slip_mm < loose.outcome.max_slip_mm - 5.0
    assert rescued.final_object_lift_mm > 8.0
    with pytest.raises(RuntimeError, match="done"):
        session.step_camera_tick()


def test_trial_config_yaml_and_validation(tmp_path):
    good = tmp_path / "t.yaml"
    good.write_text("lift_speed_mm_s: 20\nhold_s: 0.1\n")
    cfg = TrialConfig.from_yaml(good)
    base = TrialConfig()
    assert cfg.lift_speed_mm_s == 20.0 and abs(cfg.duration_s - (base.lift_start_s + base.lift_mm / 20 + 0.1)) < 1e-9
    bad = tmp_path / "bad.yaml"
    bad.write_text("lift_speed: 20\n")
    with pytest.raises(ValueError, match=r"bad\.yaml.*lift_speed"):
        TrialConfig.from_yaml(bad)
    bad.write_text("lift_speed_mm_s: fast\n")
    with pytest.raises(ValueError, match=r"bad\.yaml"):
        TrialConfig.from_yaml(bad)
    with pytest.raises(ValueError, match="lift_start_s"):
        TrialConfig(close_start_s=0.5, lift_start_s=0.4)
    with pytest.raises(ValueError, match="camera_hz"):
        TrialConfig(camera_hz=0)


def test_appearance_randomisation_changes_the_look_not_the_physics_draws(cube):
    from graspstate.sim.scene import SceneVariation, build_mjcf

    plain = SceneVariation.draw(np.random.default_rng(7))
    again = np.random.default_rng(7)
    varied = SceneVariation.draw(again, random_colours=1.0, size_jitter=0.2)
    # the physics draws come first and are the same; with both options off nothing more is drawn
    assert (varied.offset_mm, varied.friction_scale, varied.young_scale) == (
        plain.offset_mm, plain.friction_scale, plain.young_scale)
    assert plain.colours is None and plain.depth_height_scale == (1.0, 1.0)
    assert varied.colours is not None and varied.depth_height_scale != (1.0, 1.0)
    assert all(0.8 <= k <= 1.2 for k in varied.depth_height_scale)
    light, dark = sorted(varied.colours, key=sum, reverse=True)
    assert max(light) >= 0.8 and max(dark) <= 0.55  # one light and one dark square: the checker stays visible
    xml = build_mjcf(cube, varied)
    assert "rgb1=\"%.6g" % varied.colours[0][0] in xml and "0.9 0.3 0.1" not in xml
    # whole trials: random colours change the pixels, the same seed still gives the same trial
    cfg = TrialConfig(random_colours=1.0, size_jitter=0.1)
    a = run_trial(cube, 30.0, 12.0, seed=5, image_size=24, config=cfg)
    b = run_trial(cube, 30.0, 12.0, seed=5, image_size=24, config=cfg)
    base = run_trial(cube, 30.0, 12.0, seed=5, image_size=24)
    np.testing.assert_array_equal(a.recording.visual, b.recording.visual)
    assert np.abs(a.recording.visual[0].astype(int) - base.recording.visual[0].astype(int)).mean() > 5
    assert a.label == base.label  # a 10 % change of depth and height does not change this grasp's outcome
    with pytest.raises(ValueError, match="random_colours"):
        TrialConfig(random_colours=1.5)
    with pytest.raises(ValueError, match="size_jitter"):
        TrialConfig(size_jitter=0.6)
