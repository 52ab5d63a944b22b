"""Before the first epoch: every split decoded, dropped windows reported; resume finds the same data."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from graspstate.cli import main
from graspstate.data import layout
from graspstate.training.config import TrainConfig
from graspstate.training.data_setup import build_run_data


@pytest.fixture
def data(tiny_root, tmp_path):
    root = tmp_path / "data"
    shutil.copytree(tiny_root, root)
    return root


def _cases(root, obj):
    return sorted(p for p in (root / obj).iterdir() if p.is_dir())


def _train(root, out, *extra):
    return main(["train", "--data", str(root), "--model", "compact_c3d", "--out", str(out), "--epochs", "1",
                 "--batch-size", "4", "--image-size", "16", "--device", "cpu", "--no-progress", *extra])


@pytest.mark.parametrize("cached", [False, True], ids=["jpg", "cache"])
def test_a_corrupt_jpg_in_a_test_object_fails_before_the_first_epoch(data, tmp_path, capsys, cached):
    bad = _cases(data, "songsu")[1] / "visual" / "3.jpg"  # songsu is a test object of the default split
    bad.write_bytes(bad.read_bytes()[:-80])  # truncated: the header still reads
    extra = ["--cache-dir", str(tmp_path / "cache")] if cached else []
    run = tmp_path / "run"
    assert _train(data, run, *extra) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"graspstate train: error: {bad}: unreadable image") and err.count("\n") == 1
    assert not (run / "checkpoints").exists() and not (run / "metrics.jsonl").exists()


def test_windows_dropped_by_each_alignment_rule_are_reported(data, capsys):
    seconds = _cases(data, "appbox")[0] / "tactile" / layout.TACTILE_TIMES  # a tactile clock in seconds
    np.save(seconds, np.load(seconds) / 1000.0)
    gap = _cases(data, "appbox")[1] / "tactile" / layout.TACTILE_TIMES  # a 10 s tactile gap mid-case
    t = np.load(gap)
    t[len(t) // 2:] += 10_000.0
    np.save(gap, t)
    short = _cases(data, "baisui")[0]  # a case with one camera frame
    for p in (short / "visual").glob("*.jpg"):
        if p.stem != "0":
            p.unlink()
    np.save(short / "visual" / layout.VISUAL_TIMES, np.load(short / "visual" / layout.VISUAL_TIMES)[:1])
    config = TrainConfig(model="compact_c3d", data=str(data), image_size=16, length=5, test_objects=["songsu"],
                         val_count=1)
    build_run_data(config, progress=False)
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.startswith("train split"))
    # all 7 windows of the seconds case, and the one window inside the 10 s gap
    assert "8 window(s) with no tactile frame in their time span" in line
    assert "4 window(s) with fewer tactile frames than the 2m a window needs" in line  # around the gap
    assert f"1 case(s) too short for one window (fewer camera frames than m*s + 1 after the start offset; " \
           f"e.g. baisui/{short.name})" in line


def test_resume_refuses_another_dataset_but_not_a_moved_one(data, tmp_path, capsys):
    run = tmp_path / "run"
    assert _train(data, run, "--checkpoint-every-steps", "1") == 0
    moved = tmp_path / "moved"
    shutil.copytree(data, moved)
    other = tmp_path / "other"
    shutil.copytree(data, other)
    shutil.rmtree(_cases(other, "appbox")[0])
    capsys.readouterr()
    assert _train(other, run, "--resume", "--epochs", "2") == 2
    err = capsys.readouterr().err
    assert err.startswith("graspstate train: error: ") and err.count("\n") == 1  # "rank 0: " may come first
    assert f"{run / 'checkpoints' / 'last.pt'}: resumed with a different dataset" in err
    assert _train(moved, run, "--resume", "--epochs", "2") == 0


def test_result_json_is_written_last_so_an_interrupted_final_test_is_redone(tiny_config, tmp_path, monkeypatch):
    from graspstate.training import loop
    from graspstate.training.api import train

    def killed(*args, **kwargs):
        raise KeyboardInterrupt  # as if the process died while writing the confusion PNG

    monkeypatch.setattr(loop, "plot_confusion", killed)
    with pytest.raises(KeyboardInterrupt):
        train(tiny_config.replace(epochs=1), tmp_path / "run", progress=False)
    assert (tmp_path / "run" / "best").is_dir() and not (tmp_path / "run" / "result.json").exists()
