"""OnRobot RG2 adapter: the Compute Box's Modbus TCP register map and its frames, without a socket.

Map (DESIGN.md §6; Modbus TCP port 502, unit id 65):

=========  =====================================================
register   meaning
=========  =====================================================
0          target force, 0.1 N (write)
1          target width, 0.1 mm (write)
2          control: 1 = grip, 8 = stop, 16 = grip with fingertip offset (write)
258        fingertip offset, signed 0.1 mm (read)
263        actual depth, signed 0.1 mm (read)
267        actual width, signed 0.1 mm (read)
268        status bits: 0 busy, 1 grip detected, 2-6 safety (read)
275        actual width with fingertip offset, signed 0.1 mm (read)
=========  =====================================================

A :class:`~graspstate.domain.GripperCommand` becomes one "write multiple registers" request
(function 16) of force, width and control. The grip is sent as control 16 (with fingertip offset)
by default: the XELA pad on one finger adds thickness, and the width the controller means is the
gap between the pads. A grip sent while the RG2 is busy is ignored by the gripper, so the socket
client (:mod:`graspstate.hardware.rg2_client`) waits for the busy bit to clear first. The frame
builders here own no socket, so the encoding is testable against recorded bytes with no network.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from graspstate.domain import GripperCommand, GripperLimits

PORT, UNIT_ID = 502, 65
REG_TARGET_FORCE, REG_TARGET_WIDTH, REG_CONTROL = 0, 1, 2
REG_FINGERTIP_OFFSET, REG_ACTUAL_DEPTH = 258, 263
REG_ACTUAL_WIDTH, REG_STATUS, REG_WIDTH_WITH_OFFSET = 267, 268, 275
CONTROL_GRIP, CONTROL_STOP, CONTROL_GRIP_OFFSET = 1, 8, 16
# one read covers every register the adapter uses: 258 (offset) .. 275 (width with offset)
STATE_START, STATE_COUNT = REG_FINGERTIP_OFFSET, REG_WIDTH_WITH_OFFSET - REG_FINGERTIP_OFFSET + 1
READ_HOLDING, WRITE_MULTIPLE = 0x03, 0x10


class ModbusError(ValueError):
    """A reply is malformed, belongs to another request, or is a Modbus exception response."""


def command_registers(command: GripperCommand, limits: GripperLimits = GripperLimits(),
                      control: int = CONTROL_GRIP_OFFSET) -> list[int]:
    """Registers 0-2 for a grip at ``command`` (clamped to the gripper's limits, 0.1 N / 0.1 mm units)."""
    if control not in (CONTROL_GRIP, CONTROL_GRIP_OFFSET):
        raise ValueError(f"grip control must be {CONTROL_GRIP} (grip) or {CONTROL_GRIP_OFFSET} (grip with offset), got {control}")
    c = limits.clamp(command.width_mm, command.force_n)
    return [int(round(c.force_n * 10)), int(round(c.width_mm * 10)), control]


def _mbap(transaction: int, unit: int, pdu: bytes) -> bytes:
    if not 0 <= transaction <= 0xFFFF:
        raise ValueError(f"transaction id must be 0-65535, got {transaction}")
    return struct.pack(">HHHB", transaction, 0, len(pdu) + 1, unit) + pdu


def write_registers_request(transaction: int, start: int, values: list[int], unit: int = UNIT_ID) -> bytes:
    """A Modbus TCP "write multiple registers" frame."""
    if not values or any(not 0 <= v <= 0xFFFF for v in values):
        raise ValueError(f"register values must be 1+ integers in 0-65535, got {values}")
    pdu = struct.pack(">BHHB", WRITE_MULTIPLE, start, len(values), 2 * len(values)) + struct.pack(f">{len(values)}H", *values)
    return _mbap(transaction, unit, pdu)


def read_registers_request(transaction: int, start: int, count: int, unit: int = UNIT_ID) -> bytes:
    """A Modbus TCP "read holding registers" frame."""
    if not 1 <= count <= 125:
        raise ValueError(f"register count must be 1-125, got {count}")
    return _mbap(transaction, unit, struct.pack(">BHH", READ_HOLDING, start, count))


def grip_request(transaction: int, command: GripperCommand, limits: GripperLimits = GripperLimits(),
                 control: int = CONTROL_GRIP_OFFSET) -> bytes:
    """The frame that makes the RG2 grip at ``command``."""
    return write_registers_request(transaction, REG_TARGET_FORCE, command_registers(command, limits, control))


def stop_request(transaction: int) -> bytes:
    """The frame that stops the RG2's motion (control 8)."""
    return write_registers_request(transaction, REG_CONTROL, [CONTROL_STOP])


def _split_reply(reply: bytes, transaction: int, function: int, unit: int) -> bytes:
    if len(reply) < 9:
        raise ModbusError(f"reply of {len(reply)} bytes is shorter than a Modbus TCP header + function")
    tid, proto, length, uid = struct.unpack(">HHHB", reply[:7])
    if tid != transaction or proto != 0 or uid != unit:
        raise ModbusError(f"reply for transaction {tid} / protocol {proto} / unit {uid}, "
                          f"expected {transaction} / 0 / {unit}")
    if length != len(reply) - 6:
        raise ModbusError(f"MBAP length {length} but {len(reply) - 6} bytes follow it")
    pdu = reply[7:]
    if pdu[0] == function | 0x80:
        raise ModbusError(f"Modbus exception {pdu[1]} for function {function}")
    if pdu[0] != function:
        raise ModbusError(f"reply function {pdu[0]}, expected {function}")
    return pdu[1:]


def decode_read_reply(reply: bytes, transaction: int, count: int, unit: int = UNIT_ID) -> list[int]:
    """Register values of a "read holding registers" reply."""
    body = _split_reply(reply, transaction, READ_HOLDING, unit)
    if body[0] != 2 * count or len(body) != 1 + 2 * count:
        raise ModbusError(f"reply carries {body[0]} bytes, expected {2 * count} for {count} registers")
    return list(struct.unpack(f">{count}H", body[1:]))


def check_write_reply(reply: bytes, transaction: int, start: int, count: int, unit: int = UNIT_ID) -> None:
    """Raise unless ``reply`` acknowledges writing ``count`` registers from ``start``."""
    body = _split_reply(reply, transaction, WRITE_MULTIPLE, unit)
    if len(body) != 4 or struct.unpack(">HH", body) != (start, count):
        raise ModbusError(f"write acknowledged {body.hex()}, expected start {start}, count {count}")


def _signed(register: int) -> int:
    return struct.unpack(">h", struct.pack(">H", register & 0xFFFF))[0]


@dataclass(frozen=True)
class RG2State:
    """Decoded state registers: widths in mm (signed 0.1 mm registers) and the status bits."""

    width_mm: float
    busy: bool
    grip_detected: bool
    width_with_offset_mm: float | None = None
    fingertip_offset_mm: float | None = None
    safety_bits: int = 0  # status bits 2-6: any set means the gripper refuses to move

    @classmethod
    def from_registers(cls, width_register: int, status_register: int) -> "RG2State":
        return cls(_signed(width_register) / 10.0, bool(status_register & 0x1), bool(status_register & 0x2),
                   safety_bits=(status_register >> 2) & 0x1F)

    @classmethod
    def from_block(cls, registers: list[int]) -> "RG2State":
        """From the :data:`STATE_COUNT` registers read at :data:`STATE_START` (258..275)."""
        if len(registers) != STATE_COUNT:
            raise ModbusError(f"expected {STATE_COUNT} registers from {STATE_START}, got {len(registers)}")
        at = lambda reg: registers[reg - STATE_START]  # noqa: E731
        status = at(REG_STATUS)
        return cls(_signed(at(REG_ACTUAL_WIDTH)) / 10.0, bool(status & 0x1), bool(status & 0x2),
                   _signed(at(REG_WIDTH_WITH_OFFSET)) / 10.0, _signed(at(REG_FINGERTIP_OFFSET)) / 10.0,
                   (status >> 2) & 0x1F)

    @property
    def gap_mm(self) -> float:
        """The width the loop controls: with the fingertip offset when the gripper reports it."""
        return self.width_with_offset_mm if self.width_with_offset_mm is not None else self.width_mm


def state_request(transaction: int) -> bytes:
    """Read registers 267 (width) and 268 (status) in one request."""
    return read_registers_request(transaction, REG_ACTUAL_WIDTH, 2)


def decode_state(reply: bytes, transaction: int) -> RG2State:
    width, status = decode_read_reply(reply, transaction, 2)
    return RG2State.from_registers(width, status)


def full_state_request(transaction: int) -> bytes:
    """Read registers 258..275 (offset, depth, width, status, width with offset) in one request."""
    return read_registers_request(transaction, STATE_START, STATE_COUNT)


def decode_full_state(reply: bytes, transaction: int) -> RG2State:
    return RG2State.from_block(decode_read_reply(reply, transaction, STATE_COUNT))
