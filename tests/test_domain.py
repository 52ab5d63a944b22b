"""The shared vocabulary: grasp states, the tactile pixel encoding, the gripper's limits."""

from __future__ import annotations

import numpy as np
import pytest

from graspstate.domain import (
    LABELS, TACTILE_FULL_SCALE_N, GraspState, GripperLimits, pixels_to_tactile, tactile_to_pixels,
)


def test_grasp_states_are_the_case_name_labels():
    assert [int(s) for s in GraspState] == [0, 1, 2]
    assert LABELS == ("sliding", "appropriate", "excessive")
    assert f"{GraspState.EXCESSIVE}" == "2"  # formats as the number the GSA case names use


def test_tactile_encoding_centres_shear_and_starts_normal_at_zero():
    zero = tactile_to_pixels(np.zeros((4, 4, 3)))
    assert zero.dtype == np.uint8 and (zero[..., :2] == 128).all() and (zero[..., 2] == 0).all()
    full = tactile_to_pixels(np.array(TACTILE_FULL_SCALE_N) * [1, -1, 1])
    assert full.tolist() == [255, 1, 255]
    assert tactile_to_pixels([1e3, -1e3, -5.0]).tolist() == [255, 0, 0]  # clipped, not wrapped


def test_tactile_encoding_round_trips_within_half_a_pixel_at_any_full_scale():
    rng = np.random.default_rng(0)
    scale = (8.0 * 127, 8.0 * 127, 16.0 * 255)  # XELA counts at 8 / 8 / 16 counts per pixel step
    values = rng.uniform(-0.9, 0.9, (50, 3)) * scale * [1, 1, 0] + rng.uniform(0, 0.9, (50, 3)) * scale * [0, 0, 1]
    back = pixels_to_tactile(tactile_to_pixels(values, scale), scale)
    step = np.asarray(scale) / [127, 127, 255]
    assert np.all(np.abs(back - values) <= 0.5 * step + 1e-6)


def test_gripper_limits_clamp_and_quantise():
    limits = GripperLimits(force_quantum_n=2.0)
    assert limits.clamp(200.0, 41.0) == (limits.clamp(110.0, 40.0))
    assert limits.clamp(-1.0, 5.0).force_n == 6.0  # half up to the 2 N step
    with pytest.raises(ValueError, match="finite"):
        limits.clamp(float("nan"), 5.0)
