"""XELA uSkin websocket client: a background reader with reconnect, counters and a staleness clock.

The vendor server (DESIGN.md §6) greets with a ``Welcome`` message and then streams one JSON
message per sample. The reader thread parses each with :func:`~graspstate.hardware.xela.parse_message`
and keeps the readings of one sensor in a bounded queue for the loop to :meth:`XelaClient.drain`.
A malformed message is counted and skipped (``counters["malformed"]``, the last error kept); gaps
in the message counter are counted as ``missed``. When the connection drops the reader reconnects
with exponential back-off; :attr:`XelaClient.connected` and :meth:`XelaClient.age_s` tell the
loop whether it still has live tactile data.

``websockets`` is imported when a client starts, not at module import: it belongs to the optional
``[rig]`` extra, and the parsing code above it must stay usable without it.
"""

from __future__ import annotations

import threading
import time
from collections import deque

from graspstate.hardware.transport import Backoff, RigError, Staleness
from graspstate.hardware.xela import CounterGaps, XelaMessageError, XelaReading, parse_message


class XelaClient:
    """Readings of sensor ``sensor`` from the server at ``url`` (e.g. ``ws://192.168.0.10:5000``)."""

    def __init__(self, url: str, sensor: str = "1", backoff: Backoff | None = None,
                 open_timeout_s: float = 2.0, max_buffer: int = 2048):
        self.url, self.sensor = url, str(sensor)
        self.backoff = backoff or Backoff()
        self.open_timeout_s = open_timeout_s
        self.clock = Staleness()
        self.gaps = CounterGaps()
        self.counters = dict.fromkeys(("messages", "readings", "malformed", "other_sensors", "connects", "dropped"), 0)
        self.welcomed = False  # the server's Welcome message arrived
        self.last_error: str | None = None
        self._queue: deque[XelaReading] = deque(maxlen=max_buffer)
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self._newest_time = float("-inf")
        self._stop = threading.Event()
        self._connected = threading.Event()
        self._ws = None
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    def start(self, wait_s: float | None = 2.0) -> "XelaClient":
        """Start the reader; with ``wait_s``, raise :class:`RigError` unless a reading arrives in time."""
        import websockets.sync.client  # noqa: F401 - optional [rig] dependency, fail here with its name

        self._thread = threading.Thread(target=self._run, name=f"xela {self.url}", daemon=True)
        self._thread.start()
        if wait_s is not None and not self.wait_for_data(wait_s):
            self.close()
            raise RigError(f"XELA server {self.url}: no reading of sensor {self.sensor!r} within {wait_s:.1f} s"
                           + (f" ({self.last_error})" if self.last_error else ""))
        return self

    def wait_for_data(self, timeout_s: float) -> bool:
        """True once a reading of this sensor arrived (within ``timeout_s`` from now)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if self.clock.age_s() < timeout_s:
                return True
            self._stop.wait(0.005)
        return False

    def close(self) -> None:
        self._stop.set()
        ws = self._ws
        if ws is not None:
            try:
                ws.close()
            except Exception:  # noqa: BLE001 - closing a broken socket
                pass
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def __enter__(self) -> "XelaClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ loop side
    @property
    def connected(self) -> bool:
        return self._connected.is_set()

    @property
    def missed(self) -> int:
        return self.gaps.missed

    def age_s(self) -> float:
        """Seconds since the last reading of this sensor arrived."""
        return self.clock.age_s()

    def wait_for_stamp(self, t_s: float, timeout_s: float) -> bool:
        """Wait until a reading stamped at or after ``t_s`` (server epoch s) has arrived: a camera
        frame and the tactile samples before it travel on different sockets, so the loop waits
        this long for the pad to catch up before it assesses the frame."""
        with self._arrived:
            return self._arrived.wait_for(lambda: self._newest_time >= t_s or self._stop.is_set(), timeout=timeout_s) \
                and self._newest_time >= t_s

    def drain(self) -> list[XelaReading]:
        """Every reading received since the last call, oldest first."""
        with self._lock:
            out = list(self._queue)
            self._queue.clear()
        return out

    # ------------------------------------------------------------------ reader thread
    def _run(self) -> None:
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        while not self._stop.is_set():
            try:
                with connect(self.url, open_timeout=self.open_timeout_s, compression=None, proxy=None) as ws:
                    self._ws = ws
                    self._connected.set()
                    self.counters["connects"] += 1
                    self.backoff.reset()
                    for message in ws:
                        self._handle(message)
                        if self._stop.is_set():
                            break
            except (OSError, WebSocketException, TimeoutError) as exc:
                self.last_error = f"{type(exc).__name__}: {exc}"
            finally:
                self._ws = None
                self._connected.clear()
            if not self._stop.is_set():
                self.backoff.wait(self._stop)

    def _handle(self, message: str | bytes) -> None:
        self.counters["messages"] += 1
        try:
            readings = parse_message(message)
        except XelaMessageError as exc:
            self.counters["malformed"] += 1
            self.last_error = f"malformed message: {exc}"
            return
        if not readings:
            self.welcomed = True  # Welcome (or a message without sensors)
            return
        self.gaps.see(readings[0].counter)  # one counter per message, whichever sensors it carries
        for reading in readings:
            if reading.sensor != self.sensor:
                self.counters["other_sensors"] += 1
                continue
            with self._arrived:
                if len(self._queue) == self._queue.maxlen:
                    self.counters["dropped"] += 1
                self._queue.append(reading)
                self._newest_time = max(self._newest_time, reading.time_s)
                self._arrived.notify_all()
            self.counters["readings"] += 1
            self.clock.mark()
