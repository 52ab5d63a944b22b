"""The transports against real sockets on ephemeral ports: websockets, pymodbus, MJPEG over HTTP, a mocked RTDE."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest

pytest.importorskip("websockets")
pytest.importorskip("pymodbus")

from graspstate.domain import GripperCommand, GripperLimits  # noqa: E402
from graspstate.hardware import rg2  # noqa: E402
from graspstate.hardware.arm import URArm  # noqa: E402
from graspstate.hardware.camera import crop_frame  # noqa: E402
from graspstate.hardware.rg2_client import RG2Client  # noqa: E402
from graspstate.hardware.transport import Backoff, RigError, Staleness  # noqa: E402
from graspstate.hardware.xela_client import XelaClient  # noqa: E402
from graspstate.rig.twin_servers import MjpegServer, ModbusServer, XelaServer, free_port  # noqa: E402


def _msg(counter: int, t: float, sensor: str = "1", taxels: int = 16) -> str:
    data = ",".join(["8000"] * (3 * taxels))
    return json.dumps({"message": counter, "time": t,
                       sensor: {"time": t, "taxels": taxels, "data": data, "calibrated": [0.1] * (3 * taxels)}})


def _until(cond, timeout=3.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return False


def test_xela_client_counts_gaps_and_malformed_messages_and_reconnects():
    server = XelaServer("127.0.0.1", 0).start()
    client = XelaClient(f"ws://127.0.0.1:{server.port}", backoff=Backoff(0.02, 0.05)).start(wait_s=None)
    try:
        assert _until(lambda: server.clients == 1 and client.welcomed)
        for message in (_msg(1, 10.0), "{broken", _msg(2, 10.016, sensor="2", taxels=24), _msg(4, 10.05),
                        json.dumps({"message": 5, "1": {"time": 1.0, "data": "12"}})):
            server.publish(message)
        assert _until(lambda: client.counters["messages"] == 6)  # with the Welcome
        readings = client.drain()
        assert [r.counter for r in readings] == [1, 4]
        assert client.counters["malformed"] == 2 and client.counters["other_sensors"] == 1
        assert client.missed == 1 and "malformed" in client.last_error  # message 3 never came
        assert client.age_s() < 1.0 and client.wait_for_stamp(10.05, 0.01) and not client.wait_for_stamp(11.0, 0.01)
        port = server.port
        server.stop()  # the server dies: the client notices and retries with back-off
        assert _until(lambda: not client.connected)
        server = XelaServer("127.0.0.1", port).start()
        assert _until(lambda: client.connected and client.counters["connects"] == 2)
    finally:
        client.close()
        server.stop()


def test_xela_client_start_fails_clearly_without_a_server():
    with pytest.raises(RigError, match=r"XELA server ws://127.0.0.1:\d+: no reading"):
        XelaClient(f"ws://127.0.0.1:{free_port('127.0.0.1')}", backoff=Backoff(0.02, 0.05)).start(wait_s=0.3)


class _Gripper:
    """Registers of a fake Compute Box behind a real pymodbus server."""

    def __init__(self):
        self.writes, self.busy = [], False

    def on_write(self, address, values):
        self.writes.append((address, values))

    def on_read(self):
        return {258: 80, 267: 740, 268: (1 if self.busy else 0) | 2, 275: 580}


def test_rg2_client_grips_with_offset_clamps_waits_for_busy_and_stops():
    fake = _Gripper()
    server = ModbusServer("127.0.0.1", 0, 65, fake.on_write, fake.on_read).start()
    try:
        client = RG2Client("127.0.0.1", server.port, limits=GripperLimits(force_quantum_n=2.0), busy_timeout_s=0.1)
        state = client.connect()
        assert state.gap_mm == 58.0 and state.fingertip_offset_mm == 8.0 and state.grip_detected
        assert client.grip(GripperCommand(150.0, 4.9))
        assert fake.writes[-1] == (0, [40, 1100, 16])  # 110 mm, 4 N (2 N steps), control 16
        fake.busy = True
        assert not client.grip(GripperCommand(50.0, 10.0))  # a busy RG2 ignores grips: not sent
        assert client.counters["deferred_busy"] == 1 and len(fake.writes) == 1
        client.stop()
        assert fake.writes[-1] == (2, [8])
        with pytest.raises(RigError, match="still busy after 0.1 s"):
            RG2Client("127.0.0.1", server.port, busy_timeout_s=0.1).connect()
        client.close()
    finally:
        server.stop()
    with pytest.raises(RigError, match=r"RG2 at 127.0.0.1:\d+ \(unit 65\): unreachable"):
        RG2Client("127.0.0.1", free_port("127.0.0.1"), timeout_s=0.3).connect()


class _RTDE:
    def __init__(self):
        self.calls, self.connected = [], True

    def isConnected(self):  # noqa: N802 - ur_rtde's names
        return self.connected

    def reconnect(self):
        self.connected = True
        self.calls.append(("reconnect",))
        return True

    def getActualTCPPose(self):  # noqa: N802
        return [0.1, -0.3, 0.2, 0.0, 3.14, 0.0]

    def moveL(self, pose, speed, acceleration, asynchronous):  # noqa: N802
        self.calls.append(("moveL", pose, speed, acceleration, asynchronous))
        return True

    def stopL(self, deceleration):  # noqa: N802
        self.calls.append(("stopL", deceleration))

    def getAsyncOperationProgress(self):  # noqa: N802
        return 0

    def disconnect(self):
        self.calls.append(("disconnect",))


def test_ur_arm_lifts_asynchronously_20mm_at_10mm_s_and_stops():
    control, receive = _RTDE(), _RTDE()
    arm = URArm("ur3", control=control, receive=receive)
    receive.connected = False  # a dropped RTDE link is reconnected before the pose read
    arm.lift()
    (_, pose, speed, accel, asynchronous), = [c for c in control.calls if c[0] == "moveL"]
    assert pose[2] == pytest.approx(0.22) and pose[:2] == [0.1, -0.3] and speed == pytest.approx(0.01)
    assert asynchronous is True and arm.moving() and receive.calls[0] == ("reconnect",)
    arm.stop()
    assert control.calls[-1][0] == "stopL"
    arm.lift(at=time.time() + 0.05)  # scheduled: returns at once, moves on time
    assert sum(c[0] == "moveL" for c in control.calls) == 1
    assert _until(lambda: sum(c[0] == "moveL" for c in control.calls) == 2, timeout=2.0)
    with pytest.raises(ValueError, match="expected 0-200 mm"):
        arm.lift(500.0)
    arm.close()


def test_camera_grabs_stamped_cropped_frames_from_an_mjpeg_stream():
    pytest.importorskip("cv2")
    from graspstate.data.layout import encode_jpeg
    from graspstate.hardware.camera import Camera

    server = MjpegServer("127.0.0.1", 0).start()
    frame = np.zeros((40, 60, 3), np.uint8)
    frame[:, 10:50] = (200, 30, 30)  # a red centre square, black bars left and right
    import threading

    stop = threading.Event()

    def feed():
        while not stop.is_set():
            server.publish(encode_jpeg(frame))
            time.sleep(1 / 30)

    threading.Thread(target=feed, daemon=True).start()
    try:
        with Camera(server.url, size=20, crop="center").start(wait_s=5.0) as cam:
            a, b = cam.next_frame(1.0), cam.next_frame(1.0)
            assert a.frame.shape == (20, 20, 3) and b.index > a.index and b.time_s > a.time_s
            assert abs(int(a.frame[10, 10, 0]) - 200) < 12 and a.frame[10, 10, 2] < 45  # RGB, not BGR; bars cropped
        with Camera(server.url, size=None, crop=None, reader="mjpeg").start(wait_s=5.0) as cam:
            c = cam.next_frame(1.0)  # decoded by libjpeg, exactly as the dataset's frames are read
            from graspstate.data.layout import jpeg_roundtrip

            np.testing.assert_array_equal(c.frame, jpeg_roundtrip(frame, 95))
    finally:
        stop.set()
        server.stop()
    assert crop_frame(np.zeros((40, 60, 3)), [5, 0, 30, 40]).shape == (40, 30, 3)
    with pytest.raises(RigError, match="outside the 60x40 frame"):
        crop_frame(np.zeros((40, 60, 3)), [50, 0, 30, 40])


def test_staleness_and_backoff():
    clock = [0.0]
    s = Staleness(clock=lambda: clock[0])
    assert s.age_s() == float("inf")
    s.mark()
    clock[0] = 0.15
    assert s.stale(0.1) and not s.stale(0.2)
    b = Backoff(0.1, 0.3)
    assert [b.next_delay() for _ in range(4)] == [0.1, 0.2, 0.3, 0.3]
    b.reset()
    assert b.next_delay() == 0.1
    assert rg2.UNIT_ID == 65
