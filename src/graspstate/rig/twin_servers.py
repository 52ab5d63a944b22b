"""The twin's four servers, each speaking the real device's protocol (or, for the arm, the twin's own).

- :class:`XelaServer`: a websocket server sending the XELA server's ``Welcome`` and then one JSON
  message per tactile sample (``websockets`` sync server);
- :class:`ModbusServer`: the RG2 Compute Box's registers on unit 65 (``pymodbus`` server with a
  register action that hands writes to the twin and fills reads from its state);
- :class:`MjpegServer`: the wrist camera as ``multipart/x-mixed-replace`` JPEG over HTTP, which
  ``cv2.VideoCapture("http://host:port/stream.mjpg")`` opens;
- :class:`LineServer`: one JSON request / reply per line over TCP (the arm endpoint).

Each takes port 0 for an ephemeral port and reports the bound one in ``port``. ``websockets`` and
``pymodbus`` are imported when a server starts (optional ``[rig]`` extra).
"""

from __future__ import annotations

import asyncio
import http.server
import json
import queue
import socket
import socketserver
import threading
from typing import Callable



def free_port(host: str) -> int:
    """A port the OS reports free now (for servers that cannot bind port 0 and report it)."""
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class XelaServer:
    """Broadcasts :meth:`publish`-ed messages to every connected client after a Welcome message."""

    def __init__(self, host: str, port: int, welcome: dict | None = None):
        self.host, self.requested_port = host, port
        self.welcome = welcome or {"message": "Welcome", "version": "graspstate-twin"}
        self.sent = 0
        self._clients: list[queue.Queue] = []
        self._lock = threading.Lock()
        self._server = None
        self._thread: threading.Thread | None = None
        self.port = 0

    def start(self) -> "XelaServer":
        from websockets.sync.server import serve

        self._server = serve(self._handler, self.host, self.requested_port, compression=None)
        self.port = self._server.socket.getsockname()[1]
        self._thread = threading.Thread(target=self._server.serve_forever, name="twin xela", daemon=True)
        self._thread.start()
        return self

    def _handler(self, ws) -> None:
        from websockets.exceptions import ConnectionClosed

        q: queue.Queue = queue.Queue(maxsize=4096)
        with self._lock:
            self._clients.append(q)
        try:
            ws.send(json.dumps(self.welcome))
            while True:
                message = q.get()
                if message is None:
                    break
                ws.send(message)
                self.sent += 1
        except ConnectionClosed:
            pass
        finally:
            with self._lock:
                if q in self._clients:
                    self._clients.remove(q)

    def publish(self, message: str) -> None:
        with self._lock:
            for q in self._clients:
                try:
                    q.put_nowait(message)
                except queue.Full:
                    pass  # a client that stopped reading loses messages (its counter shows the gap)

    @property
    def clients(self) -> int:
        with self._lock:
            return len(self._clients)

    def stop(self) -> None:
        """Stop serving and drop every client (a fault the tests inject: the server dies)."""
        if self._server is None:
            return
        with self._lock:
            for q in self._clients:
                q.put(None)
        self._server.shutdown()
        if self._thread is not None:
            self._thread.join(timeout=3.0)
        self._server = None


class ModbusServer:
    """Holding registers 0-299 of one device; ``on_write(address, values)`` and ``on_read() -> {reg: value}``."""

    def __init__(self, host: str, port: int, unit: int, on_write: Callable[[int, list[int]], None],
                 on_read: Callable[[], dict[int, int]]):
        self.host, self.port, self.unit = host, port or free_port(host), unit
        self.on_write, self.on_read = on_write, on_read
        self.reads = self.writes = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self._ready = threading.Event()
        self._thread: threading.Thread | None = None

    async def _action(self, function_code, start_address, address, count, registers, set_values):
        if set_values is None:
            self.reads += 1
            for reg, value in self.on_read().items():
                registers[reg - start_address] = value & 0xFFFF
        else:
            self.writes += 1
            self.on_write(address, [int(v) for v in set_values])
        return None

    def start(self) -> "ModbusServer":
        from pymodbus.server import ModbusTcpServer
        from pymodbus.simulator.simdata import SimData
        from pymodbus.simulator.simdevice import SimDevice
        from pymodbus.simulator.simutils import DataType

        device = SimDevice(self.unit, simdata=[SimData(0, count=300, values=0, datatype=DataType.REGISTERS)],
                           action=self._action)

        async def serve():
            self._server = ModbusTcpServer(device, address=(self.host, self.port))
            self._ready.set()
            await self._server.serve_forever()

        def run():
            self._loop = asyncio.new_event_loop()
            try:
                self._loop.run_until_complete(serve())
            except asyncio.CancelledError:
                pass

        self._thread = threading.Thread(target=run, name="twin modbus", daemon=True)
        self._thread.start()
        self._ready.wait(5.0)
        _wait_listening(self.host, self.port)
        return self

    def stop(self) -> None:
        if self._server is not None and self._loop is not None:
            fut = asyncio.run_coroutine_threadsafe(self._server.shutdown(), self._loop)
            try:
                fut.result(timeout=3.0)
            except Exception:  # noqa: BLE001 - shutting down
                pass
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=3.0)


