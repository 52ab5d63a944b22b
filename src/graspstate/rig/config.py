"""``rig.yaml``: where each device of the rig is and how the loop runs a trial (docs/rig.md).

Sections ``xela``, ``rg2``, ``arm``, ``camera``, ``protocol`` and ``safety`` map onto the dataclasses
below; unknown keys fail naming the file and section. A file with a ``twin:`` section (the
digital twin's ``twin.yaml``) may leave the device sections out: they then point at the twin's
ports on its host, and the protocol follows the twin's trial timing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

from graspstate.domain import CAMERA_HZ, TACTILE_HZ
from graspstate.rig.twin import TwinConfig


@dataclass(frozen=True)
class XelaSettings:
    url: str = "ws://127.0.0.1:5000"
    sensor: str = "1"
    # "calibrated": the server's calibrated values taken as GSA counts -> pixels (domain.counts_to_pixels);
    # "raw": counts minus the unloaded baseline / counts_per_pixel (hardware.xela.TactileEncoder)
    encoding: str = "calibrated"
    counts_per_pixel: tuple[float, float, float] = (8.0, 8.0, 16.0)
    baseline_frames: int = 10

    def __post_init__(self) -> None:
        if self.encoding not in ("calibrated", "raw"):
            raise ValueError(f"xela.encoding must be 'calibrated' or 'raw', got {self.encoding!r}")
        if not str(self.url).startswith(("ws://", "wss://")):
            raise ValueError(f"xela.url must be a ws:// or wss:// URL, got {self.url!r}")


@dataclass(frozen=True)
class RG2Settings:
    host: str = "192.168.1.1"
    port: int = 502
    unit: int = 65
    fingertip_offset: bool = True  # grip with control 16: widths are between the fingertips (pads)
    busy_timeout_s: float = 3.0
    timeout_s: float = 1.0
    force_quantum_n: float | None = None  # 2.0 = the paper's older tool-flange RG2


@dataclass(frozen=True)
class ArmSettings:
    kind: str = "ur"  # "ur" (ur_rtde) or "twin" (the twin's arm endpoint)
    host: str = "192.168.1.2"
    port: int = 5030  # twin only
    acceleration_m_s2: float = 0.5  # ur only

    def __post_init__(self) -> None:
        if self.kind not in ("ur", "twin"):
            raise ValueError(f"arm.kind must be 'ur' or 'twin', got {self.kind!r}")


@dataclass(frozen=True)
class CameraSettings:
    source: Any = 0  # device index, file or stream URL (cv2.VideoCapture)
    size: int | None = None  # frame side after crop; None: the model's image size
    crop: Any = "center"  # "center", [x, y, w, h] or null
    jpeg_quality: int | None = 95  # frames through the dataset's JPEG (null: the stream is JPEG already)
    # "receipt": each frame stamped when the grab returned; "nominal": the trial's start plus
    # frame index / protocol.camera_hz, a steady frame clock (a triggered camera, or the twin's)
    stamps: str = "receipt"
    # "videocapture": cv2.VideoCapture(source); "mjpeg": an MJPEG-over-HTTP URL read part by part and
    # decoded with cv2.imdecode (libjpeg, as the dataset's frames; FFmpeg's decoder differs)
    reader: str = "videocapture"

    def __post_init__(self) -> None:
        if self.stamps not in ("receipt", "nominal"):
            raise ValueError(f"camera.stamps must be 'receipt' or 'nominal', got {self.stamps!r}")
        if self.reader not in ("videocapture", "mjpeg"):
            raise ValueError(f"camera.reader must be 'videocapture' or 'mjpeg', got {self.reader!r}")


@dataclass(frozen=True)
class ProtocolSettings:
    """The paper's grasp-and-lift, timed from the trial's first camera frame (DESIGN.md §5)."""

    close_at_s: float = 0.1
    lift_at_s: float = 0.45
    lift_mm: float = 20.0
    lift_speed_mm_s: float = 10.0
    hold_s: float = 0.2
    camera_hz: float = CAMERA_HZ
    tactile_hz: float = TACTILE_HZ

    def __post_init__(self) -> None:
        if not 0 <= self.close_at_s < self.lift_at_s:
            raise ValueError(f"protocol: need 0 <= close_at_s < lift_at_s, got {self.close_at_s}, {self.lift_at_s}")
        for name in ("lift_mm", "lift_speed_mm_s", "camera_hz", "tactile_hz"):
            if not getattr(self, name) > 0:
                raise ValueError(f"protocol.{name} must be > 0, got {getattr(self, name)}")

    def tick(self, seconds: float) -> int:
        """The first camera tick at or after ``seconds`` (ticks counted from the trial's first frame)."""
        return math.ceil(seconds * self.camera_hz - 1e-6)

    @property
    def end_tick(self) -> int:
        """The last tick: the end of the lift plus the hold (as the simulator's trials)."""
        return math.floor((self.lift_at_s + self.lift_mm / self.lift_speed_mm_s + self.hold_s) * self.camera_hz + 1e-9)


@dataclass(frozen=True)
class SafetySettings:
    stale_s: float = 0.1  # older tactile or camera data: hold the command (no adjustment)
    lost_s: float = 0.5  # no tactile or camera data this long, or the server gone: stop the lift
    sync_s: float = 0.01  # how long a camera frame waits for the tactile sample before it
    start_timeout_s: float = 5.0  # each device must deliver data within this at connect


@dataclass(frozen=True)
class RigConfig:
    xela: XelaSettings = field(default_factory=XelaSettings)
    rg2: RG2Settings = field(default_factory=RG2Settings)
    arm: ArmSettings = field(default_factory=ArmSettings)
    camera: CameraSettings = field(default_factory=CameraSettings)
    protocol: ProtocolSettings = field(default_factory=ProtocolSettings)
    safety: SafetySettings = field(default_factory=SafetySettings)
    tactile_jpeg_quality: int | None = 95  # tactile frames through the dataset's JPEG, as training saw them
    twin: TwinConfig | None = None

    @classmethod
    def from_dict(cls, raw: dict, where: str = "rig") -> "RigConfig":
        if not isinstance(raw, dict):
            raise ValueError(f"{where}: expected a mapping of rig sections")
        sections = {f.name: f for f in fields(cls)}
        unknown = sorted(set(raw) - set(sections))
        if unknown:
            raise ValueError(f"{where}: unknown section(s) {unknown}; expected a subset of {sorted(sections)}")
        twin = TwinConfig.from_dict(raw["twin"] or {}, f"{where}: twin") if "twin" in raw else None
        values: dict[str, Any] = {"twin": twin}
        if "tactile_jpeg_quality" in raw:
            values["tactile_jpeg_quality"] = raw["tactile_jpeg_quality"]
        for name, typ in (("xela", XelaSettings), ("rg2", RG2Settings), ("arm", ArmSettings),
                          ("camera", CameraSettings), ("protocol", ProtocolSettings), ("safety", SafetySettings)):
            given = raw.get(name) or {}
            if twin is not None:
                given = {**_twin_defaults(twin, name), **given}
            values[name] = _section(typ, given, f"{where}: {name}")
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: Path | str) -> "RigConfig":
        path = Path(path)
        try:
            raw = yaml.safe_load(path.read_text()) or {}
        except (OSError, yaml.YAMLError) as exc:
            raise ValueError(f"{path}: cannot read the rig config ({exc})") from exc
        return cls.from_dict(raw, where=str(path))

    def with_twin_ports(self, ports: dict) -> "RigConfig":
        """This config pointed at a running twin's bound ports (for twins on ephemeral ports)."""
        twin = replace(self.twin or TwinConfig(), **{k: v for k, v in ports.items() if k in
                                                     ("host", "xela_port", "modbus_port", "camera_port", "arm_port", "unit")})
        d = {name: _twin_defaults(twin, name) for name in ("xela", "rg2", "arm", "camera")}
        return replace(self, twin=twin, xela=replace(self.xela, **d["xela"]), rg2=replace(self.rg2, **d["rg2"]),
                       arm=replace(self.arm, **d["arm"]), camera=replace(self.camera, **d["camera"]))


