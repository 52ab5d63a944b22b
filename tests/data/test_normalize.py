"""Per-channel statistics: exact values on known data, validation, JSON round trip."""

from __future__ import annotations

import numpy as np
import pytest

from graspstate.data.normalize import MIN_STD, ChannelStats, compute_stats


def test_statistics_match_numpy_per_channel():
    rng = np.random.default_rng(0)
    cases = [(rng.integers(0, 256, (3, 4, 6, 6), dtype=np.uint8), rng.integers(0, 256, (3, 9, 4, 4), dtype=np.uint8))
             for _ in range(3)]
    stats = compute_stats(cases)
    visual = np.concatenate([v.reshape(3, -1) for v, _ in cases], axis=1) / 255.0
    tactile = np.concatenate([t.reshape(3, -1) for _, t in cases], axis=1) / 255.0
    assert np.allclose(stats.visual_mean, visual.mean(1)) and np.allclose(stats.visual_std, visual.std(1))
    assert np.allclose(stats.tactile_mean, tactile.mean(1)) and np.allclose(stats.tactile_std, tactile.std(1))


def test_constant_channel_gets_a_floor_not_zero():
    tactile = np.zeros((3, 5, 4, 4), np.uint8)
    tactile[0] = 200  # x constant, y and z constant zero
    stats = compute_stats([(np.full((3, 2, 2, 2), 7, np.uint8), tactile)])
    assert stats.tactile_std == (MIN_STD,) * 3 and np.isclose(stats.tactile_mean[0], 200 / 255)


def test_affine_normalises_uint8():
    stats = ChannelStats((0.5, 0.25, 0.0), (0.5, 0.25, 1.0), (0, 0, 0), (1, 1, 1))
    scale, bias = stats.affine("visual")
    x = np.array([255.0, 255.0, 0.0])
    assert np.allclose(x * scale + bias, [(1 - 0.5) / 0.5, (1 - 0.25) / 0.25, 0.0])
    with pytest.raises(ValueError, match="modality"):
        stats.affine("audio")


def test_validation_and_json_round_trip(tmp_path):
    with pytest.raises(ValueError, match="visual_std must be > 0"):
        ChannelStats((0, 0, 0), (1, 0, 1), (0, 0, 0), (1, 1, 1))
    with pytest.raises(ValueError, match="tactile_mean must be 3 finite numbers"):
        ChannelStats((0, 0, 0), (1, 1, 1), (0, 0), (1, 1, 1))
    stats = ChannelStats((0.1, 0.2, 0.3), (0.4, 0.5, 0.6), (0.7, 0.8, 0.9), (0.2, 0.3, 0.4))
    assert ChannelStats.load(stats.save(tmp_path / "stats.json")) == stats
    (tmp_path / "s.json").write_text('{"visual_mean": [0, 0, 0]}')
    with pytest.raises(ValueError, match="s.json: missing field"):
        ChannelStats.load(tmp_path / "s.json")
    with pytest.raises(ValueError, match="no tactile frames"):
        compute_stats([])
    tactile_only = compute_stats([(np.zeros((3, 0, 0, 0), np.uint8), np.full((3, 2, 4, 4), 51, np.uint8))])
    assert tactile_only.visual_mean == (0.0, 0.0, 0.0) and tactile_only.tactile_mean[0] == pytest.approx(0.2)
    window = ChannelStats(*[(0.1, 0.1, 0.1)] * 4, tactile_norm="window")
    assert ChannelStats.load(window.save(tmp_path / "w.json")).tactile_norm == "window"
    frames = np.full((3, 2, 4, 4), 100, np.uint8)
    np.testing.assert_allclose(window.tactile_window(frames), 1 / (1 + 0.02 * 255 / 100), rtol=1e-5)
    with pytest.raises(ValueError, match="tactile_norm"):
        ChannelStats(*[(0.1, 0.1, 0.1)] * 4, tactile_norm="object")
