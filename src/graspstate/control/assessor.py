"""Streaming grasp state assessment: live camera and tactile frames in, a state per camera tick out.

The assessor keeps two bounded buffers and, at each camera tick, builds the newest complete window
with :func:`graspstate.data.windows.newest_window` and the training loader's preprocessing, so the
live model sees exactly what it was trained on (a test compares both on a recorded trial).

Defined behaviour on imperfect streams (times are in the stream's own unit, set by
``AssessorConfig.time_units_per_second``, e.g. 1000 for the real rig's epoch milliseconds):

- **Jitter**: windows are selected by time stamp, exactly as offline; irregular intervals need
  no special case.
- **Duplicate time stamp** (a frame whose stamp equals one already buffered): dropped, the first
  frame wins; counted in ``counters["visual_duplicate"]`` / ``["tactile_duplicate"]``.
- **Out-of-order camera frame** (older than the newest): dropped (its tick has passed); counted.
- **Out-of-order tactile frame**: inserted in time order when it can still fall into a buffered
  window (newer than the oldest buffered camera frame), else dropped as too late; counted.
- **Dropped camera frame** (an interval longer than ``gap_factor`` nominal periods): with
  ``on_visual_gap="restart"`` (default) the visual history is cleared and the window refills
  (``m*s`` ticks without a decision, as the loader never sees such a window in training);
  ``"accept"`` keeps the frame and builds windows by index across the gap.
- **Stalled tactile sensor** (the newest tactile frame is older than the camera frame by more than
  ``stall_periods`` tactile periods): no decision, status ``"tactile_stalled"``. Windows with too
  few tactile frames are skipped, as the loader skips them (status ``"short_tactile"``).
- **Stalled camera**: no camera ticks means no decisions; :meth:`camera_stalled` tells a caller
  (the controller loop holds its command whenever it gets no assessment).
- **Bad time stamps** (never blind for good, never an exception):

  - a NaN or infinite stamp: the frame is dropped and counted (``"visual_bad_stamp"`` /
    ``"tactile_bad_stamp"``);
  - a stamp that leaves the stream's timeline (more than ``max_jump_s`` ahead of its newest frame,
    or, for tactile, that far behind; for the camera, any stamp not after its newest): dropped and
    counted (``"visual_jump"`` / ``"tactile_jump"``, or the duplicate / out-of-order counters). A
    single future stamp costs one frame; the next good frame is taken as usual;
  - a **clock reset** or jump: when ``resync_frames`` rejected frames in a row are consistent
    with each other (increasing, less than ``max_jump_s`` apart), the stream re-syncs
    (``"visual_resync"`` / ``"tactile_resync"``): its buffer is cleared and its stamps are mapped
    by an offset onto the other stream's timeline (half a tactile period after its newest frame),
    so the two stay comparable (to within that half period);
  - two clocks that disagree (no decision for want of tactile frames, ``"short_tactile"`` or
    ``"tactile_stalled"``, for ``resync_frames`` camera ticks in a row while tactile frames keep coming, the newest tactile stamp more than half a tactile period away from where
    it sat, relative to the camera stamp, at the last decision; as after a reset of one sensor, or
    two clocks that never agreed, or tactile frames that steadily arrive a period late so that no
    window is ever complete at its tick): the tactile stamps are re-anchored to the camera's
    (``"clock_resync"``), the camera being the clock decisions are made on. A stream that decides
    is never shifted.

:meth:`push_visual` returns an :class:`Assessment` or None; ``status`` always says why.
"""

from __future__ import annotations

import bisect
import math
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import torch

from graspstate.config import Config, option
from graspstate.data.dataset import to_tensor
from graspstate.data.normalize import ChannelStats
from graspstate.data.sources import channel_first, resize_frame
from graspstate.data.windows import WindowSpec, newest_window
from graspstate.domain import CAMERA_HZ, LABELS, TACTILE_HZ, TAXEL_GRID


