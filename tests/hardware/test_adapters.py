"""Real-rig adapters against recorded-style messages and hand-assembled Modbus frames (no network)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from graspstate.domain import GripperCommand, GripperLimits
from graspstate.hardware import rg2
from graspstate.hardware.xela import TactileEncoder, XelaFeed, XelaMessageError, parse_message


def _message(counter: int, counts: np.ndarray, t: float, sensor: str = "1", comma: bool = True) -> str:
    hexes = [f"{v:04X}" for v in counts.reshape(-1)]
    data = ",".join(hexes) if comma else "".join(hexes)
    return json.dumps({"message": counter, "time": t + 0.001,
                       sensor: {"time": t, "model": "XR1944", "taxels": 16, "data": data,
                                "calibrated": (counts.reshape(-1) / 1000.0).tolist()}})


BASE = np.tile(np.array([32000, 32500, 20000]), (16, 1))


def test_parse_message_formats():
    assert parse_message(json.dumps({"message": "Welcome", "version": "1.7.6"})) == []
    counts = BASE + np.arange(48).reshape(16, 3)
    for comma in (True, False):
        (r,) = parse_message(_message(7, counts, 1564556608.937, comma=comma))
        assert r.sensor == "1" and r.counter == 7 and r.model == "XR1944"
        np.testing.assert_array_equal(r.counts, counts)
        assert r.counts[1, 2] == counts[1, 2]  # taxel 1, z
        np.testing.assert_allclose(r.calibrated, counts / 1000.0)
        assert r.time_s == pytest.approx(1564556608.937)


@pytest.mark.parametrize("bad, match", [
    ("{not json", "not JSON"),
    (json.dumps({"message": 1, "1": {"time": 1.0, "taxels": 16, "data": "12,34"}}), "2 values, expected 48"),
    (json.dumps({"message": 1, "1": {"time": 1.0, "taxels": 24, "data": "00"}}), "1 values, expected 72"),
    (json.dumps({"message": 1, "1": {"time": 1.0, "data": ",".join(["ZZZZ"] * 48)}}), "not hexadecimal"),
    (json.dumps({"message": 1, "1": {"time": "now", "data": ",".join(["0000"] * 48)}}), "time: expected a number"),
    (json.dumps({"message": 1.5, "1": {"time": 1.0, "data": ",".join(["0000"] * 48)}}), "integer counter"),
])
def test_parse_message_rejects_malformed(bad, match):
    with pytest.raises(XelaMessageError, match=match):
        parse_message(bad)


class _Sink:
    def __init__(self):
        self.frames = []

    def push_tactile(self, frame, t):
        self.frames.append((frame, t))


def test_feed_encodes_against_the_baseline_and_counts_missed_messages():
    sink = _Sink()
    feed = XelaFeed(sink, TactileEncoder(counts_per_pixel=(20.0, 10.0, 10.0), baseline_frames=2))
    t0 = 1564556608.0
    assert feed.on_message(_message(1, BASE, t0)) == 0  # baseline
    assert feed.on_message(_message(2, BASE, t0 + 0.016)) == 0
    pressed = BASE + np.array([100, -50, 2000])
    assert feed.on_message(_message(5, pressed, t0 + 0.05)) == 1
    assert feed.on_message(_message(6, pressed, t0 + 0.066, sensor="2")) == 0  # another sensor
    frame, t = sink.frames[0]
    assert frame.shape == (4, 4, 3) and frame.dtype == np.uint8
    assert tuple(frame[0, 0]) == (100, 10, 5)  # |2000| / 20 (normal z on R), |100| / 10, |-50| / 10
    assert t == pytest.approx((t0 + 0.05) * 1000.0)
    assert feed.missed == 2


def test_rg2_grip_frame_matches_the_hand_assembled_bytes():
    frame = rg2.grip_request(1, GripperCommand(66.0, 5.0))
    # MBAP: tid 1, protocol 0, length 13, unit 65 | fc 16, start 0, 3 registers, 6 bytes | 50, 660, 16
    assert frame.hex() == "0001" "0000" "000d" "41" "10" "0000" "0003" "06" "0032" "0294" "0010"
    # control 1 (no fingertip offset) on request; control 8 alone is a stop
    assert rg2.grip_request(1, GripperCommand(66.0, 5.0), control=rg2.CONTROL_GRIP).hex().endswith("0001")
    assert rg2.stop_request(2).hex() == "0002" "0000" "0009" "41" "10" "0002" "0001" "02" "0008"
    with pytest.raises(ValueError, match="grip control"):
        rg2.command_registers(GripperCommand(50.0, 5.0), control=rg2.CONTROL_STOP)
    assert rg2.command_registers(GripperCommand(200.0, 1.0)) == [30, 1100, 16]  # clamped to 3 N / 110 mm
    assert rg2.command_registers(GripperCommand(50.0, 5.0), GripperLimits(force_quantum_n=2.0))[0] == 60


def test_rg2_replies_are_decoded_and_checked():
    assert rg2.state_request(9).hex() == "0009" "0000" "0006" "41" "03" "010b" "0002"
    reply = bytes.fromhex("0009" "0000" "0007" "41" "03" "04" "0294" "0003")
    state = rg2.decode_state(reply, 9)
    assert state == rg2.RG2State(66.0, busy=True, grip_detected=True)
    assert rg2.RG2State.from_registers(0xFFF6, 0).width_mm == -1.0  # signed register
    rg2.check_write_reply(bytes.fromhex("0001" "0000" "0006" "41" "10" "0000" "0003"), 1, 0, 3)
    with pytest.raises(rg2.ModbusError, match="transaction 8"):
        rg2.decode_state(bytes.fromhex("0008" "0000" "0007" "41" "03" "04" "0294" "0003"), 9)
    with pytest.raises(rg2.ModbusError, match="Modbus exception 2"):
        rg2.decode_state(bytes.fromhex("0009" "0000" "0003" "41" "83" "02"), 9)
    with pytest.raises(rg2.ModbusError, match="expected start 0, count 3"):
        rg2.check_write_reply(bytes.fromhex("0001" "0000" "0006" "41" "10" "0000" "0002"), 1, 0, 3)
    with pytest.raises(ValueError, match="0-65535"):
        rg2.write_registers_request(1, 0, [70000])


def test_rg2_full_state_block_reads_offset_width_and_status():
    assert rg2.full_state_request(3).hex() == "0003" "0000" "0006" "41" "03" "0102" "0012"  # 258, 18 registers
    regs = [0] * rg2.STATE_COUNT
    regs[258 - 258], regs[267 - 258], regs[268 - 258], regs[275 - 258] = 80, 740, 0b0000110, 580
    reply = bytes.fromhex("0003" "0000" "0027" "41" "03" "24") + b"".join(v.to_bytes(2, "big") for v in regs)
    state = rg2.decode_full_state(reply, 3)
    assert (state.fingertip_offset_mm, state.width_mm, state.width_with_offset_mm) == (8.0, 74.0, 58.0)
    assert state.grip_detected and not state.busy and state.safety_bits == 0b1 and state.gap_mm == 58.0
    with pytest.raises(rg2.ModbusError, match="expected 18 registers"):
        rg2.RG2State.from_block([0] * 3)


def test_several_sensors_of_different_taxel_counts_and_uncalibrated_entries():
    counts24 = np.arange(72).reshape(24, 3) + 30000
    message = {"message": 3, "time": 1.0, "sensors": 2,
               "1": {"sensor": "1", "time": 1.0, "model": "uSPa44", "taxels": 16,
                     "data": ",".join(f"{v:04X}" for v in BASE.reshape(-1)), "calibrated": []},
               "2": {"sensor": "2", "time": 1.0, "model": "uSPa46", "taxels": 24,
                     "data": ",".join(f"{v:04X}" for v in counts24.reshape(-1)), "calibrated": None}}
    r1, r2 = parse_message(json.dumps(message))
    assert (r1.taxels, r2.taxels) == (16, 24) and r1.calibrated is None and r2.calibrated is None
    np.testing.assert_array_equal(r2.counts, counts24)
    sink = _Sink()
    feed = XelaFeed(sink, TactileEncoder(baseline_frames=1), sensor="1")
    assert feed.on_message(json.dumps(message)) == 0 and feed.on_message(json.dumps({**message, "message": 4})) == 1
    with pytest.raises(XelaMessageError, match="24 taxels; this rig's pad has 16"):
        XelaFeed(sink, TactileEncoder(baseline_frames=1), sensor="2").on_message(json.dumps(message))
    with pytest.raises(XelaMessageError, match="calibrated: expected a list"):
        parse_message(json.dumps({"message": 1, "1": {**message["1"], "calibrated": "none"}}))


def test_feed_drives_a_real_assessor():
    from graspstate.control.assessor import GraspStateAssessor
    from graspstate.data.windows import WindowSpec
    from graspstate.models import create_model

    model = create_model("compact_c3d", length=2, image_size=16, width=2).eval()
    assessor = GraspStateAssessor(model, None, WindowSpec(length=2))
    feed = XelaFeed(assessor, TactileEncoder(baseline_frames=1))
    t0, decisions = 1564556608.0, []
    for k in range(12):  # 60 Hz tactile messages, a camera frame every second one
        feed.on_message(_message(k + 1, BASE + 40 * k, t0 + k / 60.0))
        if k % 2 == 1:
            decisions.append(assessor.push_visual(np.zeros((16, 16, 3), np.uint8), (t0 + k / 60.0 + 0.001) * 1000.0))
    assert assessor.counters["tactile_duplicate"] == 0 and any(d is not None for d in decisions)


def test_encoder_and_simulator_share_one_tactile_encoding():
    from graspstate.sim.sensors import tactile_to_image

    # the live pad writes the real recordings' encoding, like the simulator: magnitudes from 0,
    # the normal load (raw z) on R, one pixel step per counts_per_pixel counts
    encoder = TactileEncoder(counts_per_pixel=(4.0, 2.0, 2.0), baseline_frames=1)
    assert encoder.encode(np.zeros(48)) is None
    counts = np.random.default_rng(0).uniform([-300, -300, 0], [300, 300, 1500], (16, 3))
    expected = tactile_to_image((np.abs(counts)[:, [2, 0, 1]] / [4.0, 2.0, 2.0]).reshape(4, 4, 3))
    assert np.array_equal(encoder.encode(counts), expected)
    assert encoder.encode(np.zeros(48)).max() == 0  # the unloaded pad reads 0 on every axis
    with pytest.raises(ValueError, match="axes"):
        TactileEncoder(axes=(0, 0, 1))