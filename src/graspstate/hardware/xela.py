"""XELA uSkin adapter: parse the vendor server's websocket JSON and feed tactile frames to the assessor.

The XELA server (default port 5000) first sends a welcome message, then one message per sample
with a counter and one entry per sensor (DESIGN.md §6)::

    {"message": 812, "time": 1564556608.937,
     "1": {"time": 1564556608.935, "model": "XR1944", "taxels": 16,
           "data": "7F12,8034,...", "calibrated": [0.01, -0.02, 0.30, ...]}}

``data`` holds 3 raw ~16-bit counts per taxel in x, y, z order, as hexadecimal (comma-separated
tokens or a contiguous run of 4-digit groups); taxels are numbered row by row. ``calibrated`` may
be a list of floats, ``[]`` or ``null`` (both: not calibrated). One server can carry sensors of
different taxel counts (e.g. a 4x4 and a 4x6 pad): each entry is parsed with its own count, and
only the feed that uses a sensor checks it is this rig's 4x4 pad. This module only parses and
converts: the websocket client is :mod:`graspstate.hardware.xela_client`.

The GSA layout stores a tactile frame as 4x4 RGB pixels (R, G, B = x, y, z). The real recordings
encode every axis as a magnitude from a zero floor, clipped to 0-255, with the normal load on the
strongest channel (``graspstate fit-sensor``; the simulator writes the same,
:func:`graspstate.domain.counts_to_pixels`). How the dataset's authors mapped the pad's counts to
pixels is not documented, so :class:`TactileEncoder` makes it explicit: the magnitude of counts
minus a baseline (the unloaded pad, learnt from the first frames), ``axes`` choosing which raw axis
feeds R, G and B (default ``(2, 0, 1)``: the XELA's normal z on R, as the real recordings carry
the load on x), divided by ``counts_per_pixel``. Its parameters must match how the training data
were encoded.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from graspstate.domain import TAXEL_GRID, TAXELS, counts_to_pixels


class XelaMessageError(ValueError):
    """A message is not what the XELA server sends; the message says which field and why."""


@dataclass(frozen=True)
class XelaReading:
    """One sensor's sample: raw counts [16, 3] (x, y, z) and the calibrated values if sent."""

    sensor: str
    time_s: float
    model: str
    counts: np.ndarray  # int64 [taxels, 3]
    calibrated: np.ndarray | None  # float64 [taxels, 3]; None when the server sent [] or null
    counter: int

    @property
    def taxels(self) -> int:
        return int(self.counts.shape[0])


def _hex_values(data: Any, where: str) -> list[int]:
    if not isinstance(data, str) or not data.strip():
        raise XelaMessageError(f"{where}.data: expected a hex string, got {data!r}")
    text = data.strip()
    tokens = [t for t in text.replace(" ", ",").split(",") if t] if "," in text or " " in text else \
        [text[i:i + 4] for i in range(0, len(text), 4)]
    try:
        return [int(t, 16) for t in tokens]
    except ValueError as exc:
        raise XelaMessageError(f"{where}.data: not hexadecimal ({exc})") from None


