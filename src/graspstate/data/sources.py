"""Frame sources for one case: decode-on-demand from the JPGs (the reference's way, and the
baseline of the cache benchmark). The packed cache (:mod:`graspstate.data.cache`) offers the same
interface from memory-mapped arrays.

Every source returns frames channel-first (``[3, k, H, W]``, the layout of the model input, so
serving a window is one contiguous conversion) with visual frames already resized to the model's
square image size through :func:`load_visual`, so the JPG path and the cache yield identical arrays.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Protocol

import numpy as np
from PIL import Image

from graspstate.data.layout import (
    TACTILE_DIR,
    VISUAL_DIR,
    DataFormatError,
    CaseRef,
    case_csv_path,
    case_time_stamps,
    read_image,
    read_tactile_csv,
)
from graspstate.data.validate import CaseCheck, check_case
from graspstate.data.windows import tactile_clock
from graspstate.domain import TAXEL_GRID


class CaseSource(Protocol):
    """What a dataset needs from a case: time stamps and frames by index."""

    ref: CaseRef
    visual_times: np.ndarray
    tactile_times: np.ndarray
    nominal_times: bool

    def visual(self, idx: np.ndarray) -> np.ndarray: ...  # uint8 [3, k, S, S]

    def tactile(self, idx: np.ndarray) -> np.ndarray: ...  # uint8 [3, k, 4, 4]

    def all_frames(self) -> tuple[np.ndarray, np.ndarray]: ...  # every frame, channel-first


TACTILE_FORCES = "tactile_forces.npy"  # a generated case's true taxel forces, one [4, 4, 3] per tactile frame


def load_tactile_forces(ref: CaseRef, count: int) -> np.ndarray:
    """A generated case's true taxel forces (float32 [count, 4, 4, 3], N; memory-mapped), for
    re-encoding its tactile stream (``sim.sensors.PadRedraw``); recorded cases have none."""
    path = ref.path / TACTILE_FORCES
    if not path.is_file():
        raise DataFormatError(path, "missing: the true taxel forces exist only for cases made by `graspstate simulate`, "
                              "and re-encoding the tactile stream (tactile_redraw) needs them")
    forces = np.load(path, mmap_mode="r", allow_pickle=False)
    if forces.shape != (count, *TAXEL_GRID, 3):
        raise DataFormatError(path, f"shape {forces.shape}, expected ({count}, {TAXEL_GRID[0]}, {TAXEL_GRID[1]}, 3): "
                              "one [4, 4, 3] force array per tactile frame")
    return forces


def channel_first(frames: np.ndarray) -> np.ndarray:
    """``[k, H, W, 3]`` → contiguous ``[3, k, H, W]``."""
    return np.ascontiguousarray(np.moveaxis(frames, -1, 0))


def resize_frame(frame: np.ndarray, size: int) -> np.ndarray:
    """A uint8 [H, W, 3] frame as [size, size, 3] (bilinear), untouched when already that size."""
    if frame.shape[:2] == (size, size):
        return frame
    return np.asarray(Image.fromarray(frame).resize((size, size), Image.BILINEAR))


def load_visual(path: Path, size: int) -> np.ndarray:
    """Decode a camera JPG and resize it to the model's square image size."""
    return resize_frame(read_image(path), size)


def checked_case(ref: CaseRef, tactile_csv: os.PathLike | str | None) -> CaseCheck:
    """Structural check of a case for loading (headers only); raises ``BrokenCaseError``."""
    check = check_case(ref.path, decode=False, tactile_csv=tactile_csv, require_visual=True)
    check.raise_if_broken()
    return check


