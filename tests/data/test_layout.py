"""Round trips through the writer and the reader, case names, atomic writes, the factory."""

from __future__ import annotations

import numpy as np
import pytest

from graspstate.data import layout
from graspstate.data.layout import CaseName, CaseRecording, DataFormatError, list_cases, read_case, write_case
from graspstate.data.windows import WindowSpec, case_windows
from tests.factories import DEFAULT_OBJECTS, make_recording, write_tiny_dataset


def test_case_name_parse_and_format():
    assert CaseName.parse("10.3_3_1") == CaseName(10.3, 3, 1)
    assert str(CaseName(11.0, 3, 0)) == "11_3_0" and str(CaseName(32.05, 40, 2)) == "32.05_40_2"
    with pytest.raises(DataFormatError, match="malformed case name"):
        CaseName.parse("10.3-3-1")
    with pytest.raises(DataFormatError, match="unknown label 3"):
        CaseName.parse("10.3_3_3")


def test_round_trip_preserves_frames_times_and_extras(tmp_path):
    rec = make_recording(label=2, n_visual=6, image_size=16, seed=1)
    rec.extras["state_per_visual_frame"] = np.arange(6, dtype=np.int64)
    path = write_case(tmp_path, "obj", "20.9_38_2", rec)
    back = read_case(path)
    assert back.visual.shape == rec.visual.shape and back.tactile.shape == rec.tactile.shape
    # JPG is lossy: frames come back close, time stamps and extras exactly
    assert np.abs(back.visual.astype(int) - rec.visual).mean() < 8
    assert np.abs(back.tactile.astype(int) - rec.tactile).mean() < 8
    assert np.array_equal(back.visual_times, rec.visual_times)
    assert np.array_equal(back.tactile_times, rec.tactile_times)
    assert np.array_equal(back.extras["state_per_visual_frame"], np.arange(6))
    assert not back.nominal_times
    with pytest.raises(FileExistsError):
        write_case(tmp_path, "obj", "20.9_38_2", rec)
    write_case(tmp_path, "obj", "20.9_38_2", rec, overwrite=True)
    assert [r.key for r in list_cases(tmp_path)] == ["obj/20.9_38_2"]


def test_killed_writer_leaves_no_case(tmp_path, monkeypatch):
    rec = make_recording(label=0, n_visual=4, image_size=8)
    calls = {"n": 0}
    real = layout.write_image

    def dying(path, frame, quality=95):
        calls["n"] += 1
        if calls["n"] == 3:
            raise KeyboardInterrupt
        real(path, frame, quality)

    monkeypatch.setattr(layout, "write_image", dying)
    with pytest.raises(KeyboardInterrupt):
        write_case(tmp_path, "obj", "49.1_3_0", rec)
    assert not (tmp_path / "obj" / "49.1_3_0").exists()
    assert list_cases(tmp_path) == []


def test_missing_time_lists_use_nominal_rates(tmp_path):
    rec = make_recording(label=1, n_visual=12, image_size=8)
    path = write_case(tmp_path, "obj", "10.3_10_1", rec)
    (path / "visual" / layout.VISUAL_TIMES).unlink()
    (path / "tactile" / layout.TACTILE_TIMES).unlink()
    back = read_case(path)
    assert back.nominal_times
    assert np.allclose(np.diff(back.visual_times), 1000 / 30) and np.allclose(np.diff(back.tactile_times), 1000 / 60)
    # nominal tactile stamps sit between camera stamps, so every window is complete
    found = case_windows(back.visual_times, back.tactile_times, WindowSpec(5, 1))
    assert len(found) == 7 and found.skipped == 0


def test_tiny_dataset_factory(tmp_path):
    root = write_tiny_dataset(tmp_path / "ds", objects=("a", "b"), cases_per_label=2, n_visual=12, image_size=32)
    refs = list_cases(root)
    assert len(refs) == 2 * 3 * 2
    assert sorted({r.label for r in refs}) == [0, 1, 2]
    rec = read_case(refs[0].path)
    assert rec.visual.shape == (12, 32, 32, 3) and rec.tactile.shape == (24, 4, 4, 3)
    assert rec.visual_times[0] > 1.5e12  # epoch milliseconds
    assert 30 < np.diff(rec.visual_times).mean() < 37 and 15 < np.diff(rec.tactile_times).mean() < 18
    found = case_windows(rec.visual_times, rec.tactile_times, WindowSpec(5, 1))
    assert len(found) == 7 and found.skipped == 0
    # the label signal: brightness and tactile z grow with the label
    means = {r.label: read_case(r.path) for r in refs if r.object == "a"}
    assert means[0].visual.mean() < means[1].visual.mean() < means[2].visual.mean()
    assert means[0].tactile[..., 2].mean() < means[1].tactile[..., 2].mean() < means[2].tactile[..., 2].mean()
    assert set(DEFAULT_OBJECTS) >= {"cesbon", "nongf1", "songsu"}


def test_recording_shape_checks():
    good = make_recording(label=0, n_visual=3, image_size=8)
    with pytest.raises(ValueError, match=r"\[N, 4, 4, 3\]"):
        CaseRecording(good.visual, good.visual_times, good.tactile[:, :3], good.tactile_times)
    with pytest.raises(ValueError, match="visual time stamps"):
        CaseRecording(good.visual, good.visual_times[:2], good.tactile, good.tactile_times)


def test_tactile_jpg_subsamples_chroma_like_the_real_recordings(tmp_path):
    """4x4 tactile frames are written 4:2:0, as the real GSA tactile JPGs are (fit-sensor measures it):
    the decoded chroma varies little inside each 2x2 block of taxels, the luma keeps its detail."""
    from graspstate.sim.sensor_fit import chroma_block_share

    rng = np.random.default_rng(0)
    frames = rng.integers(0, 256, (20, 4, 4, 3), dtype=np.uint8)
    decoded = []
    for i, frame in enumerate(frames):
        layout.write_image(tmp_path / f"{i}.jpg", frame)
        decoded.append(layout.read_image(tmp_path / f"{i}.jpg"))
    y, cb, cr = chroma_block_share(np.array(decoded).reshape(20, 16, 3))
    y0, cb0, cr0 = chroma_block_share(frames.reshape(20, 16, 3))
    assert min(y0, cb0, cr0) > 0.6  # random frames: most variance inside the blocks
    assert cb < 0.35 and cr < 0.35 and y > 0.6