@dataclass(frozen=True)
class AssessorConfig(Config):
    """Stream expectations and the policy for dropped camera frames (see the module docstring)."""

    time_units_per_second: float = option(1000.0, "time-stamp units per second (1000: epoch ms)", gt=0)
    visual_hz: float = option(CAMERA_HZ, "expected camera rate", gt=0)
    tactile_hz: float = option(TACTILE_HZ, "expected tactile rate", gt=0)
    gap_factor: float = option(1.8, "a camera gap longer than this many periods is a dropped frame", gt=1)
    stall_periods: float = option(4.0, "tactile silence, in tactile periods, that marks the pad stalled", gt=0)
    on_visual_gap: str = option("restart", "after a dropped camera frame: restart the window or accept it",
                                choices=("restart", "accept"))
    max_tactile_frames: int = option(512, "tactile frames kept in the buffer", min=1)
    max_jump_s: float = option(1.0, "a stamp further than this from its stream's newest leaves the timeline (s)", gt=0)
    resync_frames: int = option(5, "consistent rejected stamps in a row that re-sync a stream's clock", min=1)

    @property
    def max_jump(self) -> float:
        return self.max_jump_s * self.time_units_per_second

    @property
    def visual_period(self) -> float:
        return self.time_units_per_second / self.visual_hz

    @property
    def tactile_period(self) -> float:
        return self.time_units_per_second / self.tactile_hz


@dataclass(frozen=True)
class Assessment:
    """One decision: the state at camera time ``time`` from the window opening at ``window_start``."""

    time: float
    state: int
    probabilities: np.ndarray  # [3] softmax over sliding / appropriate / excessive
    latency_s: float  # push_visual call to result: window build, preprocessing, model forward
    window_start: float

    @property
    def label(self) -> str:
        return LABELS[self.state]


@dataclass
class _Stream:
    """Time-sorted frames of one modality (bounded by the caller)."""

    times: list[float] = field(default_factory=list)
    frames: list[np.ndarray] = field(default_factory=list)

    def drop_before(self, n: int) -> None:
        del self.times[:n], self.frames[:n]


@dataclass
class _Clock:
    """One stream's stamp bookkeeping: the offset applied since a re-sync, and the current run of
    rejected stamps (raw), which becomes the new timeline once it is ``resync_frames`` long."""

    offset: float = 0.0
    rejected: list[float] = field(default_factory=list)

    def note_rejected(self, raw: float, max_jump: float) -> int:
        """Add a rejected stamp to the run (restarting it when inconsistent); the run's length."""
        if self.rejected and not 0 < raw - self.rejected[-1] <= max_jump:
            self.rejected.clear()
        self.rejected.append(raw)
        return len(self.rejected)


class WindowPreprocess:
    """The training loader's frame pipeline, applied live.

    Camera frames are resized on arrival with the loader's :func:`resize_frame` (bilinear, PIL),
    so each tick only stacks buffered frames; windows become channel-first tensors normalised by
    the training split's :class:`ChannelStats` through the loader's :func:`to_tensor`.
    """

    def __init__(self, stats: ChannelStats | None, image_size: int):
        if not isinstance(image_size, int) or image_size < 1:
            raise ValueError(f"image_size must be a positive integer, got {image_size!r}")
        self.image_size = image_size
        s = stats or ChannelStats.identity()
        self._visual_affine, self._stats = s.affine("visual"), s

    def frame(self, frame: np.ndarray) -> np.ndarray:
        return resize_frame(frame, self.image_size)

    def visual(self, frames: np.ndarray) -> torch.Tensor:
        """uint8 [m, S, S, 3] -> normalised float32 [3, m, S, S]."""
        return to_tensor(channel_first(frames), *self._visual_affine)

    def tactile(self, frames: np.ndarray) -> torch.Tensor:
        """uint8 [2m, 4, 4, 3] -> normalised float32 [3, 2m, 4, 4]."""
        return torch.from_numpy(self._stats.tactile_window(channel_first(frames)))


