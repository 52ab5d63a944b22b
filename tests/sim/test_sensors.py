import ctypes.util
import json
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from graspstate.sim.sensors import FULL_SCALE_COUNTS, TactileSensorModel, _SensorInstance, tactile_to_image
from graspstate.sim.trial import TrialConfig


def _load(normal: float = 1.0, shear: float = 0.0) -> np.ndarray:
    """An even load of ``normal`` N over the pad (per taxel / 16), shear per taxel."""
    f = np.zeros((4, 4, 3))
    f[..., 0], f[..., 1], f[..., 2] = shear, -shear, normal / 16
    return f


def test_encoding_is_counts_from_a_zero_floor_clipped_and_rounded():
    assert tactile_to_image(np.zeros((4, 4, 3))).max() == 0
    assert tactile_to_image(np.full((4, 4, 3), 1e4)).min() == 255  # clipped, not wrapped
    assert tactile_to_image(np.full((4, 4, 3), -30.0)).max() == 0
    np.testing.assert_array_equal(tactile_to_image(np.full((2, 4, 4, 3), 12.4)), 12)


def test_fitted_pad_x_carries_the_load_and_saturates():
    """The shipped fit: every axis reads 0 unloaded, x is the strongest axis and grows with the
    load with a falling slope, and under a hard squeeze x reaches 255 on some taxels."""
    sensor = _SensorInstance(replace(TactileSensorModel.fitted(), noise_x=0.0, noise_y=0.0, noise_z=0.0),
                             np.random.default_rng(0))
    assert sensor.apply(np.zeros((4, 4, 3))).max() == 0.0
    means = np.array([sensor.apply(_load(f)).mean(axis=(0, 1)) for f in (0.3, 1.0, 3.0, 10.0, 40.0)])
    assert np.all(means[:, 0] > means[:, 1]) and np.all(means[:, 0] > means[:, 2])
    assert np.all(np.diff(means, axis=0) > 0)
    steps = np.diff(means[:, 0]) / np.diff([0.3, 1.0, 3.0, 10.0, 40.0])
    assert np.all(np.diff(steps) < 0)  # saturating response
    hard = sensor.apply(_load(40.0))
    assert hard.max() == FULL_SCALE_COUNTS and hard.min() >= 0.0


def test_gains_vary_between_trials_and_taxels():
    model = replace(TactileSensorModel.fitted(), noise_x=0.0, noise_y=0.0, noise_z=0.0, dead_y=0.0, dead_z=0.0)
    levels = [_SensorInstance(model, np.random.default_rng(i)).apply(_load(3.0))[..., 0] for i in range(40)]
    trial_means = np.array([lv.mean() for lv in levels])
    assert trial_means.std() / trial_means.mean() > 0.05  # a model cannot lean on one level
    assert np.mean([lv.std() for lv in levels]) > 10.0  # an uneven pad, as the real one


def test_noise_and_dead_channels_follow_the_model():
    model = replace(TactileSensorModel.ideal(), noise_x=2.5, dead_y=0.5)
    sensor = _SensorInstance(model, np.random.default_rng(2))
    samples = np.stack([sensor.apply(_load(5.0)) for _ in range(300)])
    assert abs(samples[..., 0].std(axis=0).mean() - 2.5) < 0.3
    assert np.all(samples[..., 2].std(axis=0) < 1e-9)  # no noise asked on z
    dead = sensor.dead[..., 1]
    assert dead.any() and not dead.all() and np.all(samples[:, dead, 1] == 0.0)
    assert not sensor.dead[..., 0].any()


def test_shear_raises_y_and_a_held_load_relaxes():
    model = replace(TactileSensorModel.ideal(), shear_counts_per_n=100.0, relax_per_s=0.05)
    sensor = _SensorInstance(model, np.random.default_rng(3))
    still = sensor.apply(_load(3.0), 0.0)
    assert sensor.apply(_load(3.0, shear=0.1), 0.0)[..., 1].mean() > still[..., 1].mean() + 5
    later = sensor.apply(_load(3.0), 1.0)
    np.testing.assert_allclose(later, still * 0.95, rtol=1e-6)


def test_sensor_model_is_validated_and_set_through_the_trial_config():
    with pytest.raises(ValueError, match="dead_y"):
        TactileSensorModel(dead_y=1.5)
    with pytest.raises(ValueError, match="noise_x"):
        TactileSensorModel(noise_x=-0.1)
    with pytest.raises(ValueError, match="half_force_x"):
        TactileSensorModel(half_force_x=0.0)
    assert TrialConfig().sensor_model() == TactileSensorModel.fitted()
    cfg = TrialConfig(tactile_noise_x=0.2, tactile_dead_z=0.0)
    assert cfg.sensor_model().noise_x == 0.2 and cfg.sensor_model().dead_z == 0.0


def _render_in_subprocess(backend: str) -> subprocess.CompletedProcess:
    code = ("from graspstate.sim.objects import load_catalogue\n"
            "from graspstate.sim.trial import GraspSession\n"
            "GraspSession(load_catalogue().get('cake_box'), 0, 10, image_size=16)\n")
    env = {**os.environ, "MUJOCO_GL": backend}
    env.pop("PYOPENGL_PLATFORM", None)
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)


