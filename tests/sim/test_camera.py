"""The wrist camera's pose, the scene's look and the procedural textures (sim/camera.py, textures.py)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from graspstate.sim import camera
from graspstate.sim.camera import CameraPose, draw_look, expose, load_camera_ranges
from graspstate.sim.textures import KINDS, make_texture
from graspstate.sim.trial import TrialConfig, run_trial

RANDOM = TrialConfig(photo_textures=1.0, scene_randomisation=1.0, view_jitter=1.0)


def test_textures_are_varied_photo_like_and_deterministic():
    rng = np.random.default_rng(0)
    images = [make_texture(rng, 32, kind) for kind in KINDS]
    for kind, img in zip(KINDS, images):
        assert img.shape == (32, 32, 3) and img.dtype == np.uint8
        assert 2 < img.std() < 90, kind  # a visible pattern, no saturated two-colour checker
    assert len({img.tobytes() for img in images}) == len(KINDS)
    np.testing.assert_array_equal(make_texture(np.random.default_rng(4), 32), make_texture(np.random.default_rng(4), 32))
    with pytest.raises(ValueError, match="unknown texture kind 'marble'"):
        make_texture(rng, 32, "marble")


def test_pose_axes_are_orthonormal_and_looking_down():
    pose = CameraPose(0, -45, 115, 68, 7, 58)
    ax = np.array(pose.xyaxes()).reshape(2, 3)
    np.testing.assert_allclose(ax @ ax.T, np.eye(2), atol=1e-12)
    view = -np.cross(ax[0], ax[1])  # the camera looks along its -z
    assert view[2] < -0.9 and view[1] > 0.3  # down, towards +y past the fingers
    with pytest.raises(ValueError, match="pitch"):
        CameraPose(0, 0, 0, 95, 0, 58)
    with pytest.raises(ValueError, match="field of view"):
        CameraPose(0, 0, 0, 60, 0, 5)


def test_view_jitter_stays_in_the_documented_ranges_and_shifts_add():
    ranges = camera.camera_ranges()
    nominal = ranges.nominal.as_row()
    fixed = [draw_look(TrialConfig(), seed).pose.as_row() for seed in range(3)]
    for row in fixed:
        np.testing.assert_array_equal(row, nominal)
    half = np.array([ranges.jitter[c] for c in camera.POSE_COLUMNS])
    rows = np.stack([draw_look(TrialConfig(view_jitter=0.5), seed).pose.as_row() for seed in range(40)])
    assert np.all(np.abs(rows - nominal) <= 0.5 * half + 1e-9)
    assert np.all(rows.std(0) > 0.1 * half)  # every pose parameter varies
    shifted = draw_look(TrialConfig(camera_pitch_deg=-10.0, camera_dx_mm=5.0), 0).pose
    assert (shifted.pitch_deg, shifted.x_mm) == (nominal[3] - 10.0, nominal[0] + 5.0)
    with pytest.raises(ValueError, match="pitch"):
        TrialConfig(camera_pitch_deg=-70.0)
    wide = np.stack([draw_look(TrialConfig(view_jitter=1.5), seed).pose.as_row() for seed in range(40)])
    assert np.all(np.abs(wide - nominal) <= 1.5 * half + 1e-9) and np.any(np.abs(wide - nominal) > half)
    with pytest.raises(ValueError, match="view_jitter"):
        TrialConfig(view_jitter=2.5)
    with pytest.raises(ValueError, match="scene_randomisation"):
        TrialConfig(scene_randomisation=-0.1)


def test_scene_randomisation_varies_lights_exposure_and_clutter_only_when_on():
    plain = [draw_look(TrialConfig(), s).summary() for s in range(4)]
    assert all(p == plain[0] for p in plain) and plain[0]["clutter"] == 0
    looks = [draw_look(RANDOM, s) for s in range(12)]
    assert len({round(lk.headlight[0], 6) for lk in looks}) == 12
    assert len({round(float(lk.gain[0]), 6) for lk in looks}) == 12
    assert max(len(lk.clutter) for lk in looks) >= 3
    assert all(lk.object_texture is not None for lk in looks)
    keep = camera.camera_ranges().clutter["keep_out_mm"] / 1000.0
    assert all(np.hypot(*c.pos_m[:2]) >= keep for lk in looks for c in lk.clutter)


def test_expose_applies_gain_and_noise_deterministically():
    look = draw_look(TrialConfig(), 0)
    grey = np.full((32, 32, 3), 100, np.uint8)
    bright = dataclasses.replace(look, gain=look.gain * 1.5, noise_dn=0.0, vignetting=0.0, gamma=1.0,
                                 frame_rng=np.random.default_rng(0))
    out = expose(grey, bright, 16)
    assert out.shape == (16, 16, 3) and np.all(out == 150)
    noisy = [expose(grey, dataclasses.replace(look, frame_rng=np.random.default_rng(1)), 16) for _ in range(2)]
    np.testing.assert_array_equal(*noisy)
    assert noisy[0].std() > 0.3


def test_look_changes_pixels_never_the_physics(cube):
    a = run_trial(cube, 0.0, 12.0, seed=5, image_size=16, config=RANDOM)
    b = run_trial(cube, 0.0, 12.0, seed=5, image_size=16, config=TrialConfig())
    assert a.outcome == b.outcome
    np.testing.assert_array_equal(a.recording.tactile, b.recording.tactile)
    np.testing.assert_array_equal(a.recording.extras["state_per_visual_frame"], b.recording.extras["state_per_visual_frame"])
    assert np.abs(a.recording.visual.astype(int) - b.recording.visual.astype(int)).mean() > 10
    pose = a.recording.extras["camera_pose"]
    assert pose.shape == (6,) and not np.array_equal(pose, camera.camera_ranges().nominal.as_row())
    np.testing.assert_array_equal(pose, draw_look(RANDOM, 5).pose.as_row())


def test_camera_ranges_file_errors_name_the_field(tmp_path: Path):
    text = camera.CAMERA_RANGES_PATH.read_text()
    bad = tmp_path / "camera.yaml"
    bad.write_text(text.replace("pitch_deg: 8.0", "pitch_deg: -8.0"))
    with pytest.raises(ValueError, match=r"camera.yaml: view_jitter.pitch_deg: expected a number >= 0"):
        load_camera_ranges(bad)
    bad.write_text(text.replace("gamma: [0.85, 1.15]", "gamma: [1.2, 0.9]"))
    with pytest.raises(ValueError, match=r"exposure.gamma"):
        load_camera_ranges(bad)
    bad.write_text("nominal: {}\n")
    with pytest.raises(ValueError, match="expected the mappings"):
        load_camera_ranges(bad)
