"""The arm interface the loop uses (the paper's lift, stop, pose), on a UR via ``ur_rtde`` or on the twin.

The paper lifts 20 mm at 10 mm/s while the grasp is assessed, so :meth:`Arm.lift` starts a
straight-line move and returns at once; :meth:`Arm.stop` halts it (the grasp is not touched);
:meth:`Arm.pose` reads the tool pose (x, y, z in m, rotation vector in rad).

:class:`URArm` drives a UR3 through ``ur_rtde`` (``RTDEControlInterface.moveL(..., asynchronous=True)``,
``stopL``, ``RTDEReceiveInterface.getActualTCPPose``). ``rtde_control``/``rtde_receive`` are
imported in its constructor only (optional ``[rig]`` extra); tests pass mocked interfaces.

ur_rtde talks a UR controller's own protocol, which cannot be served by the twin, so the twin has
its own arm endpoint: :class:`TwinArmClient` speaks one JSON object per line over TCP
(``{"op": "lift", "dz_mm": 20, "speed_mm_s": 10}`` -> ``{"ok": true, ...}``). The twin's endpoint
also stands in for the operator (``reset`` places the next object, ``end`` finishes a trial and
returns the simulator's ground truth), which only the twin has.
"""

from __future__ import annotations

import json
import socket
import threading
import time
from typing import Any, Callable, Protocol

from graspstate.hardware.transport import Backoff, RigError, Staleness


class Arm(Protocol):
    def lift(self, dz_mm: float = 20.0, speed_mm_s: float = 10.0, at: float | None = None) -> None: ...
    def stop(self) -> None: ...
    def pose(self) -> list[float]: ...
    def close(self) -> None: ...


def _check_lift(dz_mm: float, speed_mm_s: float) -> None:
    if not 0 < dz_mm <= 200 or not 0 < speed_mm_s <= 250:
        raise ValueError(f"lift of {dz_mm} mm at {speed_mm_s} mm/s: expected 0-200 mm at 0-250 mm/s")


class URArm:
    """A UR arm at ``host`` through ur_rtde (``control``/``receive``: injected interfaces for tests)."""

    def __init__(self, host: str, control: Any = None, receive: Any = None, acceleration_m_s2: float = 0.5):
        if control is None or receive is None:
            try:
                import rtde_control
                import rtde_receive
            except ImportError as exc:
                raise RigError("the UR arm needs ur_rtde (pip install 'graspstate[rig]')") from exc
            try:
                control = control or rtde_control.RTDEControlInterface(host)
                receive = receive or rtde_receive.RTDEReceiveInterface(host)
            except RuntimeError as exc:
                raise RigError(f"UR arm at {host}: cannot connect through RTDE ({exc})") from exc
        self.host, self.control, self.receive = host, control, receive
        self.acceleration = acceleration_m_s2
        self.counters = dict.fromkeys(("lifts", "stops", "reconnects"), 0)
        self.last_error: str | None = None

    def _ensure(self) -> None:
        for iface in (self.control, self.receive):
            if not iface.isConnected():
                self.counters["reconnects"] += 1
                if not iface.reconnect():
                    raise RigError(f"UR arm at {self.host}: RTDE connection lost and reconnect failed")

    def pose(self) -> list[float]:
        self._ensure()
        return [float(v) for v in self.receive.getActualTCPPose()]

    def lift(self, dz_mm: float = 20.0, speed_mm_s: float = 10.0, at: float | None = None) -> None:
        """Start a straight lift of ``dz_mm`` at ``speed_mm_s`` (at epoch time ``at``, or now);
        returns while the arm moves."""
        _check_lift(dz_mm, speed_mm_s)
        target = self.pose()
        target[2] += dz_mm / 1000.0
        delay = 0.0 if at is None else at - time.time()
        if delay > 0:  # the loop sends the lift up to a camera tick ahead: start it on time, off the loop
            timer = threading.Timer(delay, self._move, args=(target, speed_mm_s))
            timer.daemon = True
            timer.start()
        else:
            self._move(target, speed_mm_s)

    def _move(self, target: list[float], speed_mm_s: float) -> None:
        if not self.control.moveL(target, speed_mm_s / 1000.0, self.acceleration, True):
            self.last_error = f"UR arm at {self.host}: moveL to {target} refused"
            raise RigError(self.last_error)
        self.counters["lifts"] += 1

    def moving(self) -> bool:
        return self.control.getAsyncOperationProgress() >= 0

    def stop(self) -> None:
        self.control.stopL(self.acceleration * 2)
        self.counters["stops"] += 1

    def close(self) -> None:
        for iface in (self.control, self.receive):
            try:
                iface.disconnect()
            except Exception:  # noqa: BLE001 - best effort on shutdown
                pass


class TwinArmClient:
    """The twin's arm (and operator) endpoint: one JSON request and one JSON reply per line."""

    def __init__(self, host: str, port: int, timeout_s: float = 3.0, backoff: Backoff | None = None):
        self.host, self.port, self.timeout_s = host, int(port), timeout_s
        self.backoff = backoff or Backoff()
        self.clock = Staleness()
        self.counters = dict.fromkeys(("requests", "reconnects", "lifts", "stops"), 0)
        self._sock: socket.socket | None = None
        self._file = None
        self._lock = threading.Lock()

    def connect(self) -> "TwinArmClient":
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as exc:
            raise RigError(f"twin arm at {self.host}:{self.port}: unreachable ({exc})") from exc
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._file = self._sock.makefile("rwb")
        return self

    def request(self, op: str, **fields) -> dict:
        """Send one request; reconnects once after a back-off if the connection broke."""
        with self._lock:
            for attempt in (0, 1):
                try:
                    if self._file is None:
                        self.connect()
                    self._file.write(json.dumps({"op": op, **fields}).encode() + b"\n")
                    self._file.flush()
                    line = self._file.readline()
                    if not line:
                        raise ConnectionError("connection closed by the twin")
                    break
                except (OSError, ConnectionError) as exc:
                    self._drop()
                    if attempt:
                        raise RigError(f"twin arm at {self.host}:{self.port}: {op} failed ({exc})") from exc
                    self.counters["reconnects"] += 1
                    self.backoff.wait()
            self.counters["requests"] += 1
            self.clock.mark()
        try:
            reply = json.loads(line)
        except json.JSONDecodeError as exc:
            raise RigError(f"twin arm at {self.host}:{self.port}: reply to {op} is not JSON ({exc})") from exc
        if not reply.get("ok"):
            raise RigError(f"twin arm at {self.host}:{self.port}: {op} refused: {reply.get('error', reply)}")
        return reply

    def lift(self, dz_mm: float = 20.0, speed_mm_s: float = 10.0, at: float | None = None) -> None:
        """The twin starts the lift at epoch time ``at`` on its trial clock (or at its next step)."""
        _check_lift(dz_mm, speed_mm_s)
        self.request("lift", dz_mm=dz_mm, speed_mm_s=speed_mm_s, at=at)
        self.counters["lifts"] += 1

    def stop(self) -> None:
        self.request("stop")
        self.counters["stops"] += 1

    def pose(self) -> list[float]:
        return [float(v) for v in self.request("pose")["pose"]]

    def _drop(self) -> None:
        for thing in (self._file, self._sock):
            try:
                if thing is not None:
                    thing.close()
            except OSError:
                pass
        self._file = self._sock = None

    def close(self) -> None:
        with self._lock:
            self._drop()


ArmFactory = Callable[[], Arm]
