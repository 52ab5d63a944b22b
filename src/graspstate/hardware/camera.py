"""Wrist camera through OpenCV: a background grabber with capture time stamps, frames shaped like the dataset's.

``source`` is whatever ``cv2.VideoCapture`` opens: a device index (``0``, a USB camera), a file, or
a stream URL (the digital twin serves MJPEG over HTTP). ``reader="mjpeg"`` reads an MJPEG-over-HTTP
stream part by part and decodes each with ``cv2.imdecode`` instead (see :func:`_mjpeg_http_frames`). Each frame is stamped with the wall clock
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
from typing import Iterator, Sequence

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
                 backoff: Backoff | None = None, clock=time.time, queue: int = 3, reader: str = "videocapture"):
        if crop is not None and crop != "center" and len(crop) != 4:
            raise ValueError(f"camera crop must be 'center', [x, y, w, h] or None, got {crop!r}")
        if reader not in ("videocapture", "mjpeg"):
            raise ValueError(f"camera reader must be 'videocapture' or 'mjpeg' (HTTP multipart JPEG), got {reader!r}")
        self.source, self.size, self.crop, self.reader = source, size, crop, reader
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
        index = 0
        while not self._stop.is_set():
            self.counters["opens"] += 1
            try:
                for bgr in self._frames_from_source():
                    stamp = self._wall()
                    if self._stop.is_set():
                        break
                    self._push(CameraFrame(self._prepare(bgr), stamp, index, time.monotonic()))
                    index += 1
                    self.backoff.reset()
            except (OSError, ValueError) as exc:
                self.last_error = f"{type(exc).__name__}: {exc}"
            if not self._stop.is_set():
                self.counters["failed_reads"] += 1
                self.backoff.wait(self._stop)

    def _push(self, frame: CameraFrame) -> None:
        self.counters["grabbed"] += 1
        self.clock.mark()
        with self._cond:
            self._frames.append(frame)
            while len(self._frames) > self._queue:
                self._frames.popleft()
                self.counters["skipped"] += 1
            self._seen_any = True
            self._cond.notify_all()

    def _frames_from_source(self) -> Iterator[np.ndarray]:
        """BGR frames until the source fails or ends (then the grabber reopens it)."""
        import cv2

        if self.reader == "mjpeg":
            yield from _mjpeg_http_frames(self.source, self._stop)
            return
        cap = cv2.VideoCapture(self.source)
        try:
            if not cap.isOpened():
                raise OSError(f"cv2.VideoCapture({self.source!r}) did not open")
            while not self._stop.is_set():
                ok, bgr = cap.read()
                if not ok or bgr is None or bgr.ndim != 3:
                    raise OSError("read failed")
                yield bgr
        finally:
            cap.release()


def _mjpeg_http_frames(url: str, stop: threading.Event, timeout_s: float = 2.0) -> Iterator[np.ndarray]:
    """The parts of a ``multipart/x-mixed-replace`` JPEG stream, decoded with ``cv2.imdecode``.

    ``cv2.VideoCapture`` opens such a stream too, but through FFmpeg's MJPEG decoder, whose
    chroma upsampling differs from libjpeg's (measured on the twin's 48 px frames: up to 42 grey
    levels on 84 % of the values); ``cv2.imdecode`` is libjpeg-turbo, as PIL, so frames arrive as
    the dataset's decoder reads them."""
    import urllib.request

    import cv2

    with urllib.request.urlopen(url, timeout=timeout_s) as stream:
        while not stop.is_set():
            line = stream.readline()
            if not line:
                raise OSError("the stream ended")
            if not line.startswith(b"--"):
                continue
            length = None
            while True:  # part headers
                header = stream.readline()
                if not header:
                    raise OSError("the stream ended inside a part's headers")
                if header in (b"\r\n", b"\n"):
                    break
                name, _, value = header.decode("latin-1").partition(":")
                if name.strip().lower() == "content-length":
                    length = int(value.strip())
            if length is None:
                raise ValueError("an MJPEG part without Content-Length")
            data = stream.read(length)
            bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
            if bgr is None:
                raise ValueError("a part that is not a JPEG")
            yield bgr