def _wait_listening(host: str, port: int, timeout_s: float = 5.0) -> None:
    import time

    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        try:
            with socket.create_connection((host, port), timeout=0.2):
                return
        except OSError:
            time.sleep(0.01)
    raise RuntimeError(f"server on {host}:{port} did not start listening within {timeout_s} s")


class MjpegServer:
    """``GET /stream.mjpg``: every :meth:`publish`-ed JPEG as one part of a multipart HTTP response."""

    BOUNDARY = b"graspstateframe"

    def __init__(self, host: str, port: int):
        self.host = host
        self.sent = 0
        self._cond = threading.Condition()
        self._jpeg: bytes | None = None
        self._index = -1
        self._stopped = False
        outer = self

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_GET(self):  # noqa: N802 - http.server's name
                if self.path.split("?")[0] != "/stream.mjpg":
                    self.send_error(404, "only /stream.mjpg")
                    return
                self.send_response(200)
                self.send_header("Content-Type", f"multipart/x-mixed-replace; boundary={outer.BOUNDARY.decode()}")
                self.send_header("Cache-Control", "no-cache")
                self.end_headers()
                seen = -1
                try:
                    while True:
                        with outer._cond:
                            outer._cond.wait_for(lambda: outer._index > seen or outer._stopped)
                            if outer._stopped:
                                return
                            jpeg, seen = outer._jpeg, outer._index
                        self.wfile.write(b"--" + outer.BOUNDARY + b"\r\nContent-Type: image/jpeg\r\n"
                                         + f"Content-Length: {len(jpeg)}\r\n\r\n".encode() + jpeg + b"\r\n")
                        self.wfile.flush()
                        outer.sent += 1
                except (BrokenPipeError, ConnectionResetError):
                    return

            def log_message(self, *args):  # quiet
                pass

        self._server = http.server.ThreadingHTTPServer((host, port), Handler)
        self._server.daemon_threads = True
        self.port = self._server.server_address[1]
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/stream.mjpg"

    def start(self) -> "MjpegServer":
        self._thread = threading.Thread(target=self._server.serve_forever, name="twin camera", daemon=True)
        self._thread.start()
        return self

    def publish(self, jpeg: bytes) -> None:
        with self._cond:
            self._jpeg, self._index = jpeg, self._index + 1
            self._cond.notify_all()

    def stop(self) -> None:
        with self._cond:
            self._stopped = True
            self._cond.notify_all()
        self._server.shutdown()
        self._server.server_close()


class _ReusableTCPServer(socketserver.ThreadingTCPServer):
    allow_reuse_address = True  # a restarted twin can take its fixed port again at once
    daemon_threads = True


class LineServer:
    """JSON-lines request/reply over TCP; ``handle(request) -> reply`` (errors become ``ok: false``)."""

    def __init__(self, host: str, port: int, handle: Callable[[dict], dict]):
        self.requests = 0
        outer = self

        class Handler(socketserver.StreamRequestHandler):
            def handle(self):
                self.request.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                for line in self.rfile:
                    try:
                        request = json.loads(line)
                        if not isinstance(request, dict):
                            raise ValueError("expected a JSON object")
                        reply = {"ok": True, **handle(request)}
                    except Exception as exc:  # noqa: BLE001 - every failure is reported to the client
                        reply = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
                    outer.requests += 1
                    try:
                        self.wfile.write(json.dumps(reply).encode() + b"\n")
                        self.wfile.flush()
                    except OSError:
                        return

        self._server = _ReusableTCPServer((host, port), Handler)
        self.port = self._server.server_address[1]
        self._thread: threading.Thread | None = None

    def start(self) -> "LineServer":
        self._thread = threading.Thread(target=self._server.serve_forever, name="twin arm", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._server.shutdown()
        self._server.server_close()
