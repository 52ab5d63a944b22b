import ctypes.util
import os
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from graspstate.domain import TACTILE_NORMAL_FULL_SCALE_N, TACTILE_SHEAR_FULL_SCALE_N
from graspstate.sim.sensors import TactileSensorModel, _SensorInstance, image_to_tactile, tactile_to_image
from graspstate.sim.trial import TrialConfig


def test_tactile_scaling_is_fixed_and_invertible():
    zero = tactile_to_image(np.zeros((4, 4, 3)))
    assert zero[..., 0].tolist() == [[128] * 4] * 4 and zero[..., 2].max() == 0
    full = tactile_to_image(np.full((4, 4, 3), [TACTILE_SHEAR_FULL_SCALE_N, -TACTILE_SHEAR_FULL_SCALE_N,
                                                TACTILE_NORMAL_FULL_SCALE_N]))
    assert full[0, 0].tolist() == [255, 1, 255]
    rng = np.random.default_rng(0)
    f = rng.uniform([-0.9, -0.9, 0], [0.9, 0.9, 5.5], (10, 4, 4, 3))
    back = image_to_tactile(tactile_to_image(f))
    step = np.array([TACTILE_SHEAR_FULL_SCALE_N / 127, TACTILE_SHEAR_FULL_SCALE_N / 127, TACTILE_NORMAL_FULL_SCALE_N / 255])
    assert np.all(np.abs(back - f) <= step / 2 + 1e-6)
    assert tactile_to_image(np.full((4, 4, 3), 1e3)).max() == 255  # clipped, not wrapped


def _load(normal: float = 1.0) -> np.ndarray:
    f = np.zeros((4, 4, 3))
    f[..., 0], f[..., 1], f[..., 2] = 0.1, -0.1, normal
    return f


def test_ideal_sensor_reports_the_true_forces():
    sensor = _SensorInstance(TactileSensorModel.ideal(), np.random.default_rng(0))
    f = _load(3.7)
    np.testing.assert_array_equal(sensor.apply(f, 1.0), f)
    assert not sensor.idle(1.0).any()


def test_realistic_sensor_gains_offsets_drift_noise_and_saturation():
    model = TactileSensorModel(noise_n=0.0, offset_n=0.05, gain_spread=0.25, drift_n_per_s=0.03, crosstalk=0.0,
                               saturation_n=2.0, shear_saturation_n=0.6, dead_channel_prob=0.0, stuck_channel_prob=0.0)
    sensor = _SensorInstance(model, np.random.default_rng(1))
    out = sensor.apply(_load(1.0), 0.5)
    gain = (out - sensor.idle(0.5))[..., 2]  # per-taxel sensitivity, fixed for the trial
    assert 0.75 - 1e-9 <= gain.min() and gain.max() <= 1.25 + 1e-9 and gain.std() > 0.05
    assert np.abs(sensor.idle(0.0)).max() > 0 and not np.allclose(sensor.idle(0.0), sensor.idle(2.0))
    assert sensor.apply(_load(50.0), 0.5)[..., 2].max() == 2.0  # saturates instead of growing
    assert np.abs(sensor.apply(np.broadcast_to([5.0, -5.0, 0.0], (4, 4, 3)).copy(), 0.5)[..., :2]).max() == 0.6
    noisy = _SensorInstance(replace(TactileSensorModel.ideal(), noise_n=0.05), np.random.default_rng(2))
    samples = np.stack([noisy.apply(_load(1.0), 0.0) for _ in range(200)]) - _load(1.0)
    assert abs(samples.std() - 0.05) < 0.005 and abs(samples.mean()) < 0.005


def test_crosstalk_spreads_a_point_load_to_its_neighbours():
    model = replace(TactileSensorModel.ideal(), crosstalk=0.1)
    f = np.zeros((4, 4, 3))
    f[1, 1, 2] = 1.0
    out = _SensorInstance(model, np.random.default_rng(0)).apply(f, 0.0)[..., 2]
    assert out[1, 1] == 1.0 and out[0, 1] == out[2, 1] == out[1, 0] == out[1, 2] == pytest.approx(0.1)
    assert out[0, 0] == 0.0 and out[3, 3] == 0.0


def test_dead_and_stuck_channels_are_fixed_per_trial():
    model = TactileSensorModel(dead_channel_prob=0.3, stuck_channel_prob=0.3)
    sensor = _SensorInstance(model, np.random.default_rng(4))
    assert sensor.dead.any() and sensor.stuck.any() and not (sensor.dead & sensor.stuck).any()
    for load in (0.0, 1.0, 40.0):
        out = sensor.apply(_load(load), 0.3)
        assert np.all(out[sensor.dead] == 0.0)
        assert np.all(tactile_to_image(out)[sensor.stuck] == 255)  # pinned at full scale, like the real data


def test_sensor_model_is_validated_and_set_through_the_trial_config():
    with pytest.raises(ValueError, match="gain_spread"):
        TactileSensorModel(gain_spread=1.5)
    with pytest.raises(ValueError, match="noise_n"):
        TactileSensorModel(noise_n=-0.1)
    with pytest.raises(ValueError, match="TrialConfig.*dead_channel_prob"):
        TrialConfig(tactile_dead_channel_prob=0.6, tactile_stuck_channel_prob=0.6)
    assert TrialConfig().sensor_model() == TactileSensorModel()
    cfg = TrialConfig(tactile_noise_n=0.2, tactile_saturation_n=0.0)
    assert cfg.sensor_model().noise_n == 0.2 and cfg.sensor_model().saturation_n == 0.0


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