def test_unusable_backend_gives_an_error_naming_mujoco_gl():
    proc = _render_in_subprocess("glx")
    assert proc.returncode != 0
    assert "RenderingUnavailable" in proc.stderr and "MUJOCO_GL" in proc.stderr


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa is installed here")
def test_missing_osmesa_gives_an_error_naming_mujoco_gl():
    proc = _render_in_subprocess("osmesa")
    assert proc.returncode != 0
    assert "MUJOCO_GL='osmesa'" in proc.stderr and "libOSMesa" in proc.stderr


def test_foundation_shares_load_the_nearest_taxels_first():
    """A tilted face on an elastic foundation: a light load on the closest taxels only, a heavy one on
    all of them (nearest most), the shares sum to 1, and without a tilt they are the cover's."""
    from graspstate.sim.sensors import foundation_shares

    cover = np.ones((4, 4))
    gap = np.tile(np.arange(4) * 0.2, (4, 1))  # the gap grows along the columns: 0, 0.2, 0.4, 0.6 mm
    light = foundation_shares(cover, gap, 0.5, 1.0)  # 0.5 N at 1 N/mm per taxel: 0.125 mm deep
    assert np.isclose(light.sum(), 1.0) and np.allclose(light[:, 1:], 0.0) and np.allclose(light[:, 0], 0.25)
    heavy = foundation_shares(cover, gap, 40.0, 1.0)
    assert np.isclose(heavy.sum(), 1.0) and (heavy > 0).all() and np.all(np.diff(heavy[0]) < 0)
    # depth d with 4 * sum(d - g) = 40 N -> d = 2.8 mm; taxel share (d - g) / 10
    assert np.allclose(heavy[0], (2.8 - gap[0]) / 40.0 * 1.0)
    half = np.zeros((4, 4))
    half[:2] = 1.0
    assert np.allclose(foundation_shares(half, np.zeros((4, 4)), 3.0, 1.0), half / 8)
    with pytest.raises(ValueError, match="no covered taxel"):
        foundation_shares(np.zeros((4, 4)), gap, 1.0, 1.0)


def test_the_fitted_pad_draws_a_tilt_per_trial():
    model = TactileSensorModel.fitted()
    assert model.tilt_mm > 0 and TactileSensorModel.ideal().tilt_mm == 0
    gaps = [_SensorInstance(model, np.random.default_rng(s)).gap for s in range(3)]
    assert all(g.shape == (4, 4) for g in gaps) and not np.allclose(gaps[0], gaps[1])
    assert np.allclose(_SensorInstance(TactileSensorModel.ideal(), np.random.default_rng(0)).gap, 0.0)


def test_the_y_and_z_ratios_carry_a_factor_per_trial():
    """Between objects y/x and z/x differ (fitted object_ratio_*); within a trial the factor is
    common to every taxel, so with no per-taxel spread the 16 ratios are equal."""
    model = replace(TactileSensorModel.ideal(), object_ratio_y_log_sd=0.3, object_ratio_z_log_sd=0.2)
    pads = [_SensorInstance(model, np.random.default_rng(s)) for s in range(200)]
    for pad in pads[:3]:
        assert np.ptp(pad.ratio_y) == 0 and np.ptp(pad.ratio_z) == 0
    ry = np.log([p.ratio_y[0, 0] for p in pads])
    rz = np.log([p.ratio_z[0, 0] for p in pads])
    assert 0.25 < ry.std() < 0.35 and 0.15 < rz.std() < 0.25
    assert abs(np.mean(np.exp(ry)) - 1.0) < 0.06  # log-normal with mean 1: the fitted levels stay
    assert np.all(_SensorInstance(TactileSensorModel.ideal(), np.random.default_rng(0)).ratio_y == 1.0)
    fitted = TactileSensorModel.fitted()
    assert fitted.object_ratio_y_log_sd > 0 and fitted.object_ratio_z_log_sd > 0
    assert TrialConfig(tactile_object_ratio_y_log_sd=0.5).sensor_model().object_ratio_y_log_sd == 0.5


def test_the_fitted_pad_loads_rows_0_1_first_on_a_light_grip():
    """The mean row tilt (CONTACT_TILT_MEAN_MM): averaged over trials, a light grip loads rows 0-1
    more than rows 2-3 (the real pad's x_top_share 0.75 sliding); a firm one nearly evenly."""
    from graspstate.sim.sensors import CONTACT_TILT_MEAN_MM, foundation_shares

    model = TactileSensorModel.fitted()
    assert model.tilt_mean_mm == CONTACT_TILT_MEAN_MM > 0
    cover = np.ones((4, 4))
    light, firm = [], []
    for s in range(200):
        gap = _SensorInstance(model, np.random.default_rng(s)).gap
        light.append(foundation_shares(cover, gap, 0.5, model.foundation_n_per_mm)[:2].sum())
        firm.append(foundation_shares(cover, gap, 30.0, model.foundation_n_per_mm)[:2].sum())
    assert np.mean(light) > 0.57 and 0.45 < np.mean(firm) < np.mean(light) - 0.05
    flat = _SensorInstance(replace(model, tilt_mm=0.0, tilt_mean_mm=0.0), np.random.default_rng(0)).gap
    assert foundation_shares(cover, flat, 0.5, model.foundation_n_per_mm)[:2].sum() == pytest.approx(0.5)


