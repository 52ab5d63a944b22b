"""Multirate window alignment: the ONE code path shared by the loaders and the streaming assessor.

A window starting at visual frame ``i`` (length ``m``, interval ``s``) uses the visual frames
``i, i+s, ..., i+(m-1)s`` and the tactile frames whose time stamps lie strictly between
``visual_times[i]`` and ``visual_times[i + m*s]``, every ``s``-th of them, the first ``2m``.
A window with fewer than ``2m`` such tactile frames is skipped and counted, never padded.

At a live camera frame ``k`` the newest complete window is therefore the one with
``i = k - m*s`` (see :func:`newest_window`).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping

import numpy as np

from graspstate.domain import TACTILE_PER_VISUAL


@dataclass(frozen=True)
class WindowSpec:
    """Window length ``m`` (visual frames; tactile gets ``2m``) and frame interval ``s``.

    The paper sweeps lengths 3-8 and intervals 1-3; any ``length >= 1`` and ``interval >= 1`` works.
    """

    length: int = 5
    interval: int = 1

    def __post_init__(self) -> None:
        for name in ("length", "interval"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"WindowSpec.{name} must be an integer >= 1, got {value!r}")

    @property
    def tactile_length(self) -> int:
        return TACTILE_PER_VISUAL * self.length

    @property
    def span(self) -> int:
        """Visual frames from the window start to its closing frame ``i + m*s`` (exclusive end)."""
        return self.length * self.interval

    @classmethod
    def from_dict(cls, data: Mapping) -> "WindowSpec":
        unknown = set(data) - {"length", "interval"}
        if unknown:
            raise ValueError(f"unknown WindowSpec field(s) {sorted(unknown)}: expected length, interval")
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

    def __len__(self) -> int:
        return len(self.starts)


def _as_times(times: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(times, dtype=np.float64).reshape(-1)
    if len(arr) > 1 and not np.all(np.diff(arr) > 0):
        raise ValueError(f"{what} time stamps must be strictly increasing")
    return arr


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
    m, s, n_tac = spec.length, spec.interval, spec.tactile_length
    if len(starts) and (starts.min() < 0 or starts.max() + spec.span >= len(vt)):
        raise IndexError(
            f"window start(s) out of range: a window of length {m} and interval {s} starting at i "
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
    return CaseWindows(starts, visual, tactile, int((~keep).sum()))


def case_windows(
    visual_times: np.ndarray, tactile_times: np.ndarray, spec: WindowSpec, start_offset: int = 0
) -> CaseWindows:
    """All windows of a case (step 1 over visual frames), starting no earlier than ``start_offset``.

    The offset skips the approach phase of a grasp, as the reference's per-object offsets do.
    """
    if start_offset < 0:
        raise ValueError(f"start_offset must be >= 0, got {start_offset}")
    last = len(visual_times) - 1 - spec.span  # the last start whose closing frame exists
    starts = np.arange(start_offset, last + 1, dtype=np.int64)
    return windows_at(visual_times, tactile_times, starts, spec)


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


def resolve_offset(offsets: int | Mapping[str, int] | None, object_name: str) -> int:
    """The start offset of one object from a single int or an ``{object: frames}`` map (missing → 0)."""
    if offsets is None:
        return 0
    value = offsets if isinstance(offsets, (int, np.integer)) else offsets.get(object_name, 0)
    if value < 0:
        raise ValueError(f"start offset for {object_name!r} must be >= 0, got {value}")
    return int(value)
