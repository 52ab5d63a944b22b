"""Window alignment against hand-computed expectations (lengths 3-8, intervals 1-3)."""

from __future__ import annotations

import numpy as np
import pytest

from graspstate.data.windows import (
    WindowSpec,
    case_windows,
    newest_window,
    resolve_offset,
    window_at,
)

# Camera at 0, 100, 200, ... ms; tactile at 25, 75, 125, ... (exactly two per camera period, never
# coinciding with a camera stamp), so the tactile frames strictly between camera i and camera j
# are 2i .. 2j-1.
VT = np.arange(30) * 100.0
TT = np.arange(60) * 50.0 + 25.0
FRAME_STEP = "frame-step"  # frames s apart inside a window; the default steps window starts instead


def brute_force(vt, tt, start, m, s):
    """The contract spelled out literally, one frame at a time."""
    if start + m * s >= len(vt):
        return "out"
    inside = [j for j, t in enumerate(tt) if vt[start] < t < vt[start + m * s]]
    taken = inside[::s][: 2 * m]
    if len(taken) < 2 * m:
        return None
    return [start + k * s for k in range(m)], taken


@pytest.mark.parametrize("length", [3, 4, 5, 6, 7, 8])
@pytest.mark.parametrize("interval", [1, 2, 3])
def test_counts_and_indices_match_hand_computation(length, interval):
    found = case_windows(VT, TT, WindowSpec(length, interval, FRAME_STEP))
    # every start i with i + m*s <= 29 is complete: 30 - m*s windows, none skipped
    assert len(found) == 30 - length * interval
    assert found.skipped == 0
    for w, i in enumerate(found.starts):
        assert list(found.visual[w]) == [i + k * interval for k in range(length)]
        # tactile strictly inside (i, i+m*s): indices 2i .. 2(i+m*s)-1, every s-th, first 2m
        assert list(found.tactile[w]) == [2 * i + k * interval for k in range(2 * length)]


def test_specific_window_interval_two():
    found = case_windows(VT, TT, WindowSpec(length=3, interval=2, interval_mode=FRAME_STEP))
    assert list(found.starts) == list(range(24))
    assert found.visual[4].tolist() == [4, 6, 8]
    # camera 4 (400 ms) to camera 10 (1000 ms): tactile 8..19, every 2nd -> 8, 10, ..., 18
    assert found.tactile[4].tolist() == [8, 10, 12, 14, 16, 18]


def test_specific_window_interval_three():
    found = case_windows(VT, TT, WindowSpec(length=4, interval=3, interval_mode=FRAME_STEP))
    assert found.visual[1].tolist() == [1, 4, 7, 10]
    assert found.tactile[1].tolist() == [2, 5, 8, 11, 14, 17, 20, 23]


@pytest.mark.parametrize("interval", [1, 2, 3])
def test_window_step_reading_steps_starts_and_keeps_frames_consecutive(interval):
    """The reference loader's reading (the default): ``range(offset, ..., s)`` over consecutive windows."""
    found = case_windows(VT, TT, WindowSpec(length=5, interval=interval), start_offset=4)
    every = case_windows(VT, TT, WindowSpec(length=5), start_offset=4)
    assert list(found.starts) == list(range(4, 30 - 5, interval))
    assert np.array_equal(found.visual, every.visual[::interval])
    assert np.array_equal(found.tactile, every.tactile[::interval])
    assert all(np.all(np.diff(v) == 1) for v in found.visual)
    spec = WindowSpec(length=5, interval=interval)
    assert (spec.frame_step, spec.start_step, spec.span) == (1, interval, 5)
    assert WindowSpec.from_dict(spec.to_dict()) == spec