# ---------------------------------------------------------------- pad redraw (training augmentation)

def _spreadless(**extra) -> dict:
    """TrialConfig fields of a pad without draws: no gain or ratio spread, noise, dead channels or creep."""
    zero = ("object_gain_log_sd", "taxel_gain_log_sd", "ratio_y_log_sd", "ratio_z_log_sd", "object_ratio_y_log_sd",
            "object_ratio_z_log_sd", "noise_x", "noise_y", "noise_z", "dead_x", "dead_y", "dead_z", "relax_per_s")
    return {**{f"tactile_{k}": 0.0 for k in zero}, **extra}


def test_pad_redraw_reproduces_the_simulated_pad_from_its_true_forces(cube):
    from graspstate.sim.sensors import REDRAW_HISTORY_FRAMES, PadRedraw
    from graspstate.sim.trial import TrialConfig, run_trial

    config = TrialConfig(**_spreadless())
    result = run_trial(cube, 0.0, 12.0, seed=5, image_size=8, config=config)
    rec = result.recording
    forces, times = rec.extras["tactile_forces"], rec.tactile_times
    redraw = PadRedraw(model=config.sensor_model(), jpeg_quality=None)
    again = redraw.render(forces, times, np.random.default_rng(0))
    assert again.shape == rec.tactile.shape and again.dtype == np.uint8
    # once the elastomer's lag has forgotten the unrecorded frames before the recording, the
    # redraw is the simulator's own reading (float32 storage of the forces: at most one level)
    h = REDRAW_HISTORY_FRAMES
    diff = np.abs(again[h:].astype(int) - rec.tactile[h:].astype(int))
    assert rec.tactile[h:].max() > 50 and diff.max() <= 1


def test_pad_redraw_draws_a_new_pad_per_rng_and_repeats_with_the_same_seed(cube):
    from graspstate.sim.sensors import PadRedraw
    from graspstate.sim.trial import run_trial

    rec = run_trial(cube, 0.0, 12.0, seed=5, image_size=8).recording
    forces, times = rec.extras["tactile_forces"], rec.tactile_times
    redraw = PadRedraw()  # the fitted pad: gains, ratios, dead channels, noise and the 4:2:0 JPEG
    a, b = (redraw.render(forces, times, np.random.default_rng(s)) for s in (1, 2))
    np.testing.assert_array_equal(a, redraw.render(forces, times, np.random.default_rng(1)))
    # another draw: the per-taxel pattern of the loaded pad changes, not only the noise
    loaded = slice(len(a) // 2, None)
    pattern = [x[loaded].astype(float).mean(axis=0)[..., 0].ravel() for x in (a, b)]
    assert np.corrcoef(*pattern)[0, 1] < 0.9
    with pytest.raises(ValueError, match=r"forces \[n, 4, 4, 3\]"):
        redraw.render(forces[:, :2], times, np.random.default_rng(0))
    with pytest.raises(ValueError, match="share"):
        PadRedraw(share=1.5)


def test_pad_redraw_for_a_dataset_uses_its_manifest_sensor_model(tmp_path):
    from graspstate.data.layout import DataFormatError
    from graspstate.sim.sensors import PadRedraw, TactileSensorModel

    with pytest.raises(DataFormatError, match="manifest.json.*graspstate simulate"):
        PadRedraw.for_dataset(tmp_path, 0.5)
    settings = {"trial_config": {"tactile_noise_x": 0.0, "tactile_full_x": 123.0, "tactile_hz": 66.0}}
    (tmp_path / "manifest.json").write_text(json.dumps({"settings": settings, "cases": []}))
    redraw = PadRedraw.for_dataset(tmp_path, 0.5)
    assert redraw.share == 0.5 and redraw.model.full_x == 123.0 and redraw.model.noise_x == 0.0
    assert redraw.model.full_y == TactileSensorModel.fitted().full_y  # fields the manifest does not name: the fit's


def test_pad_redraw_keeps_only_the_frames_asked_for(cube):
    from graspstate.sim.sensors import PadRedraw
    from graspstate.sim.trial import run_trial

    rec = run_trial(cube, 0.0, 12.0, seed=5, image_size=8).recording
    forces, times = rec.extras["tactile_forces"][:30], rec.tactile_times[:30]
    keep = np.arange(18, 28)
    full = PadRedraw().render(forces, times, np.random.default_rng(4))
    np.testing.assert_array_equal(PadRedraw().render(forces, times, np.random.default_rng(4), keep=keep), full[keep])
