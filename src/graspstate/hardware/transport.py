"""What every rig transport shares: one error type, reconnect back-off and a staleness clock.

A transport (XELA websocket, RG2 Modbus, arm, camera) owns one connection to one device. The live
loop needs the same three things from each: a clear error when the device cannot be used
(:class:`RigError`, raised before any motion), a bounded retry schedule when a connection drops
(:class:`Backoff`), and how old the newest data is (:class:`Staleness`), so it never adjusts the
grasp on stale data.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass


class RigError(RuntimeError):
    """A device is unreachable, busy or misbehaving; the message names the device and its address."""


@dataclass
class Backoff:
    """Exponential reconnect delays: ``first_s``, doubling up to ``max_s``; :meth:`reset` on success."""

    first_s: float = 0.05
    max_s: float = 1.0

    def __post_init__(self) -> None:
        if not 0 < self.first_s <= self.max_s:
            raise ValueError(f"Backoff: need 0 < first_s <= max_s, got {self.first_s}, {self.max_s}")
        self._next = self.first_s

    def next_delay(self) -> float:
        delay, self._next = self._next, min(self._next * 2.0, self.max_s)
        return delay

    def reset(self) -> None:
        self._next = self.first_s

    def wait(self, stop: threading.Event | None = None) -> bool:
        """Sleep the next delay (woken early by ``stop``); False when ``stop`` was set."""
        delay = self.next_delay()
        if stop is None:
            time.sleep(delay)
            return True
        return not stop.wait(delay)


class Staleness:
    """Monotonic age of the newest datum; thread-safe (set by a reader thread, read by the loop)."""

    def __init__(self, clock=time.monotonic):
        self._clock, self._last = clock, None
        self._lock = threading.Lock()

    def mark(self) -> None:
        with self._lock:
            self._last = self._clock()

    def age_s(self) -> float:
        """Seconds since the last :meth:`mark` (infinite before the first)."""
        with self._lock:
            return float("inf") if self._last is None else self._clock() - self._last

    def stale(self, limit_s: float) -> bool:
        return self.age_s() > limit_s
