"""``graspstate twin``: the MuJoCo rig in real time, served over the real rig's protocols.

The twin steps a :class:`~graspstate.sim.trial.GraspSession` (external lift) one camera tick at a
time, paced by the wall clock, and serves it as the rig's devices:

- **XELA**: a websocket with the vendor server's messages; raw counts (``baseline + force x
  counts_per_n``, hex) and ``calibrated`` values = the simulated pad's reading (GSA counts,
  ``sim.sensors``), stamped with the tick's epoch time;
- **RG2**: Modbus TCP registers on unit 65: writes to 0-2 grip (control 1, or 16 with the
  fingertip offset) or stop (8); a grip while the fingers still travel (busy) is ignored, as the
  RG2 does; reads of 258/267/268/275 come from the simulated fingers;
- **camera**: the wrist camera's frames as MJPEG over HTTP (JPEG like the dataset's, quality 95);
- **arm**: a JSON-lines endpoint (ur_rtde's protocol cannot be served): ``lift``, ``stop``,
  ``pose``; and the operator's part, which only the twin has: ``reset`` (place an object, restart
  the trial clock) and ``truth`` (the simulator's true state per published tick and the outcome).

Timing of a tick ``k`` (period ``1/camera_hz``): the frame and the tactile samples before it are
published at ``T0 + t_k`` (or as soon as its physics is done, when that ran late, catching up
without moving the trial clock: every stamp stays ``T0`` + simulated time); commands
that arrive within ``command_window`` periods after the publish are applied before the physics
of tick ``k+1`` runs, which is when the in-process closed loop
applies the command it decided at tick ``k``. A command arriving later takes effect one tick later,
as on a real rig with a slow loop.
"""

from __future__ import annotations

import contextlib
import json
import signal
import threading
import time
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import yaml

from graspstate import atomic
from graspstate.domain import GripperCommand, counts_to_pixels
from graspstate.hardware import rg2
from graspstate.data.layout import encode_jpeg
from graspstate.rig.twin_servers import LineServer, MjpegServer, ModbusServer, XelaServer


@dataclass(frozen=True)
class TwinConfig:
    """Where the twin serves and what it simulates (the ``twin:`` mapping of ``twin.yaml``)."""

    host: str = "127.0.0.1"
    xela_port: int = 5000
    modbus_port: int = 5020  # the RG2's 502 needs root; the client takes any port
    camera_port: int = 8080
    arm_port: int = 5030
    unit: int = rg2.UNIT_ID
    object: str = "tofu_box"  # on the table at start-up (reset places another)
    seed: int = 0
    image_size: int = 48  # rendered camera frames (the model's image size keeps frames untouched)
    jpeg_quality: int = 95
    fingertip_offset_mm: float = 8.0  # register 258; 275 = the gap, 267 = gap + 2 x offset
    counts_baseline: tuple[float, float, float] = (32768.0, 32768.0, 20000.0)
    counts_per_n: tuple[float, float, float] = (800.0, 800.0, 400.0)
    sensor_model: str = "uSPa44"
    command_window: float = 0.5  # periods after a publish in which commands still count for the next tick
    max_session_s: float = 120.0
    trial: dict = field(default_factory=dict)  # TrialConfig fields

    def __post_init__(self) -> None:
        if not 0.05 <= self.command_window <= 0.95:
            raise ValueError(f"twin.command_window must be in [0.05, 0.95] camera periods, got {self.command_window}")
        if self.image_size < 8:
            raise ValueError(f"twin.image_size must be >= 8, got {self.image_size}")
        for name in ("xela_port", "modbus_port", "camera_port", "arm_port"):
            if not 0 <= getattr(self, name) <= 65535:
                raise ValueError(f"twin.{name} must be 0-65535 (0: any free port), got {getattr(self, name)}")

    @classmethod
    def from_dict(cls, values: dict, where: str = "twin") -> "TwinConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"{where}: unknown field(s) {unknown}; expected a subset of {sorted(known)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in values.items()}
        return cls(**values)

    def trial_config(self):
        from graspstate.sim.trial import TrialConfig

        return TrialConfig(**{k: float(v) for k, v in self.trial.items()})