class JpgCase:
    """Decodes the JPGs of the requested frames on every access (no state besides file names)."""

    def __init__(self, ref: CaseRef, image_size: int, tactile_csv: os.PathLike | str | None = None,
                 check: CaseCheck | None = None):
        check = check or checked_case(ref, tactile_csv)
        self.ref, self.image_size = ref, image_size
        self._visual_files = [ref.path / VISUAL_DIR / f"{i}.jpg" for i in range(check.visual.count)]
        self._tactile_frames: np.ndarray | None = None
        self._forces: np.ndarray | None = None
        self._tactile_files: list[Path] = []
        if check.tactile_source == "csv":
            csv = read_tactile_csv(case_csv_path(ref.path, tactile_csv))
            self._tactile_frames, tactile_times = csv.frames_uint8(), csv.times
        else:
            self._tactile_files = [ref.path / TACTILE_DIR / f"{i}.jpg" for i in range(check.tactile.count)]
            tactile_times = check.tactile.times
        self.visual_times, self.tactile_times, self.nominal_times = case_time_stamps(
            check.visual.times, check.visual.count, tactile_times, check.tactile.count)

    def visual(self, idx: np.ndarray) -> np.ndarray:
        return channel_first(np.stack([load_visual(self._visual_files[i], self.image_size) for i in idx]))

    def tactile(self, idx: np.ndarray) -> np.ndarray:
        if self._tactile_frames is None:  # decoded once: a case's taxel frames are a few kB
            self._tactile_frames = np.stack([read_image(p, TAXEL_GRID) for p in self._tactile_files])
        return channel_first(self._tactile_frames[idx])

    def all_frames(self) -> tuple[np.ndarray, np.ndarray]:
        return (self.visual(np.arange(len(self.visual_times))), self.tactile(np.arange(len(self.tactile_times))))

    def tactile_forces(self) -> np.ndarray:
        if self._forces is None:
            self._forces = load_tactile_forces(self.ref, len(self.tactile_times))
        return self._forces


def is_tactile_only(ref: CaseRef) -> bool:
    """A raw-tactile CSV case without a camera stream (no ``visual/``, a ``tactile_raw/<case>.csv``)."""
    return not (ref.path / VISUAL_DIR).exists() and case_csv_path(ref.path).is_file()


class CsvCase:
    """A tactile-only case read from its raw-tactile CSV: no visual frames (``visual`` gives
    ``[3, k, 0, 0]``), windows on the tactile clock (:func:`graspstate.data.windows.tactile_clock`)."""

    def __init__(self, ref: CaseRef):
        check_case(ref.path, decode=False).raise_if_broken()
        csv = read_tactile_csv(case_csv_path(ref.path))
        if csv.object != ref.object or csv.case != ref.name:
            raise DataFormatError(case_csv_path(ref.path), f"rows name {csv.object}/{csv.case}, "
                                  f"expected {ref.object}/{ref.folder} (the folder holding the CSV)")
        self.ref = ref
        self._tactile = csv.frames_uint8()
        self.tactile_times = csv.times
        self.visual_times = tactile_clock(csv.times)
        self.nominal_times = False

    def visual(self, idx: np.ndarray) -> np.ndarray:
        return np.zeros((3, len(idx), 0, 0), dtype=np.uint8)

    def tactile(self, idx: np.ndarray) -> np.ndarray:
        return channel_first(self._tactile[idx])

    def all_frames(self) -> tuple[np.ndarray, np.ndarray]:
        return np.zeros((3, 0, 0, 0), dtype=np.uint8), self.tactile(np.arange(len(self.tactile_times)))


def tactile_stream(ref: CaseRef) -> tuple[np.ndarray, np.ndarray]:
    """A case's tactile frames (uint8 [N, 4, 4, 3]) and their time stamps (ms), from its CSV when it
    has no camera stream, else from its tactile JPGs (for statistics; no visual frames are read)."""
    if is_tactile_only(ref):
        csv = read_tactile_csv(case_csv_path(ref.path))
        return csv.frames_uint8(), csv.times
    check = check_case(ref.path, decode=False)
    check.raise_if_broken()
    if check.tactile_source == "csv":
        csv = read_tactile_csv(case_csv_path(ref.path))
        return csv.frames_uint8(), csv.times
    frames = np.stack([read_image(ref.path / TACTILE_DIR / f"{i}.jpg", TAXEL_GRID) for i in range(check.tactile.count)])
    _, times, _ = case_time_stamps(check.visual.times if check.visual else None, check.visual.count if check.visual else 0,
                                   check.tactile.times, check.tactile.count)
    return frames, times
