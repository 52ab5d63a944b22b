"""Multirate window alignment: the ONE code path shared by the loaders and the streaming assessor.

The paper's Table III varies an "interval" ``s``, which has two readings (``WindowSpec.interval_mode``):

- ``"window-step"`` (the default; the authors' reference loader, which produced Table III): a
  window starts every ``s``-th visual frame and its frames are consecutive, so ``s`` thins the
  windows, not the frames inside them.
- ``"frame-step"``: a window starts at every visual frame and takes every ``s``-th frame, so one
  window spans ``m*s`` frames (the reading of the paper's "inter-frame interval").

With frame spacing ``d`` (``s`` for frame-step, 1 for window-step), a window starting at visual
frame ``i`` uses the visual frames ``i, i+d, ..., i+(m-1)d`` and the tactile frames whose time
stamps lie strictly between ``visual_times[i]`` and ``visual_times[i + m*d]``, every ``d``-th of
them, the first ``2m``. A window with fewer than ``2m`` such tactile frames is skipped and
counted, never padded. At a live camera frame ``k`` the newest complete window is therefore the
one with ``i = k - m*d`` (see :func:`newest_window`).

A tactile-only case (the raw-tactile CSV recordings have no camera) gets its windows on the tactile
clock through the same rule: :func:`tactile_clock` places a virtual camera stamp between every
second pair of tactile stamps, so the window starting at virtual frame ``i`` holds exactly the
tactile frames ``2i, ..., 2i + 2m - 1`` (with frame spacing ``d``: every ``d``-th of
``2i ... 2i + 2md - 1``); windows start every second tactile frame (every ``2s``-th in the
window-step mode), and nothing else about windows changes.

A **reference frame** (``WindowSpec.reference``, beyond the paper): every window's visual input
starts with one more frame, the case's frame at the start offset (the lift start in the demo), so
``m + 1`` frames: ``reference, i, i+d, ...``. Within a window (0.17 s) a slip moves the object by
about a pixel; against the frame at the lift start it has moved by the whole slip so far. The
window itself, its tactile frames and which windows exist do not change.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping

import numpy as np

from graspstate.domain import TACTILE_PER_VISUAL


INTERVAL_MODES = ("window-step", "frame-step")


@dataclass(frozen=True)
class WindowSpec:
    """Window length ``m`` (visual frames; tactile gets ``2m``), interval ``s`` and its reading.

    The paper sweeps lengths 3-8 and intervals 1-3; any ``length >= 1`` and ``interval >= 1`` works.
    ``interval_mode`` says what ``s`` steps (see the module docstring); at ``s = 1`` both agree.
    """

    length: int = 5
    interval: int = 1
    interval_mode: str = "window-step"
    reference: bool = False  # the visual input starts with the case's frame at the start offset


    def __post_init__(self) -> None:
        for name in ("length", "interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"WindowSpec.{name} must be an integer >= 1, got {value!r}")
        if self.interval_mode not in INTERVAL_MODES:
            raise ValueError(f"WindowSpec.interval_mode must be one of {list(INTERVAL_MODES)}, got {self.interval_mode!r}")
        if not isinstance(self.reference, (bool, np.bool_)):
            raise ValueError(f"WindowSpec.reference must be true or false, got {self.reference!r}")

    @property
    def visual_length(self) -> int:
        """Visual frames of a window's model input: ``m``, plus the reference frame when set."""
        return self.length + int(self.reference)

    @property
    def tactile_length(self) -> int:
        return TACTILE_PER_VISUAL * self.length

    @property
    def frame_step(self) -> int:
        """Visual frames between two frames of one window."""
        return self.interval if self.interval_mode == "frame-step" else 1

    @property
    def start_step(self) -> int:
        """Visual frames between the starts of two windows of a case."""
        return self.interval if self.interval_mode == "window-step" else 1

    @property
    def span(self) -> int:
        """Visual frames from the window start to its closing frame ``i + m*d`` (exclusive end)."""
        return self.length * self.frame_step

    @classmethod
    def from_dict(cls, data: Mapping) -> "WindowSpec":
        unknown = set(data) - {"length", "interval", "interval_mode", "reference"}
        if unknown:
            raise ValueError(f"unknown WindowSpec field(s) {sorted(unknown)}: expected length, interval, interval_mode, "
                             "reference")
        return cls(**data)

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class CaseWindows:
    """The windows of one case: frame indices per window, and how many candidates were skipped."""

    starts: np.ndarray  # [W] int64, visual index of each window's first frame
    visual: np.ndarray  # [W, m] int64 visual frame indices
    tactile: np.ndarray  # [W, 2m] int64 tactile frame indices
    skipped: int  # candidate windows dropped for too few tactile frames
    skipped_empty: int = 0  # of those, windows with no tactile frame at all in their time span

    def __len__(self) -> int:
        return len(self.starts)


