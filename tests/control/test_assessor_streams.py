"""The assessor on imperfect live streams: jitter, dropped, duplicate and out-of-order frames, stalls.

Frames encode their index in their pixels, so each decision can be traced back to the exact
visual and tactile frames it used and compared with the offline window of the same recording.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from graspstate.control.assessor import AssessorConfig, GraspStateAssessor
from graspstate.data.windows import WindowSpec, window_at

SPEC = WindowSpec(length=3, interval=1)


class _Recorder(torch.nn.Module):
    """A model that remembers the frame ids of every window it sees (identity stats: id = value*255)."""

    def __init__(self):
        super().__init__()
        self.windows: list[tuple[list[int], list[int]]] = []

    def forward(self, visual, tactile):
        ids = [[int(round(float(x) * 255)) for x in inp[0, 0, :, 0, 0]] for inp in (visual, tactile)]
        self.windows.append((ids[0], ids[1]))
        v, t = visual.mean(dim=(1, 2, 3, 4)), tactile.mean(dim=(1, 2, 3, 4))
        return torch.stack([v, torch.zeros_like(v), t], dim=1)


def _assessor(config=None, spec=SPEC):
    rec = _Recorder()
    return GraspStateAssessor(rec, None, spec, config, image_size=8), rec


def _frames(n: int, shape) -> np.ndarray:
    return np.stack([np.full(shape, i % 256, dtype=np.uint8) for i in range(n)])


def _stream(vt, tt, config=None, spec=SPEC):
    """Feed interleaved by time (tactile first on ties); returns assessor, recorder, decisions."""
    a, rec = _assessor(config, spec)
    vis, tac = _frames(len(vt), (8, 8, 3)), _frames(len(tt), (4, 4, 3))
    events = sorted([(t, 0, i) for i, t in enumerate(tt)] + [(t, 1, i) for i, t in enumerate(vt)])
    out = []
    for t, kind, i in events:
        if kind == 0:
            a.push_tactile(tac[i], t)
        else:
            out.append(a.push_visual(vis[i], t))
    return a, rec, out


def _times(n, period, offset=0.0, jitter=0.0, seed=0):
    rng = np.random.default_rng(seed)
    return offset + np.arange(n) * period + rng.uniform(-jitter, jitter, n)


def _offline(vt, tt, start):
    found = window_at(np.asarray(vt), np.asarray(tt), start, SPEC)
    return None if found is None else (list(found[0]), list(found[1]))


def test_clean_streams_match_offline_windows_at_every_tick():
    vt, tt = _times(12, 33.3), _times(30, 16.7, offset=3.0)
    a, rec, out = _stream(vt, tt)
    assert out[: SPEC.span] == [None] * SPEC.span  # filling
    assert all(o is not None for o in out[SPEC.span:])
    assert rec.windows == [_offline(vt, tt, k - SPEC.span) for k in range(SPEC.span, 12)]
    d = out[-1]
    assert d.time == vt[-1] and d.window_start == vt[-1 - SPEC.span]
    assert d.probabilities.shape == (3,) and abs(d.probabilities.sum() - 1) < 1e-6
    assert d.latency_s > 0 and d.label in ("sliding", "appropriate", "excessive")
    assert a.buffered[0] == SPEC.span + 1 and a.buffered[1] <= 2 * 2 * SPEC.length + 4


def test_jitter_is_handled_by_time_stamps_alone():
    vt, tt = _times(15, 33.3, jitter=6.0, seed=1), _times(40, 16.7, offset=2.0, jitter=3.0, seed=2)
    tt.sort()
    a, rec, out = _stream(vt, tt)
    expected = [_offline(vt, tt, k - SPEC.span) for k in range(SPEC.span, 15)]
    assert rec.windows == [w for w in expected if w is not None]
    assert a.counters["short_tactile"] == sum(w is None for w in expected)
    assert a.counters["visual_gap"] == 0


def test_duplicate_and_out_of_order_camera_frames_are_dropped():
    vt, tt = _times(8, 33.3), _times(20, 16.7, offset=3.0)
    a, rec, out = _stream(vt, tt)
    before = list(rec.windows)
    assert a.push_visual(np.zeros((8, 8, 3), np.uint8), vt[-1]) is None
    assert a.status == "visual_duplicate"
    assert a.push_visual(np.zeros((8, 8, 3), np.uint8), vt[-3] + 1.0) is None
    assert a.status == "visual_out_of_order"
    assert rec.windows == before and a.counters["visual_duplicate"] == 1


def test_late_tactile_frames_are_inserted_in_order_and_duplicates_dropped():
    vt, tt = _times(8, 33.3), _times(20, 16.7, offset=3.0)
    _, clean, _ = _stream(vt, tt)
    # between camera ticks the tactile frames arrive newest first, each sent twice: same decisions
    a, rec = _assessor()
    tac, vis = _frames(20, (4, 4, 3)), _frames(8, (8, 8, 3))
    previous = -np.inf
    for k, t in enumerate(vt):
        for i in reversed(np.flatnonzero((tt > previous) & (tt <= t))):
            a.push_tactile(tac[i], tt[i])
            a.push_tactile(tac[i], tt[i])
        a.push_visual(vis[k], t)
        previous = t
    assert rec.windows == clean.windows
    assert a.counters["tactile_out_of_order"] > 0 and a.counters["tactile_duplicate"] == (tt <= vt[-1]).sum()
    a.push_tactile(tac[0], tt[0])  # older than every buffered camera frame
    assert a.counters["tactile_too_late"] == 1


def test_tactile_frame_arriving_after_its_camera_tick_serves_later_windows():
    vt, tt = _times(8, 33.3), _times(20, 16.7, offset=3.0)
    late = 9  # stamped between camera frames 4 and 5, delivered after camera frame 5
    a, rec = _assessor()
    tac, vis = _frames(20, (4, 4, 3)), _frames(8, (8, 8, 3))
    previous, out = -np.inf, []
    for k, t in enumerate(vt):
        for i in np.flatnonzero((tt > previous) & (tt <= t)):
            if i != late:
                a.push_tactile(tac[i], tt[i])
        out.append(a.push_visual(vis[k], t))
        if k == 5:
            a.push_tactile(tac[late], tt[late])
        previous = t
    assert out[5] is None and a.counters["short_tactile"] == 1  # decided with what had arrived
    assert rec.windows[-1] == _offline(vt, tt, 7 - SPEC.span)  # later windows include it
    assert late in rec.windows[-1][1]


def test_dropped_camera_frame_restarts_the_window_by_default():
    vt, tt = _times(14, 33.3), _times(35, 16.7, offset=3.0)
    keep = [i for i in range(14) if i != 6]
    a, rec, out = _stream(vt[keep], tt)
    assert a.counters["visual_gap"] == 1
    # ticks after the gap: the window refills for span ticks, then decisions resume
    after = out[6:]
    assert after[: SPEC.span] == [None] * SPEC.span and all(o is not None for o in after[SPEC.span:])
    # accept: windows continue across the gap, by index, as the loader would build them
    b, rec_b, out_b = _stream(vt[keep], tt, AssessorConfig(on_visual_gap="accept"))
    assert all(o is not None for o in out_b[SPEC.span:])
    assert rec_b.windows[-1] == _offline(vt[keep], tt, len(keep) - 1 - SPEC.span)


def test_stalled_tactile_sensor_gives_no_decision_until_it_recovers():
    vt, tt = _times(20, 33.3), _times(50, 16.7, offset=3.0)
    stalled = tt[(tt < 200) | (tt > 420)]
    a, rec, out = _stream(vt, stalled)
    statuses = []
    for k, t in enumerate(vt):
        statuses.append(out[k] is not None)
    assert a.counters["tactile_stalled"] >= 3  # ticks well after the last tactile frame
    assert a.counters["short_tactile"] >= 1  # windows straddling the stall's edge
    assert statuses[-1]  # decisions resume once tactile windows are full again
    assert not any(statuses[8:13])


def test_tactile_buffer_is_bounded_when_the_camera_stalls():
    a, _ = _assessor(AssessorConfig(max_tactile_frames=16))
    for i in range(100):
        a.push_tactile(np.zeros((4, 4, 3), np.uint8), i * 16.7)
    assert a.buffered == (0, 16) and a.counters["tactile_overflow"] == 84
    assert a.camera_stalled(now=2000.0)


def test_bad_frames_and_config_raise():
    a, _ = _assessor()
    with pytest.raises(ValueError, match="tactile frame must have shape"):
        a.push_tactile(np.zeros((4, 4), np.uint8), 0)
    with pytest.raises(ValueError, match="uint8"):
        a.push_visual(np.zeros((8, 8, 3), np.float32), 0)
    with pytest.raises(ValueError, match="on_visual_gap"):
        AssessorConfig(on_visual_gap="ignore")
    with pytest.raises(ValueError, match="gap_factor"):
        AssessorConfig(gap_factor=1.0)


def test_reference_frame_leads_every_window_from_the_reference_time_on():
    """WindowSpec.reference: the first frame at or after set_reference_time leads each window, as the
    loader's windows (with_reference at the start offset); no decision before windows can start there."""
    from graspstate.data.windows import case_windows, with_reference

    spec = WindowSpec(length=3, interval=1, reference=True)
    vt, tt = _times(12, 33.3), _times(30, 16.7, offset=3.0)
    a, rec = _assessor(spec=spec)
    a.set_reference_time(vt[2] - 1.0)  # the lift start falls just before frame 2
    vis, tac = _frames(len(vt), (8, 8, 3)), _frames(len(tt), (4, 4, 3))
    events = sorted([(t, 0, i) for i, t in enumerate(tt)] + [(t, 1, i) for i, t in enumerate(vt)])
    out = [a.push_visual(vis[i], t) if kind else a.push_tactile(tac[i], t) for t, kind, i in events]
    decisions = [o for (_, kind, _), o in zip(events, out) if kind and o is not None]
    offline = case_windows(vt, tt, spec, start_offset=2)
    assert [w[0] for w in rec.windows] == with_reference(offline.visual, 2).tolist()
    assert [w[1] for w in rec.windows] == offline.tactile.tolist()
    assert len(decisions) == len(offline) and decisions[0].window_start == vt[2]
    a.reset()  # a new trial: the reference is taken again (the first frame, with no time set)
    assert a._reference is None and a._reference_at is None
    from graspstate.models import create_model

    plain = create_model("compact_c3d", width=4, length=3, image_size=16)  # trained without a reference
    with pytest.raises(ValueError, match="reference"):
        GraspStateAssessor(plain, None, spec)
