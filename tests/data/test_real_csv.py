"""The six real appbox XELA recordings (raw-tactile CSV variant) from ../shared."""

from __future__ import annotations

import numpy as np
import pytest

from graspstate.cli import main
from graspstate.data.layout import CaseName, case_csv_path, read_tactile_csv
from graspstate.data.summary import summarize

ROWS = {"49.1_3_0": 101, "49.2_3_0": 92, "10.3_3_1": 92, "10.4_3_1": 100, "20.9_40_2": 98, "21.9_38_2": 98}


@pytest.fixture(scope="module")
def real(real_tactile_root):
    return {name: read_tactile_csv(case_csv_path(real_tactile_root / "appbox" / name)) for name in ROWS}


def test_row_counts_and_names(real):
    for name, csv in real.items():
        assert len(csv.times) == ROWS[name] and csv.values.shape == (ROWS[name], 4, 4, 3)
        assert csv.object == "appbox" and csv.case == CaseName.parse(name)


def test_real_rate_is_about_66_hz(real):
    for csv in real.values():
        steps = np.diff(csv.times)  # epoch milliseconds despite the column name time_sec
        assert csv.times[0] > 1.5e12
        assert 12 <= steps.min() and steps.max() <= 18.5
        assert 64 < 1000 / steps.mean() < 68


def test_values_are_pixels_over_255(real):
    for csv in real.values():
        v = csv.values.astype(np.float64)
        assert v.min() >= 0 and v.max() <= 1
        assert np.allclose(v * 255, np.rint(v * 255), atol=1e-4)  # steps of 1/255
        assert np.array_equal(csv.frames_uint8().astype(np.float64) / 255, np.rint(v * 255) / 255)


def test_taxel_order_matches_known_features(real):
    # columns are numbered row by row: x_t14, x_t15 = row 3, columns 2 and 3
    for name in ("20.9_40_2", "21.9_38_2"):  # excessive: these two x taxels saturate in every row
        assert np.all(real[name].values[:, 3, 2:4, 0] == 1.0)
    for csv in real.values():  # y_t04..y_t06 (row 1, columns 0-2) are zero throughout
        assert np.all(csv.values[:, 1, 0:3, 1] == 0)


def test_info_reports_measured_rate(real_tactile_root, capsys):
    (row,) = summarize(real_tactile_root)
    assert row.object == "appbox" and row.cases_per_label == (2, 2, 2)
    assert sorted(row.tactile_frames) == sorted(ROWS.values()) and row.visual_frames == []
    assert all(64 < hz < 68 for hz in row.tactile_hz) and row.tactile_sources == {"csv"}
    assert main(["info", str(real_tactile_root)]) == 0
    out = capsys.readouterr().out
    assert "appbox" in out and "92-101" in out and "65.9-66.0" in out
    assert main(["validate", str(real_tactile_root)]) == 0