def _as_times(times: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(times, dtype=np.float64).reshape(-1)
    if len(arr) > 1 and not np.all(np.diff(arr) > 0):
        raise ValueError(f"{what} time stamps must be strictly increasing")
    return arr


def tactile_clock(tactile_times: np.ndarray) -> np.ndarray:
    """Virtual camera stamps for a tactile-only case: the midpoints before tactile frames 0, 2, 4, ...
    (and after the last frame), so that ``2m`` tactile frames lie strictly between stamps ``i`` and
    ``i + m``. A case with fewer than two tactile frames has no windows (one stamp)."""
    tt = _as_times(tactile_times, "tactile")
    if len(tt) < 2:
        return tt[:1].copy()
    edges = np.concatenate([[tt[0] - (tt[1] - tt[0]) / 2], (tt[1:] + tt[:-1]) / 2, [tt[-1] + (tt[-1] - tt[-2]) / 2]])
    return edges[::2].copy()


def windows_at(
    visual_times: np.ndarray, tactile_times: np.ndarray, starts: np.ndarray, spec: WindowSpec
) -> CaseWindows:
    """Windows starting at the given visual indices (each needs frame ``start + m*s`` to exist).

    Starts whose closing visual frame does not exist raise ``IndexError``; starts with too few
    tactile frames are dropped and counted in ``skipped``.
    """
    vt = _as_times(visual_times, "visual")
    tt = _as_times(tactile_times, "tactile")
    starts = np.asarray(starts, dtype=np.int64).reshape(-1)
    m, s, n_tac = spec.length, spec.frame_step, spec.tactile_length
    if len(starts) and (starts.min() < 0 or starts.max() + spec.span >= len(vt)):
        raise IndexError(
            f"window start(s) out of range: a window of length {m} and frame step {s} starting at i "
            f"needs visual frame i+{spec.span}; have {len(vt)} visual frames, starts {starts.min()}..{starts.max()}"
        )
    # first tactile index strictly after the opening frame, first one not before the closing frame
    first = np.searchsorted(tt, vt[starts], side="right")
    end = np.searchsorted(tt, vt[starts + spec.span], side="left")
    available = np.maximum(end - first, 0)
    taken = (available + s - 1) // s  # every s-th frame from `first` inside [first, end)
    keep = taken >= n_tac
    starts, first = starts[keep], first[keep]
    visual = starts[:, None] + s * np.arange(m, dtype=np.int64)[None, :]
    tactile = first[:, None] + s * np.arange(n_tac, dtype=np.int64)[None, :]
    return CaseWindows(starts, visual, tactile, int((~keep).sum()), int(((~keep) & (available == 0)).sum()))


def case_windows(
    visual_times: np.ndarray, tactile_times: np.ndarray, spec: WindowSpec, start_offset: int = 0
) -> CaseWindows:
    """All windows of a case (a start every ``spec.start_step`` frames) from ``start_offset`` on.

    The offset skips the approach phase of a grasp, as the reference's per-object offsets do.
    """
    if start_offset < 0:
        raise ValueError(f"start_offset must be >= 0, got {start_offset}")
    last = len(visual_times) - 1 - spec.span  # the last start whose closing frame exists
    starts = np.arange(start_offset, last + 1, spec.start_step, dtype=np.int64)
    return windows_at(visual_times, tactile_times, starts, spec)


def with_reference(visual: np.ndarray, reference_index: int) -> np.ndarray:
    """Visual indices ``[W, m]`` -> ``[W, m + 1]``: each row led by the case's reference frame."""
    visual = np.asarray(visual, dtype=np.int64)
    lead = np.full((len(visual), 1), int(reference_index), dtype=np.int64)
    return np.concatenate([lead, visual.reshape(len(visual), -1)], axis=1)


def window_at(
    visual_times: np.ndarray, tactile_times: np.ndarray, start: int, spec: WindowSpec
) -> tuple[np.ndarray, np.ndarray] | None:
    """One window's ``(visual indices [m], tactile indices [2m])``, or None when it has too few tactile frames."""
    found = windows_at(visual_times, tactile_times, np.array([start]), spec)
    if not len(found):
        return None
    return found.visual[0], found.tactile[0]


def newest_window(
    visual_times: np.ndarray, tactile_times: np.ndarray, spec: WindowSpec
) -> tuple[np.ndarray, np.ndarray] | None:
    """The newest complete window at the latest camera frame ``k``: the one starting at ``k - m*s``.

    None while fewer than ``m*s + 1`` camera frames exist or the tactile frames do not cover it yet.
    """
    start = len(visual_times) - 1 - spec.span
    if start < 0:
        return None
    return window_at(visual_times, tactile_times, start, spec)


# The authors' reference loader skips the approach before each grasp with a per-object first window
# start (visual frames); it loads these twelve objects only. Objects it does not list start at 0 here.
REFERENCE_START_OFFSETS: dict[str, int] = {
    "appbox": 10, "baisui": 10, "bingho": 10, "cesbon": 10, "cokele": 5, "jianjo": 5, "meinad": 5,
    "nongf1": 5, "pacup1": 5, "pacup2": 5, "songsu": 7, "zhijin": 4,
}
START_OFFSET_PRESETS: dict[str, dict[str, int]] = {"reference": REFERENCE_START_OFFSETS}


def named_offsets(offsets: int | str | Mapping[str, int] | None) -> int | Mapping[str, int] | None:
    """``offsets`` with a preset name (``"reference"``) replaced by its ``{object: frames}`` map."""
    if not isinstance(offsets, str):
        return offsets
    if offsets not in START_OFFSET_PRESETS:
        raise ValueError(f"start offset preset {offsets!r} is unknown; expected one of {sorted(START_OFFSET_PRESETS)}")
    return START_OFFSET_PRESETS[offsets]


def resolve_offset(offsets: int | str | Mapping[str, int] | None, object_name: str) -> int:
    """One object's start offset from an int, an ``{object: frames}`` map or a preset name (missing → 0)."""
    offsets = named_offsets(offsets)
    if offsets is None:
        return 0
    value = offsets if isinstance(offsets, (int, np.integer)) else offsets.get(object_name, 0)
    if value < 0:
        raise ValueError(f"start offset for {object_name!r} must be >= 0, got {value}")
    return int(value)
