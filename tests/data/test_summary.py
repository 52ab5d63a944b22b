"""`graspstate info`: objects, cases per label, frames per case, measured rates."""

from __future__ import annotations

import shutil

from graspstate.cli import main
from graspstate.data.summary import summarize
from tests.factories import write_tiny_dataset


def test_table_rows_and_totals(tmp_path, capsys):
    root = write_tiny_dataset(tmp_path / "ds", objects=("a", "b"), cases_per_label=2, n_visual=8, image_size=8)
    write_tiny_dataset(root, objects=("c",), cases_per_label=1, n_visual=10, image_size=8, seed=1)
    shutil.rmtree(sorted((root / "c").iterdir())[0])  # c: its appropriate case removed
    rows = {r.object: r for r in summarize(root)}
    assert rows["a"].cases_per_label == (2, 2, 2) and rows["c"].cases_per_label == (1, 0, 1)
    assert set(rows["a"].visual_frames) == {8} and set(rows["c"].tactile_frames) == {20}
    assert all(28 < hz < 32 for hz in rows["b"].visual_hz) and all(58 < hz < 62 for hz in rows["b"].tactile_hz)
    assert main(["info", str(root)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].endswith("3 object(s)")
    header = out[1].split()
    assert header[:5] == ["object", "cases", "sliding", "appropriate", "excessive"]
    total = next(ln for ln in out if ln.startswith("TOTAL")).split()
    assert total[1:5] == ["14", "5", "4", "5"] and total[5] == "8-10"


def test_broken_cases_are_counted_and_empty_root_fails(tmp_path, capsys):
    root = write_tiny_dataset(tmp_path / "ds", objects=("a",), cases_per_label=1, n_visual=6, image_size=8)
    (sorted((root / "a").iterdir())[0] / "visual" / "2.jpg").unlink()
    assert main(["info", str(root)]) == 0
    out = capsys.readouterr().out
    assert "graspstate validate" in out and next(ln for ln in out.splitlines() if ln.startswith("a ")).split()[-1] == "1"
    (tmp_path / "empty").mkdir()
    assert main(["info", str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"graspstate info: error: {tmp_path / 'empty'}: no object folders") and err.count("\n") == 1
    assert main(["info", str(tmp_path / "missing")]) == 2
    assert capsys.readouterr().err == (f"graspstate info: error: {tmp_path / 'missing'}: dataset root does not "
                                       "exist or is not a folder\n")
