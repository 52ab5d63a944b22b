"""OnRobot RG2 over Modbus TCP (``pymodbus`` client): grip with fingertip offset, busy wait, stop, state.

The register map and its encoding are :mod:`graspstate.hardware.rg2`'s; this module owns the
socket. :meth:`RG2Client.connect` raises :class:`RigError` when the Compute Box is unreachable or
stays busy (a clear error before any motion). Commands are clamped to the gripper's limits before
they are sent. The RG2 ignores a grip while busy, so :meth:`RG2Client.grip` waits for the busy bit
to clear (``wait_s``) or reports that it did not send. Every request retries once over a fresh
connection after a back-off, and :attr:`RG2Client.clock` is the age of the last good reply.

``pymodbus`` is imported in :meth:`RG2Client.connect`, not at module import: it belongs to the
optional ``[rig]`` extra.
"""

from __future__ import annotations

import time

from graspstate.domain import GripperCommand, GripperLimits
from graspstate.hardware import rg2
from graspstate.hardware.transport import Backoff, RigError, Staleness


class RG2Client:
    """One Compute Box at ``host:port``, device (unit) id ``unit``."""

    def __init__(self, host: str, port: int = rg2.PORT, unit: int = rg2.UNIT_ID,
                 limits: GripperLimits | None = None, fingertip_offset: bool = True,
                 timeout_s: float = 1.0, busy_timeout_s: float = 5.0, backoff: Backoff | None = None):
        self.host, self.port, self.unit = host, int(port), int(unit)
        self.limits = limits or GripperLimits()
        self.control = rg2.CONTROL_GRIP_OFFSET if fingertip_offset else rg2.CONTROL_GRIP
        self.timeout_s, self.busy_timeout_s = timeout_s, busy_timeout_s
        self.backoff = backoff or Backoff()
        self.clock = Staleness()
        self.counters = dict.fromkeys(("grips", "stops", "reads", "deferred_busy", "reconnects", "errors"), 0)
        self.last_command: GripperCommand | None = None
        self._client = None

    @property
    def address(self) -> str:
        return f"RG2 at {self.host}:{self.port} (unit {self.unit})"

    # ------------------------------------------------------------------ connection
    def connect(self) -> rg2.RG2State:
        """Open the connection and read the state; RigError if unreachable, in a safety state or busy."""
        from pymodbus.client import ModbusTcpClient

        self._client = ModbusTcpClient(self.host, port=self.port, timeout=self.timeout_s, retries=0,
                                       reconnect_delay=0)
        if not self._client.connect():
            raise RigError(f"{self.address}: unreachable (no Modbus TCP connection within {self.timeout_s:.1f} s)")
        state = self.state()
        if state.safety_bits:
            raise RigError(f"{self.address}: safety status bits {state.safety_bits:#x} set; clear them on the Compute Box")
        if state.busy and not self.wait_idle(self.busy_timeout_s):
            raise RigError(f"{self.address}: still busy after {self.busy_timeout_s:.1f} s; "
                           "a grip sent now would be ignored")
        return state

    def close(self) -> None:
        if self._client is not None:
            self._client.close()
            self._client = None

    def __enter__(self) -> "RG2Client":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _call(self, fn_name: str, *args, **kwargs):
        """One request, retried once over a fresh connection after a back-off."""
        from pymodbus.exceptions import ModbusException

        if self._client is None:
            raise RigError(f"{self.address}: not connected (call connect() first)")
        for attempt in (0, 1):
            try:
                reply = getattr(self._client, fn_name)(*args, device_id=self.unit, **kwargs)
                if reply.isError():
                    raise RigError(f"{self.address}: {fn_name} refused: {reply}")
                self.clock.mark()
                self.backoff.reset()
                return reply
            except (ModbusException, OSError) as exc:
                self.counters["errors"] += 1
                if attempt:
                    raise RigError(f"{self.address}: {fn_name} failed twice ({exc})") from exc
                self.counters["reconnects"] += 1
                self._client.close()
                self.backoff.wait()
                self._client.connect()

    # ------------------------------------------------------------------ requests
    def state(self) -> rg2.RG2State:
        """Registers 258..275: fingertip offset, widths, status."""
        reply = self._call("read_holding_registers", rg2.STATE_START, count=rg2.STATE_COUNT)
        self.counters["reads"] += 1
        return rg2.RG2State.from_block(list(reply.registers))

    def wait_idle(self, timeout_s: float, poll_s: float = 0.01) -> bool:
        """Poll until the busy bit clears; False after ``timeout_s``."""
        end = time.monotonic() + timeout_s
        while True:
            if not self.state().busy:
                return True
            if time.monotonic() >= end:
                return False
            time.sleep(poll_s)

    def grip(self, command: GripperCommand, wait_s: float = 0.0) -> bool:
        """Send a grip at ``command`` (clamped); waits up to ``wait_s`` for a busy gripper, else
        returns False without sending (counted as ``deferred_busy``): a busy RG2 ignores grips."""
        if self.state().busy and not (wait_s > 0 and self.wait_idle(wait_s)):
            self.counters["deferred_busy"] += 1
            return False
        registers = rg2.command_registers(command, self.limits, self.control)
        self._call("write_registers", rg2.REG_TARGET_FORCE, registers)
        self.counters["grips"] += 1
        self.last_command = self.limits.clamp(command.width_mm, command.force_n)
        return True

    def stop(self) -> None:
        """Stop the fingers where they are (control 8); the grip force holds."""
        self._call("write_registers", rg2.REG_CONTROL, [rg2.CONTROL_STOP])
        self.counters["stops"] += 1
