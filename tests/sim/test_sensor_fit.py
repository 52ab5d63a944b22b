"""The sensor fit (``graspstate fit-sensor``) and the sim-vs-real comparison (``graspstate compare``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from graspstate.data.layout import CSV_DIR, CaseName, DataFormatError, write_tactile_csv
from graspstate.sim.compare import run_compare
from graspstate.sim.sensor_fit import FIT_PATH, fit_sensor, load_fit, write_fit, _log_ratio_sd


def _synthetic_tree(root: Path, half_force: float, noise: float, objects=("aa", "bb"), seed: int = 0) -> Path:
    """CSV cases whose x level follows A F / (F + half_force) with a per-object A, plus white noise."""
    rng = np.random.default_rng(seed)
    for o, obj in enumerate(objects):
        amp = 180.0 + 40.0 * o
        for label, force in ((0, 3), (1, 3), (1, 6), (2, 20), (2, 40)):
            name = CaseName(10.0 + force / 10 + label, force, label)
            rows = 95
            times = 1.56e12 + np.cumsum(rng.normal(15.0, 0.6, rows))
            level = amp * (force / (force + half_force) if label else 0.2)
            x = level * rng.uniform(0.7, 1.2, (4, 4)) + rng.normal(0, noise, (rows, 4, 4))
            frames = np.zeros((rows, 4, 4, 3))
            frames[..., 0] = x
            frames[..., 1] = 0.3 * x
            frames[..., 2] = 0.25 * x
            write_tactile_csv(root / obj / str(name) / CSV_DIR / f"{name}.csv", obj, name, times,
                              np.clip(np.rint(frames), 0, 255).astype(np.uint8))
    return root


def test_fit_recovers_the_clock_noise_and_response_of_a_known_pad(tmp_path):
    fit = fit_sensor(_synthetic_tree(tmp_path / "real", half_force=2.0, noise=3.0))
    assert fit["encoding"]["normal_axis"] == "x"
    assert abs(fit["clock"]["step_ms_mean"] - 15.0) < 0.3 and fit["clock"]["rows_min"] == 95
    assert abs(fit["sensor"]["noise_counts"][0] - 3.0) < 0.6
    assert 1.2 < fit["sensor"]["response_half_force_n"][0] < 3.2
    assert fit["sensor"]["object_gain_log_sd"] > 0.05  # the two objects' levels differ
    again = load_fit(write_fit(fit, tmp_path / "params.yaml"))
    assert again["sensor"] == fit["sensor"]


def test_fit_of_the_real_recordings_matches_the_shipped_file(real_tactile_root):
    shipped = load_fit(FIT_PATH)
    real_3obj = real_tactile_root.parent / "gsa-tactile-raw-3obj"
    if not real_3obj.is_dir():
        pytest.skip(f"{real_3obj} not found")
    fit = fit_sensor(real_3obj)
    assert fit["sensor"] == shipped["sensor"] and fit["clock"] == shipped["clock"]
    assert fit["encoding"]["normal_axis"] == "x" and 60 < fit["clock"]["tactile_hz"] < 72


def test_fit_errors_name_the_root_and_the_file(tmp_path):
    with pytest.raises(DataFormatError, match="no raw-tactile CSVs"):
        fit_sensor(tmp_path)
    bad = tmp_path / "params.yaml"
    bad.write_text("just: text\n")
    with pytest.raises(ValueError, match=r"params\.yaml.*not a sensor fit"):
        load_fit(bad)


def test_compare_writes_markdown_json_and_png(tmp_path):
    sim = _synthetic_tree(tmp_path / "sim", half_force=1.0, noise=2.0, objects=("cc",), seed=1)
    real = _synthetic_tree(tmp_path / "real", half_force=2.0, noise=3.0, seed=2)
    result = run_compare(sim, real, tmp_path / "out")
    for name in ("compare.md", "compare.json", "compare_timecourse.png"):
        assert (tmp_path / "out" / name).stat().st_size > 100
    data = json.loads((tmp_path / "out" / "compare.json").read_text())
    assert data["means_total"] == 9 and 0 <= data["summary_distance"] < 1
    row = next(r for r in data["rows"] if r["label"] == "excessive" and r["statistic"] == "mean_x")
    assert row["real_min"] <= row["real"] <= row["real_max"] and row["inside"] is (
        row["real_min"] - 0.25 * (row["real_max"] - row["real_min"]) <= row["sim"]
        <= row["real_max"] + 0.25 * (row["real_max"] - row["real_min"]))
    assert "| excessive | mean_x |" in (tmp_path / "out" / "compare.md").read_text()
    assert result["trends_total"] == 3


def test_clipped_mean_is_the_mean_of_a_spread_level_after_the_clip():
    from graspstate.sim.sensor_fit import clipped_mean

    assert np.allclose(clipped_mean(np.array([10.0, 100.0]), 0.0), [10.0, 100.0])
    assert np.isclose(clipped_mean(np.array(1000.0), 0.5), 255.0, rtol=0.02)  # far above full scale
    rng = np.random.default_rng(0)
    g = np.exp(rng.normal(-0.8**2 / 2, 0.8, 400_000))
    for level in (50.0, 150.0, 250.0):
        assert np.isclose(clipped_mean(np.array(level), 0.8), np.minimum(level * g, 255).mean(), rtol=0.01)


def test_between_object_ratio_spread_is_the_log_sd_of_each_objects_amplitude_ratio():
    # y/x of 1 on one object and 2 on the other: log-sd (sample) log(2)/sqrt(2); order-free
    assert abs(_log_ratio_sd({"a": 100.0, "b": 200.0}, {"b": 100.0, "a": 100.0}) - np.log(2) / np.sqrt(2)) < 1e-12
    assert _log_ratio_sd({"a": 50.0, "b": 100.0}, {"a": 100.0, "b": 200.0}) == 0.0  # y follows x
    assert _log_ratio_sd({"a": 50.0}, {"a": 100.0}) == 0.0  # one object: no spread to measure
