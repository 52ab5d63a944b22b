"""Tactile-only datasets: raw-tactile CSV trees without a camera stream (issue 10)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from graspstate.data.dataset import GSAWindowDataset
from graspstate.data.layout import (
    CSV_DIR, CaseName, DataFormatError, read_tactile_csv, write_tactile_csv,
)
from graspstate.data.windows import WindowSpec, case_windows, tactile_clock
from tests.factories import write_tiny_dataset


def write_csv_tree(root: Path, objects=("obj_a", "obj_b", "obj_c"), rows: int = 60, seed: int = 0) -> Path:
    """Synthetic raw-tactile CSV cases (two per label per object) whose x level is the label."""
    rng = np.random.default_rng(seed)
    for obj in objects:
        for label in range(3):
            for k in range(2):
                name = CaseName(10.0 + k + 0.1 * label, 3 + label, label)
                times = 1.56e12 + np.cumsum(rng.uniform(12, 18, rows))
                frames = np.zeros((rows, 4, 4, 3), np.uint8)
                frames[..., 0] = 40 + 80 * label + rng.integers(0, 5, (rows, 4, 4))
                frames[..., 1] = 10 * label
                write_tactile_csv(root / obj / str(name) / CSV_DIR / f"{name}.csv", obj, name, times, frames)
    return root


def test_tactile_clock_puts_2m_tactile_frames_in_every_window():
    tt = 1000.0 + np.cumsum(np.random.default_rng(1).uniform(11, 18, 41))
    vt = tactile_clock(tt)
    assert len(vt) == 21 and np.all(np.diff(vt) > 0)
    found = case_windows(vt, tt, WindowSpec(5, 1))
    assert len(found) == 16 and found.skipped == 0
    np.testing.assert_array_equal(found.tactile[0], np.arange(10))
    np.testing.assert_array_equal(found.tactile[3], np.arange(6, 16))  # windows step by two frames
    spaced = case_windows(vt, tt, WindowSpec(3, 2, "frame-step"))
    np.testing.assert_array_equal(spaced.tactile[0], np.arange(0, 12, 2))  # every 2nd of 2ms frames
    stepped = case_windows(vt, tt, WindowSpec(3, 2))  # window-step: consecutive frames, every 2nd start
    np.testing.assert_array_equal(stepped.tactile[1], np.arange(4, 10))


def test_real_csv_tree_loads_as_a_tactile_only_dataset(real_tactile_root):
    ds = GSAWindowDataset(real_tactile_root, spec=WindowSpec(5, 1), progress=False)
    assert ds.tactile_only and ds.report.cases == 6 and ds.report.skipped_windows == 0
    n = len(read_tactile_csv(next(real_tactile_root.glob("appbox/10.3_3_1/tactile_raw/*.csv"))).times)
    first = ds.case_keys.index("appbox/10.3_3_1")
    assert (ds.window_case == first).sum() == (n - 10) // 2 + 1  # 10 tactile frames, stepping by two
    visual, tactile, label = ds[0]
    assert visual.shape == (3, 5, 0, 0) and tactile.shape == (3, 10, 4, 4) and label in (0, 1, 2)
    stats = ds.compute_stats()
    assert stats.visual_mean == (0.0, 0.0, 0.0) and stats.tactile_mean[0] > stats.tactile_mean[1]


def test_a_tree_mixing_camera_and_csv_only_cases_is_refused(tmp_path):
    write_tiny_dataset(tmp_path / "mixed", objects=("cam_obj",), cases_per_label=1)
    write_csv_tree(tmp_path / "mixed", objects=("csv_obj",))
    with pytest.raises(DataFormatError, match=r"mixes camera cases .* CSV-only cases"):
        GSAWindowDataset(tmp_path / "mixed", progress=False)


def test_a_csv_missing_an_axis_column_is_named(tmp_path):
    root = write_csv_tree(tmp_path / "csv", objects=("obj_a",))
    path = next(root.glob("obj_a/*/tactile_raw/*.csv"))
    lines = path.read_text().splitlines()
    cols = lines[0].split(",")
    drop = cols.index("z_t07")
    path.write_text("\n".join(",".join(v for i, v in enumerate(ln.split(",")) if i != drop) for ln in lines) + "\n")
    with pytest.raises(DataFormatError, match=r"\.csv.*missing column.*z_t07"):
        GSAWindowDataset(root, progress=False)