class Twin:
    """Start with :meth:`start` (servers + the real-time physics thread), stop with :meth:`stop`."""

    def __init__(self, config: TwinConfig = TwinConfig(), catalogue=None, view=None):
        from graspstate.sim.objects import load_catalogue

        self.config, self.view = config, view
        self.catalogue = catalogue or load_catalogue()
        self.trial_config = config.trial_config()
        self.period_s = 1.0 / self.trial_config.camera_hz
        self.counters = dict.fromkeys(("ticks", "late_ticks", "grips", "grips_ignored_busy", "stops", "lifts",
                                       "arm_stops", "resets", "tactile_messages"), 0)
        self._lock = threading.Lock()
        self._pending: list[tuple] = []
        self._stop = threading.Event()
        self._session = None
        self._truth: list[dict] = []
        self._snapshot: dict[int, int] = {}
        self._reset_request: tuple[threading.Event, dict, dict] | None = None
        self._message = 0
        self.error: Exception | None = None
        self.busy_override = False  # a fault the tests inject: the RG2 reports busy regardless
        self.mute_tactile = False  # another: the XELA server stays connected but sends nothing
        self.xela = XelaServer(config.host, config.xela_port)
        self.modbus = ModbusServer(config.host, config.modbus_port, config.unit, self._on_modbus_write, self._registers)
        self.camera = MjpegServer(config.host, config.camera_port)
        self.arm = LineServer(config.host, config.arm_port, self._on_arm)
        self._thread: threading.Thread | None = None

    # ------------------------------------------------------------------ lifecycle
    @property
    def ports(self) -> dict:
        return {"host": self.config.host, "xela_port": self.xela.port, "modbus_port": self.modbus.port,
                "camera_port": self.camera.port, "arm_port": self.arm.port, "unit": self.config.unit}

    def start(self) -> "Twin":
        self.xela.start()
        self.modbus.start()
        self.camera.start()
        self.arm.start()
        ready = threading.Event()
        self._thread = threading.Thread(target=self._run, args=(ready,), name="twin physics", daemon=True)
        self._thread.start()
        if not ready.wait(30.0):
            raise RuntimeError("the twin's first session did not start within 30 s")
        if self.error is not None:
            self.stop()
            raise RuntimeError(f"the twin's first session failed: {self.error}") from self.error
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        for server in (self.arm, self.camera, self.modbus, self.xela):
            server.stop()

    def __enter__(self) -> "Twin":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def stats(self) -> dict:
        """Counters of what went over each socket (a live run against the twin must move all four)."""
        return {**self.counters, "xela_sent": self.xela.sent, "modbus_reads": self.modbus.reads,
                "modbus_writes": self.modbus.writes, "camera_sent": self.camera.sent, "arm_requests": self.arm.requests}

    # ------------------------------------------------------------------ protocol callbacks (server threads)
    def _on_modbus_write(self, address: int, values: list[int]) -> None:
        regs = dict(zip(range(address, address + len(values)), values))
        control = regs.get(rg2.REG_CONTROL)
        with self._lock:
            if control == rg2.CONTROL_STOP:
                self._pending.append(("stop",))
            elif control in (rg2.CONTROL_GRIP, rg2.CONTROL_GRIP_OFFSET):
                force = regs.get(rg2.REG_TARGET_FORCE, 0) / 10.0
                width = regs.get(rg2.REG_TARGET_WIDTH, 0) / 10.0
                if control == rg2.CONTROL_GRIP:  # target without offset: the bare fingers' width
                    width -= 2.0 * self.config.fingertip_offset_mm
                self._pending.append(("grip", width, force))

    def _registers(self) -> dict[int, int]:
        with self._lock:
            regs = dict(self._snapshot)
        if self.busy_override:
            regs[rg2.REG_STATUS] = regs.get(rg2.REG_STATUS, 0) | 0x1
        return regs

    def _on_arm(self, request: dict) -> dict:
        op = request.get("op")
        if op == "lift":
            at = request.get("at")
            with self._lock:
                self._pending.append(("lift", float(request.get("dz_mm", 20.0)), float(request.get("speed_mm_s", 10.0)),
                                      None if at is None else float(at) - self._t0))
            return {}
        if op == "stop":
            with self._lock:
                self._pending.append(("arm_stop",))
            return {}
        if op == "pose":
            with self._lock:
                z = self._stage_mm
            return {"pose": [0.0, -0.3, 0.2 + z / 1000.0, 0.0, 3.1416, 0.0], "moving": self._lifting_now}
        if op == "reset":
            name = str(request.get("object", self.config.object))
            self.catalogue.get(name)  # KeyError with the catalogue's names if unknown
            done, reply = threading.Event(), {}
            with self._lock:
                self._reset_request = (done, {"object": name, "seed": int(request.get("seed", self.config.seed))}, reply)
            if not done.wait(30.0):
                raise RuntimeError("reset did not complete within 30 s")
            return reply
        if op == "truth":
            from graspstate.sim.trial import STATE_COLUMNS

            with self._lock:
                truth = list(self._truth)
            upto = request.get("upto")
            if upto is not None:
                truth = truth[: int(upto) + 1]
            return {"columns": ["publish_time_s", *STATE_COLUMNS], "rows": [t["row"] for t in truth],
                    "outcome": truth[-1]["outcome"] if truth else None}
        if op == "stats":
            return {"stats": self.stats()}
        raise ValueError(f"unknown op {op!r}: expected lift, stop, pose, reset, truth or stats")

    # ------------------------------------------------------------------ physics thread
    _stage_mm = 0.0
    _lifting_now = False
    _t0 = 0.0  # the current trial clock's start (epoch s): session time = wall time - _t0

    def _new_session(self, object: str, seed: int):  # noqa: A002 - the reset request's field name
        from graspstate.sim.scene import MIN_FORCE_N
        from graspstate.sim.trial import GraspSession

        spec = self.catalogue.get(object)
        gap = spec.width_mm + self.trial_config.approach_margin_mm
        session = GraspSession(spec, gap, MIN_FORCE_N, seed=seed, image_size=self.config.image_size,
                               config=self.trial_config, external_lift=True, max_duration_s=self.config.max_session_s)
        session.command(session.start_gap_mm, MIN_FORCE_N)  # open, waiting for a grip
        return session

    def _run(self, ready: threading.Event) -> None:
        current = {"object": self.config.object, "seed": self.config.seed}
        try:
            session = self._new_session(**current)
        except Exception as exc:  # noqa: BLE001 - reported by start()
            self.error = exc
            ready.set()
            return
        t0 = self._t0 = time.time() + 0.05
        ready.set()
        try:
            while not self._stop.is_set():
                with self._lock:
                    reset, self._reset_request = self._reset_request, None
                if reset is not None or session.done:
                    done, current, reply = reset if reset else (None, current, {})
                    session.close()
                    session = self._new_session(**current)
                    with self._lock:
                        self._pending.clear()
                        self._truth = []
                    self.counters["resets"] += 1
                    t0 = time.time() + 0.05
                    self._t0 = t0
                    reply.update({"t0": t0, "object": current["object"], "seed": current["seed"],
                                  "start_gap_mm": session.start_gap_mm})
                    if done is not None:
                        done.set()
                tick = session.step_camera_tick()
                t_tick = (tick.time_ms - self.trial_config.time_base_ms) / 1000.0
                scheduled = t0 + t_tick
                if not self._sleep_until(scheduled):
                    break
                now = time.time()
                if now - scheduled > 0.5 * self.period_s:
                    self.counters["late_ticks"] += 1  # its physics ran late: the next ticks catch up
                self._publish(session, tick, now, t0)
                if not self._sleep_until(now + self.config.command_window * self.period_s):
                    break
                self._apply_pending(session)
        finally:
            session.close()

    def _sleep_until(self, wall: float) -> bool:
        delay = wall - time.time()
        return not (delay > 0 and self._stop.wait(delay))

    def _publish(self, session, tick, publish_at: float, t0: float) -> None:
        """Send tick ``tick`` now (``publish_at``, epoch s). Tactile samples are stamped on the
        trial's clock (``t0`` + simulated time), as a sensor's own clock stamps them; a camera
        with a steady frame clock matches it with ``camera.stamps: nominal`` (docs/rig.md)."""
        base = self.trial_config.time_base_ms
        for forces, t_ms in zip(tick.tactile, tick.tactile_times_ms):
            self._message += 1
            if self.mute_tactile:
                continue
            self.xela.publish(self._xela_message(forces, t0 + (t_ms - base) / 1000.0))
            self.counters["tactile_messages"] += 1
        if tick.frame is not None:
            self.camera.publish(encode_jpeg(tick.frame, self.config.jpeg_quality))
        s = tick.state
        offset = self.config.fingertip_offset_mm
        status = (0x1 if session.gripper_moving else 0) | (0x2 if s.in_contact else 0)

        def reg(mm: float) -> int:
            return int(round(mm * 10.0)) & 0xFFFF

        with self._lock:
            self._snapshot = {rg2.REG_FINGERTIP_OFFSET: reg(offset), rg2.REG_ACTUAL_DEPTH: 0,
                              rg2.REG_ACTUAL_WIDTH: reg(s.width_mm + 2 * offset), rg2.REG_STATUS: status,
                              rg2.REG_WIDTH_WITH_OFFSET: reg(s.width_mm)}
            self._stage_mm, self._lifting_now = s.stage_lift_mm, s.phase == 2
            self._truth.append({"row": [publish_at, *map(float, s.as_row())], "outcome": session.outcome().as_dict()})
        self.counters["ticks"] += 1
        if self.view is not None:

            taxels = counts_to_pixels(tick.tactile[-1]) if len(tick.tactile) else None
            self.view.log_tick(publish_at, tick.frame, taxels, None, GripperCommand(s.command_width_mm, s.command_force_n),
                               s.width_mm, true_state=s.state)

    def _xela_message(self, forces: np.ndarray, t: float) -> str:
        c = self.config
        f = np.asarray(forces, dtype=np.float32).reshape(-1, 3)
        counts = np.clip(np.rint(np.asarray(c.counts_baseline) + f * np.asarray(c.counts_per_n)), 0, 0xFFFF).astype(int)
        entry = {"sensor": "1", "time": t, "model": c.sensor_model, "taxels": int(f.shape[0]),
                 "data": ",".join(f"{v:04X}" for v in counts.reshape(-1)),
                 "calibrated": [float(v) for v in f.reshape(-1)]}
        return json.dumps({"message": self._message, "time": t, "sensors": 1, "1": entry})

    def _apply_pending(self, session) -> None:
        with self._lock:
            pending, self._pending = self._pending, []
        grips = [i for i, item in enumerate(pending) if item[0] == "grip"]
        # registers written twice before a tick hold the newer values: only the last grip counts
        pending = [item for i, item in enumerate(pending) if item[0] != "grip" or i == grips[-1]]
        for item in pending:
            kind = item[0]
            if kind == "grip":
                if session.gripper_moving or self.busy_override:
                    self.counters["grips_ignored_busy"] += 1  # the RG2 ignores a grip while busy
                    continue
                session.command(item[1], item[2])
                self.counters["grips"] += 1
            elif kind == "stop":
                session.command(session.state.width_mm if session.state else session.command_width_mm,
                                session.command_force_n)
                self.counters["stops"] += 1
            elif kind == "lift":
                session.start_lift(item[1], item[2], at_s=item[3])
                self.counters["lifts"] += 1
            elif kind == "arm_stop":
                session.stop_lift()
                self.counters["arm_stops"] += 1