class GraspStateAssessor:
    """Feed it ``push_tactile`` / ``push_visual`` as frames arrive; decisions come at camera ticks.

    ``stats`` are the training split's normalisation statistics (the run's ``stats.json``);
    ``image_size`` defaults to the model's own (``model.cfg.image_size``). A single-modality model
    still needs both streams (windows are defined by both), but only its modality is preprocessed.
    """

    def __init__(
        self,
        model: torch.nn.Module,
        stats: ChannelStats | None,
        spec: WindowSpec,
        config: AssessorConfig | None = None,
        image_size: int | None = None,
    ):
        cfg = getattr(model, "cfg", None)
        if image_size is None:
            if cfg is None:
                raise ValueError("image_size is required for a model without .cfg.image_size")
            image_size = cfg.image_size
        if cfg is not None and getattr(cfg, "length", spec.length) != spec.length:
            raise ValueError(f"model expects windows of {cfg.length} frames but the WindowSpec has length {spec.length}")
        if cfg is not None and bool(getattr(cfg, "reference_frame", spec.reference)) != spec.reference:
            raise ValueError(f"model reference_frame={cfg.reference_frame} but the WindowSpec has reference={spec.reference}")
        self.model = model.eval()
        self.preprocess = WindowPreprocess(stats, image_size)
        self._uses = (getattr(cfg, "uses_visual", True), getattr(cfg, "uses_tactile", True))
        self.spec = spec
        self.config = config or AssessorConfig()
        self._visual = _Stream()
        self._tactile = _Stream()
        self._clocks = {"visual": _Clock(), "tactile": _Clock()}
        self._disagree = 0  # undecided camera ticks in a row with the tactile clock off the camera's
        self._tactile_since_tick = 0
        self._usual_lead: float | None = None  # camera stamp - newest tactile stamp at decisions
        # the reference frame (WindowSpec.reference): the first camera frame at or after _reference_at
        self._reference: tuple[float, np.ndarray] | None = None
        self._reference_at: float | None = None
        self.status = "filling"
        self.counters: dict[str, int] = dict.fromkeys(
            (
                "assessed", "filling", "short_tactile", "tactile_stalled", "visual_gap",
                "visual_duplicate", "visual_out_of_order", "tactile_duplicate",
                "tactile_out_of_order", "tactile_too_late", "tactile_overflow",
                "visual_bad_stamp", "tactile_bad_stamp", "visual_jump", "tactile_jump",
                "visual_resync", "tactile_resync", "clock_resync",
            ),
            0,
        )

    # ------------------------------------------------------------------ input

    def push_tactile(self, frame: np.ndarray, t: float) -> None:
        """Buffer one 4x4x3 uint8 tactile frame stamped ``t``."""
        frame = _check_frame(frame, (*TAXEL_GRID, 3), "tactile")
        raw = float(t)
        if not math.isfinite(raw):
            self.counters["tactile_bad_stamp"] += 1
            return
        clock, jump = self._clocks["tactile"], self.config.max_jump
        t = raw + clock.offset
        times = self._tactile.times
        if times and abs(t - times[-1]) > jump:
            self.counters["tactile_jump"] += 1
            if clock.note_rejected(raw, jump) < self.config.resync_frames:
                return
            t = self._resync("tactile", raw)
        clock.rejected.clear()
        self._tactile_since_tick += 1
        if times and t <= times[-1]:
            pos = bisect.bisect_left(times, t)
            if pos < len(times) and times[pos] == t:
                self.counters["tactile_duplicate"] += 1
                return
            if self._visual.times and t <= self._visual.times[0]:
                self.counters["tactile_too_late"] += 1  # before every buffered window: useless
                return
            self.counters["tactile_out_of_order"] += 1
            times.insert(pos, t)
            self._tactile.frames.insert(pos, frame)
        else:
            times.append(t)
            self._tactile.frames.append(frame)
        overflow = len(times) - self.config.max_tactile_frames
        if overflow > 0:  # camera stalled while tactile kept coming: keep the newest
            self.counters["tactile_overflow"] += overflow
            self._tactile.drop_before(overflow)

    def push_visual(self, frame: np.ndarray, t: float) -> Assessment | None:
        """Buffer camera frame ``t``; assess the newest complete window, or None (see ``status``)."""
        started = time.perf_counter()
        frame = _check_frame(frame, None, "visual")
        raw = float(t)
        if not math.isfinite(raw):
            return self._none("visual_bad_stamp")
        clock, jump = self._clocks["visual"], self.config.max_jump
        t = raw + clock.offset
        vis = self._visual
        if vis.times and (t <= vis.times[-1] or t - vis.times[-1] > jump):
            if clock.note_rejected(raw, jump) < self.config.resync_frames:
                if t > vis.times[-1]:
                    return self._none("visual_jump")
                return self._none("visual_duplicate" if t in vis.times else "visual_out_of_order")
            self.counters["visual_jump"] += 1
            t = self._resync("visual", raw)
        clock.rejected.clear()
        self._check_clocks(t)
        frame = self.preprocess.frame(frame)
        gap = bool(vis.times) and t - vis.times[-1] > self.config.gap_factor * self.config.visual_period
        if gap:
            self.counters["visual_gap"] += 1
            if self.config.on_visual_gap == "restart":
                vis.drop_before(len(vis.times))
        vis.times.append(t)
        vis.frames.append(frame)
        if self.spec.reference and self._reference is None and (self._reference_at is None or t >= self._reference_at):
            self._reference = (t, frame)
        vis.drop_before(max(0, len(vis.times) - (self.spec.span + 1)))
        # tactile frames at or before the oldest camera frame can never enter a window again
        self._tactile.drop_before(bisect.bisect_right(self._tactile.times, vis.times[0]))
        if len(vis.times) < self.spec.span + 1:
            return self._none("filling")
        tt = self._tactile.times
        if not tt or t - tt[-1] > self.config.stall_periods * self.config.tactile_period:
            return self._none("tactile_stalled")
        found = newest_window(np.asarray(vis.times), np.asarray(tt), self.spec)
        if found is None:
            return self._none("short_tactile")
        v_idx, t_idx = found
        frames = [vis.frames[i] for i in v_idx]
        if self.spec.reference:
            # offline, windows start at the reference frame or later: none before it exists
            if self._reference is None or vis.times[v_idx[0]] < self._reference[0]:
                return self._none("filling")
            frames.insert(0, self._reference[1])
        visual = np.stack(frames)
        tactile = np.stack([self._tactile.frames[i] for i in t_idx])
        probs = self.probabilities(visual, tactile)
        self.status = "assessed"
        self._usual_lead = t - tt[-1]
        self.counters["assessed"] += 1
        return Assessment(t, int(np.argmax(probs)), probs, time.perf_counter() - started, vis.times[0])

    # ------------------------------------------------------------------ model

    def window_tensors(self, visual: np.ndarray, tactile: np.ndarray) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """Model inputs [1, ...] of one window of uint8 frames (visual already at the image size)."""
        use_v, use_t = self._uses
        v = self.preprocess.visual(visual)[None] if use_v else None
        tac = self.preprocess.tactile(tactile)[None] if use_t else None
        return v, tac

    @torch.inference_mode()
    def probabilities(self, visual: np.ndarray, tactile: np.ndarray) -> np.ndarray:
        """Class probabilities of one window of uint8 frames, through the training preprocessing."""
        logits = self.model(*self.window_tensors(visual, tactile))
        return torch.softmax(logits.float(), dim=1)[0].numpy()

    # ------------------------------------------------------------------ state

    def camera_stalled(self, now: float) -> bool:
        """True when no camera frame arrived for ``stall_periods`` camera periods before ``now``."""
        last = self._visual.times[-1] if self._visual.times else None
        return last is None or now - last > self.config.stall_periods * self.config.visual_period

    def set_reference_time(self, t: float | None) -> None:
        """The reference frame (``WindowSpec.reference``) is the first camera frame stamped at or after
        ``t`` (the lift start, where the training windows start); None (the default after
        :meth:`reset`): the first frame pushed. No decision comes before its windows can start there."""
        self._reference_at = None if t is None else float(t)
        if self._reference is not None and self._reference_at is not None and self._reference[0] < self._reference_at:
            self._reference = None

    def retake_reference_after(self, t: float) -> None:
        """A new grip at camera time ``t``: the next frame becomes the reference frame, so windows show the
        slip since that grip, not since the lift start (a corrected slip would read as sliding for good)."""
        self.set_reference_time(t + 0.5 * self.config.visual_period)

    def reset(self) -> None:
        """Forget all buffered frames, the reference frame and clock offsets (a new trial); counters are kept."""
        self._reference, self._reference_at = None, None
        self._visual, self._tactile, self.status = _Stream(), _Stream(), "filling"
        self._clocks = {"visual": _Clock(), "tactile": _Clock()}
        self._disagree = self._tactile_since_tick = 0
        self._usual_lead = None

    # ------------------------------------------------------------------ clocks

    def _resync(self, name: str, raw: float) -> float:
        """Adopt the run of rejected stamps ending at ``raw`` as stream ``name``'s new timeline.

        Its buffer is cleared and its offset set so that ``raw`` lands half a tactile period after
        the other stream's newest stamp (one period after its own old newest when the other is empty).
        """
        own, other = (self._visual, self._tactile) if name == "visual" else (self._tactile, self._visual)
        period = self.config.visual_period if name == "visual" else self.config.tactile_period
        clock = self._clocks[name]
        if other.times and abs(raw + clock.offset - other.times[-1]) <= self.config.max_jump:
            anchor = raw + clock.offset  # a long gap, not a new clock: it still agrees with the other
        elif other.times:  # half a tactile period off the other's newest: never on one of its stamps
            anchor = other.times[-1] + 0.5 * self.config.tactile_period
        elif own.times:
            anchor = own.times[-1] + period
        else:
            anchor = raw
        clock.offset = anchor - raw
        clock.rejected.clear()
        own.drop_before(len(own.times))
        self.counters[f"{name}_resync"] += 1
        return anchor

    def _check_clocks(self, t: float) -> None:
        """Re-anchor the tactile clock when, for ``resync_frames`` camera ticks in a row without a
        decision for want of tactile frames (short or stalled) while tactile frames keep coming, the newest tactile stamp sits away from where it usually
        sits relative to the camera's (``t - newest``, learnt at each decision): one of the clocks
        was reset or the two never agreed. The camera is the clock that decisions are made on."""
        tt = self._tactile.times
        live, self._tactile_since_tick = self._tactile_since_tick > 0, 0
        half = 0.5 * self.config.tactile_period
        lead = half if self._usual_lead is None else self._usual_lead
        # only while the windows fail for want of tactile frames: a healthy stream is never shifted
        stuck = self.status in ("short_tactile", "tactile_stalled")
        if not (stuck and tt and live) or abs(t - tt[-1] - lead) <= half:
            self._disagree = 0
            return
        self._disagree += 1
        if self._disagree < self.config.resync_frames:
            return
        shift = t - tt[-1] - lead
        self._clocks["tactile"].offset += shift
        tt[:] = [x + shift for x in tt]
        self._disagree = 0
        self.counters["clock_resync"] += 1

    @property
    def buffered(self) -> tuple[int, int]:
        """(camera frames, tactile frames) currently held: bounded by ``m*s + 1`` and ``max_tactile_frames``."""
        return len(self._visual.times), len(self._tactile.times)

    def _none(self, status: str) -> None:
        self.status = status
        self.counters[status] += 1
        return None


def _check_frame(frame: np.ndarray, shape: tuple[int, ...] | None, what: str) -> np.ndarray:
    arr = np.asarray(frame)
    if arr.dtype != np.uint8:
        raise ValueError(f"{what} frame must be uint8 (as stored in the GSA layout), got {arr.dtype}")
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{what} frame must have shape {shape}, got {arr.shape}")
    if shape is None and (arr.ndim != 3 or arr.shape[-1] != 3):
        raise ValueError(f"{what} frame must be [H, W, 3] RGB, got {arr.shape}")
    return arr
