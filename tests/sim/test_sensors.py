import ctypes.util
import os
import subprocess
import sys

import numpy as np
import pytest

from graspstate.sim.sensors import (
    TACTILE_NORMAL_FULL_SCALE_N, TACTILE_SHEAR_FULL_SCALE_N, image_to_tactile, tactile_to_image,
)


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
