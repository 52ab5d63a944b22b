"""Wrist camera through OpenCV: a background grabber with capture time stamps, frames shaped like the dataset's.

``source`` is whatever ``cv2.VideoCapture`` opens: a device index (``0``, a USB camera), a file, or
a stream URL (the digital twin serves MJPEG over HTTP). Each frame is stamped with the wall clock
(epoch seconds) when the grab returned, converted BGR -> RGB, cropped (``crop``: ``"center"`` for
the centred square, ``[x, y, w, h]`` in pixels, or None) and resized to ``size`` with the training
loader's :func:`~graspstate.data.sources.resize_frame`, so live frames match the stored dataset
frames. When the capture fails the grabber reopens it with back-off.

``cv2`` is imported when the grabber starts: OpenCV belongs to the optional ``[rig]`` extra.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from graspstate.data.sources import resize_frame
from graspstate.hardware.transport import Backoff, RigError, Staleness


@dataclass(frozen=True)
class CameraFrame:
    frame: np.ndarray  # uint8 [size, size, 3] RGB
    time_s: float  # capture time stamp, epoch seconds
    index: int  # frames grabbed since start (gaps = frames the loop skipped)
    received: float  # time.monotonic() at the grab: how long the frame waited for the loop


def crop_frame(frame: np.ndarray, crop: str | Sequence[int] | None) -> np.ndarray:
    """``"center"``: the centred square; ``[x, y, w, h]``: that box; None: unchanged."""
    if crop is None:
        return frame
    h, w = frame.shape[:2]
    if crop == "center":
        s = min(h, w)
        y, x = (h - s) // 2, (w - s) // 2
        return frame[y:y + s, x:x + s]
    x, y, cw, ch = (int(v) for v in crop)
    if x < 0 or y < 0 or cw < 1 or ch < 1 or x + cw > w or y + ch > h:
        raise RigError(f"camera crop {list(crop)} lies outside the {w}x{h} frame")
    return frame[y:y + ch, x:x + cw]


class Camera:
    """Frames of ``source`` in order; :meth:`next_frame` hands each one to the loop once.

    Up to ``queue`` frames wait for the loop (a burst of frames is assessed in order, each on its
    own tick); older ones are dropped and counted as ``skipped``.
    """

    def __init__(self, source: int | str, size: int | None = 112, crop: str | Sequence[int] | None = "center",
                 backoff: Backoff | None = None, clock=time.time, queue: int = 3):
        if crop is not None and crop != "center" and len(crop) != 4:
            raise ValueError(f"camera crop must be 'center', [x, y, w, h] or None, got {crop!r}")
        self.source, self.size, self.crop = source, size, crop
        self.backoff = backoff or Backoff()
        self.clock, self._wall = Staleness(), clock
        self.counters = dict.fromkeys(("grabbed", "skipped", "failed_reads", "opens"), 0)
        self.last_error: str | None = None
        self._frames: deque[CameraFrame] = deque()
        self._queue = max(1, int(queue))
        self._seen_any = False
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self, wait_s: float | None = 5.0) -> "Camera":
        """Start grabbing; with ``wait_s``, RigError unless a frame arrives in time."""
        import cv2  # noqa: F401 - optional [rig] dependency, fail here with its name

        self._thread = threading.Thread(target=self._run, name=f"camera {self.source}", daemon=True)
        self._thread.start()
        if wait_s is not None:
            with self._cond:
                self._cond.wait_for(lambda: self._seen_any, timeout=wait_s)
            if not self._seen_any:
                self.close()
                raise RigError(f"camera {self.source!r}: no frame within {wait_s:.1f} s"
                               + (f" ({self.last_error})" if self.last_error else ""))
        return self

    def close(self) -> None:
        self._stop.set()
        with self._cond:
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=3.0)

    def __enter__(self) -> "Camera":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def age_s(self) -> float:
        return self.clock.age_s()

    def skip_pending(self) -> None:
        """Forget the frames waiting now (a new trial starts with the next one)."""
        with self._cond:
            self._frames.clear()

    def next_frame(self, timeout_s: float) -> CameraFrame | None:
        """The oldest frame not yet handed out, waiting up to ``timeout_s``; None if none came."""
        with self._cond:
            self._cond.wait_for(lambda: bool(self._frames) or self._stop.is_set(), timeout=timeout_s)
            return self._frames.popleft() if self._frames else None

    def _prepare(self, bgr: np.ndarray) -> np.ndarray:
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        rgb = crop_frame(rgb, self.crop)
        return resize_frame(rgb, self.size) if self.size else rgb

    def _run(self) -> None:
        import cv2

        index = 0
        while not self._stop.is_set():
            cap = cv2.VideoCapture(self.source)
            self.counters["opens"] += 1
            if not cap.isOpened():
                self.last_error = f"cv2.VideoCapture({self.source!r}) did not open"
                cap.release()
                self.backoff.wait(self._stop)
                continue
            self.backoff.reset()
            while not self._stop.is_set():
                ok, bgr = cap.read()
                stamp = self._wall()
                if not ok or bgr is None or bgr.ndim != 3:
                    self.counters["failed_reads"] += 1
                    self.last_error = "read failed"
                    break
                frame = CameraFrame(self._prepare(bgr), stamp, index, time.monotonic())
                index += 1
                self.counters["grabbed"] += 1
                self.clock.mark()
                with self._cond:
                    self._frames.append(frame)
                    while len(self._frames) > self._queue:
                        self._frames.popleft()
                        self.counters["skipped"] += 1
                    self._seen_any = True
                    self._cond.notify_all()
            cap.release()
            if not self._stop.is_set():
                self.backoff.wait(self._stop)