def parse_message(message: str | bytes | dict) -> list[XelaReading]:
    """All sensor readings of one server message; the welcome message (no sensors) gives ``[]``."""
    if isinstance(message, (str, bytes)):
        try:
            message = json.loads(message)
        except json.JSONDecodeError as exc:
            raise XelaMessageError(f"not JSON: {exc}") from None
    if not isinstance(message, dict):
        raise XelaMessageError(f"expected a JSON object, got {type(message).__name__}")
    if message.get("message") == "Welcome" or "message" not in message:
        if any(isinstance(v, dict) and "data" in v for v in message.values()):
            raise XelaMessageError("sensor entries without a 'message' counter")
        return []
    counter = message["message"]
    if isinstance(counter, bool) or not isinstance(counter, int):
        raise XelaMessageError(f"message: expected an integer counter, got {counter!r}")
    readings = []
    for key, entry in message.items():
        if not (isinstance(entry, dict) and "data" in entry):
            continue
        where = f"sensor {key!r}"
        values = _hex_values(entry["data"], where)
        taxels = entry.get("taxels", len(values) // 3 if len(values) % 3 == 0 else TAXELS)
        if isinstance(taxels, bool) or not isinstance(taxels, int) or taxels < 1:
            raise XelaMessageError(f"{where}.taxels: expected a positive integer, got {taxels!r}")
        if len(values) != 3 * taxels:
            raise XelaMessageError(f"{where}.data: {len(values)} values, expected {3 * taxels} (x, y, z per taxel)")
        calibrated = entry.get("calibrated")
        if calibrated is not None and not isinstance(calibrated, list):
            raise XelaMessageError(f"{where}.calibrated: expected a list of numbers, [] or null, got {type(calibrated).__name__}")
        if calibrated == []:
            calibrated = None  # the server sends [] when the sensor has no calibration
        if calibrated is not None:
            try:
                calibrated = np.asarray(calibrated, dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                raise XelaMessageError(f"{where}.calibrated: expected numbers") from None
            if calibrated.size != 3 * taxels:
                raise XelaMessageError(f"{where}.calibrated: {calibrated.size} values, expected {3 * taxels}")
            calibrated = calibrated.reshape(taxels, 3)
        t = entry.get("time", message.get("time"))
        if not isinstance(t, (int, float)) or isinstance(t, bool):
            raise XelaMessageError(f"{where}.time: expected a number (epoch seconds), got {t!r}")
        readings.append(XelaReading(str(key), float(t), str(entry.get("model", "")),
                                    np.asarray(values, dtype=np.int64).reshape(taxels, 3), calibrated, counter))
    return readings


@dataclass
class TactileEncoder:
    """Raw counts -> GSA tactile pixels (uint8 [4, 4, 3]); see the module docstring.

    ``counts_per_pixel``: counts per pixel step for x, y, z. The first ``baseline_frames`` readings
    (pad unloaded) set the baseline; until then :meth:`encode` returns None.
    """

    counts_per_pixel: tuple[float, float, float] = (16.0, 8.0, 8.0)
    baseline_frames: int = 10
    axes: tuple[int, int, int] = (2, 0, 1)  # raw axis (x 0, y 1, z 2) written to R, G, B

    def __post_init__(self) -> None:
        if sorted(self.axes) != [0, 1, 2]:
            raise ValueError(f"axes must be a permutation of (0, 1, 2), got {self.axes!r}")
        if len(self.counts_per_pixel) != 3 or min(self.counts_per_pixel) <= 0:
            raise ValueError(f"counts_per_pixel must be three numbers > 0, got {self.counts_per_pixel!r}")
        if self.baseline_frames < 1:
            raise ValueError(f"baseline_frames must be >= 1, got {self.baseline_frames}")
        self._sum = np.zeros((TAXELS, 3))
        self._seen = 0

    @property
    def ready(self) -> bool:
        return self._seen >= self.baseline_frames

    def encode(self, counts: np.ndarray) -> np.ndarray | None:
        counts = np.asarray(counts, dtype=np.float64)
        if counts.size != 3 * TAXELS:
            raise XelaMessageError(f"{counts.size // 3} taxels; this rig's pad has {TAXELS} (4x4)")
        counts = counts.reshape(TAXELS, 3)
        if not self.ready:
            self._sum += counts
            self._seen += 1
            return None
        load = np.abs(counts - self._sum / self._seen)[:, list(self.axes)]
        return counts_to_pixels(load / np.asarray(self.counts_per_pixel)).reshape(*TAXEL_GRID, 3)


class CounterGaps:
    """Counts server messages that never arrived, from gaps in the ``message`` counter.

    A counter that goes backwards means the server restarted: a new sequence, not a gap.
    """

    def __init__(self) -> None:
        self.last: int | None = None
        self.missed = 0

    def see(self, counter: int) -> int:
        """Record ``counter``; returns how many messages were missed just before it."""
        gap = counter - self.last - 1 if self.last is not None and counter > self.last + 1 else 0
        self.missed += gap
        self.last = counter
        return gap


class XelaFeed:
    """Routes one sensor's readings from raw server messages into an assessor's tactile stream.

    Time stamps are converted from the server's epoch seconds to the assessor's unit
    (``units_per_second``, 1000 for epoch milliseconds as in the GSA data).
    """

    def __init__(self, assessor, encoder: TactileEncoder | None = None, sensor: str = "1",
                 units_per_second: float = 1000.0):
        self.assessor, self.encoder, self.sensor = assessor, encoder or TactileEncoder(), sensor
        self.units_per_second = units_per_second
        self.gaps = CounterGaps()  # messages the server sent that never arrived

    @property
    def missed(self) -> int:
        return self.gaps.missed

    def on_message(self, message: str | bytes | dict) -> int:
        """Handle one message; returns the number of frames pushed (0 or 1)."""
        for reading in parse_message(message):
            if reading.sensor != self.sensor:
                continue
            self.gaps.see(reading.counter)
            frame = self.encoder.encode(reading.counts)
            if frame is None:
                return 0
            self.assessor.push_tactile(frame, reading.time_s * self.units_per_second)
            return 1
        return 0