def test_matches_literal_rule_on_irregular_real_like_rates():
    rng = np.random.default_rng(3)
    vt = np.cumsum(rng.uniform(28, 40, 40))  # ~30 Hz camera with jitter
    tt = np.cumsum(rng.uniform(12, 18, 95))  # ~66 Hz XELA pad like the real CSVs
    for m in (3, 5, 8):
        for s in (1, 2, 3):
            spec = WindowSpec(m, s, FRAME_STEP)
            found = case_windows(vt, tt, spec)
            expected, skipped = [], 0
            for i in range(len(vt) - m * s):
                r = brute_force(vt, tt, i, m, s)
                if r is None:
                    skipped += 1
                else:
                    expected.append(r)
            assert found.skipped == skipped
            assert [(v.tolist(), t.tolist()) for v, t in zip(found.visual, found.tactile)] == expected


def test_too_few_tactile_frames_are_skipped_and_counted():
    tt = TT.copy()
    tt = np.delete(tt, [21, 22])  # a gap in tactile between camera 10 and camera 12
    found = case_windows(VT, tt, WindowSpec(5, 1))
    # the removed stamps 1075 and 1125 ms lie inside (100 i, 100 (i+5)) for i = 6..11 -> 6 skipped
    assert found.skipped == 6
    assert found.starts.tolist() == [0, 1, 2, 3, 4, 5] + list(range(12, 25))


def test_coinciding_stamps_leave_windows_short():
    # tactile stamps equal to camera stamps: strictly between gives only 2m-1 frames -> all skipped
    found = case_windows(VT, np.arange(60) * 50.0, WindowSpec(5, 1))
    assert len(found) == 0 and found.skipped == 25


def test_start_offset_skips_approach_phase():
    found = case_windows(VT, TT, WindowSpec(5, 1), start_offset=4)
    assert found.starts.tolist() == list(range(4, 25))
    assert len(case_windows(VT, TT, WindowSpec(5, 1), start_offset=30)) == 0
    with pytest.raises(ValueError, match="start_offset"):
        case_windows(VT, TT, WindowSpec(), start_offset=-1)


def test_resolve_offset():
    assert resolve_offset(None, "a") == 0
    assert resolve_offset(6, "a") == 6
    assert resolve_offset({"a": 4}, "a") == 4 and resolve_offset({"a": 4}, "b") == 0
    with pytest.raises(ValueError, match="'a'"):
        resolve_offset({"a": -1}, "a")


def test_single_window_is_the_same_code_path():
    spec = WindowSpec(5, 2, FRAME_STEP)
    allw = case_windows(VT, TT, spec)
    for w, i in enumerate(allw.starts):
        v, t = window_at(VT, TT, int(i), spec)
        assert np.array_equal(v, allw.visual[w]) and np.array_equal(t, allw.tactile[w])
    with pytest.raises(IndexError, match="needs visual frame"):
        window_at(VT, TT, 21, spec)
    assert window_at(VT, TT[:5], 0, spec) is None


def test_newest_window_for_streaming():
    spec = WindowSpec(5, 1)
    assert newest_window(VT[:5], TT, spec) is None  # k=4 < m*s
    v, t = newest_window(VT[:9], TT[:16], spec)  # live frame k=8 -> window i=3
    assert v.tolist() == [3, 4, 5, 6, 7] and t.tolist() == list(range(6, 16))
    assert newest_window(VT[:9], TT[:15], spec) is None  # tactile not yet covering the window


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, "5"])
def test_spec_validation(bad):
    with pytest.raises(ValueError, match="length"):
        WindowSpec(length=bad)
    with pytest.raises(ValueError, match="interval"):
        WindowSpec(interval=bad)
    with pytest.raises(ValueError, match="interval_mode"):
        WindowSpec(interval_mode="every")


def test_spec_dict_round_trip():
    spec = WindowSpec(7, 3)
    assert WindowSpec.from_dict(spec.to_dict()) == spec and spec.tactile_length == 14
    with pytest.raises(ValueError, match="stride"):
        WindowSpec.from_dict({"length": 5, "stride": 2})


def test_non_increasing_times_rejected():
    with pytest.raises(ValueError, match="tactile time stamps must be strictly increasing"):
        case_windows(VT, TT[::-1], WindowSpec())