def _twin_defaults(twin: TwinConfig, section: str) -> dict:
    h = twin.host
    if section == "xela":
        return {"url": f"ws://{h}:{twin.xela_port}", "encoding": "calibrated"}
    if section == "rg2":
        return {"host": h, "port": twin.modbus_port, "unit": twin.unit}
    if section == "arm":
        return {"kind": "twin", "host": h, "port": twin.arm_port}
    if section == "camera":
        return {"source": f"http://{h}:{twin.camera_port}/stream.mjpg", "jpeg_quality": None, "stamps": "nominal",
                "reader": "mjpeg"}
    if section == "protocol":
        t = twin.trial_config()
        return {"close_at_s": t.close_start_s, "lift_at_s": t.lift_start_s, "lift_mm": t.lift_mm,
                "lift_speed_mm_s": t.lift_speed_mm_s, "hold_s": t.hold_s, "camera_hz": t.camera_hz,
                "tactile_hz": t.tactile_hz}
    return {}


def _section(cls, values: dict, where: str):
    if not isinstance(values, dict):
        raise ValueError(f"{where}: expected a mapping, got {type(values).__name__}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {unknown}; expected a subset of {sorted(known)}")
    values = {k: tuple(v) if isinstance(v, list) and k != "crop" else v for k, v in values.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from exc
