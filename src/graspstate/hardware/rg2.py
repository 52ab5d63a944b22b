"""OnRobot RG2 adapter: the Compute Box's Modbus TCP register map and its frames, without a socket.

Map (DESIGN.md §6; Modbus TCP port 502, unit id 65):

=========  =====================================================
register   meaning
=========  =====================================================
0          target force, 0.1 N (write)
1          target width, 0.1 mm (write)
2          control: 1 = grip, 8 = stop (write)
267        actual width, 0.1 mm (read)
268        status bits: bit 0 busy, bit 1 grip detected (read)
275        actual width with fingertip offset, 0.1 mm (read)
=========  =====================================================

A controller's :class:`~graspstate.domain.GripperCommand` becomes one "write multiple
registers" request (function 16) of force, width and grip; replies are decoded and checked
against the request. The caller owns the TCP connection (``socket.sendall(frame)``), so the
encoding is testable against recorded bytes with no network.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass

from graspstate.domain import GripperCommand, GripperLimits

PORT, UNIT_ID = 502, 65
REG_TARGET_FORCE, REG_TARGET_WIDTH, REG_CONTROL = 0, 1, 2
REG_ACTUAL_WIDTH, REG_STATUS, REG_WIDTH_WITH_OFFSET = 267, 268, 275
CONTROL_GRIP, CONTROL_STOP = 1, 8
READ_HOLDING, WRITE_MULTIPLE = 0x03, 0x10


class ModbusError(ValueError):
    """A reply is malformed, belongs to another request, or is a Modbus exception response."""


def command_registers(command: GripperCommand, limits: GripperLimits = GripperLimits()) -> list[int]:
    """Registers 0-2 for a grip at ``command`` (clamped to the gripper's limits, 0.1 N / 0.1 mm units)."""
    c = limits.clamp(command.width_mm, command.force_n)
    return [int(round(c.force_n * 10)), int(round(c.width_mm * 10)), CONTROL_GRIP]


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


def grip_request(transaction: int, command: GripperCommand, limits: GripperLimits = GripperLimits()) -> bytes:
    """The frame that makes the RG2 grip at ``command``."""
    return write_registers_request(transaction, REG_TARGET_FORCE, command_registers(command, limits))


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


@dataclass(frozen=True)
class RG2State:
    """Decoded registers 267-268: width in mm and the status bits."""

    width_mm: float
    busy: bool
    grip_detected: bool

    @classmethod
    def from_registers(cls, width_register: int, status_register: int) -> "RG2State":
        width = struct.unpack(">h", struct.pack(">H", width_register))[0] / 10.0  # signed 0.1 mm
        return cls(width, bool(status_register & 0x1), bool(status_register & 0x2))


def state_request(transaction: int) -> bytes:
    """Read registers 267 (width) and 268 (status) in one request."""
    return read_registers_request(transaction, REG_ACTUAL_WIDTH, 2)


def decode_state(reply: bytes, transaction: int) -> RG2State:
    width, status = decode_read_reply(reply, transaction, 2)
    return RG2State.from_registers(width, status)