def load_twin_config(path: Path | str) -> TwinConfig:
    """The ``twin:`` mapping of a YAML file (the same file ``live --rig`` reads)."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the twin config ({exc})") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("twin", {}), dict):
        raise ValueError(f"{path}: expected a mapping with a 'twin:' mapping of TwinConfig fields")
    try:
        return TwinConfig.from_dict(raw.get("twin", {}), where=f"{path}: twin")
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: twin: {exc}") from exc


@contextlib.contextmanager
def _stop_on_sigterm():
    """SIGTERM stops the twin as Ctrl-C does (servers closed, stats returned). A twin started in the
    background by a non-interactive shell inherits SIGINT ignored, so SIGTERM is how a caller
    (``benchmarks/bench_rig.py``, the tests) stops it reliably. Main thread only; restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    before = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


def serve_twin(config: TwinConfig, ports_file: Path | str | None = None, duration_s: float | None = None,
               view=None) -> dict:
    """Run the twin until Ctrl-C or SIGTERM (or ``duration_s``); ``ports_file`` receives the bound ports as JSON."""
    with _stop_on_sigterm(), Twin(config, view=view) as twin:
        if ports_file is not None:
            atomic.write_text(ports_file, json.dumps(twin.ports))
        print(f"twin serving {config.object}: " + ", ".join(f"{k} {v}" for k, v in twin.ports.items()), flush=True)
        try:
            if duration_s is None:
                while True:
                    time.sleep(1.0)
            else:
                time.sleep(duration_s)
        except KeyboardInterrupt:
            pass
        return twin.stats()


