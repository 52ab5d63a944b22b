"""The rig's four transports, opened together in a safe order and closed together.

:meth:`Rig.connect` opens the RG2 first and fails with :class:`RigError` if it is unreachable or
stays busy, then waits for data from the tactile pad and the camera, then connects the arm: any
failure closes what was opened and raises before anything moved. :class:`TactileDecoder` turns
XELA readings into the GSA layout's tactile pixels.
"""

from __future__ import annotations

import numpy as np

from graspstate.domain import GripperLimits, counts_to_pixels
from graspstate.hardware.arm import TwinArmClient, URArm
from graspstate.hardware.camera import Camera
from graspstate.hardware.rg2_client import RG2Client
from graspstate.hardware.transport import RigError
from graspstate.hardware.xela import TactileEncoder, XelaReading
from graspstate.hardware.xela_client import XelaClient
from graspstate.rig.config import RigConfig


class TactileDecoder:
    """XELA reading -> uint8 [4, 4, 3] pixels, or None while the raw encoder learns its baseline.

    ``calibrated``: the server's calibrated values taken as the pad's reading in the GSA encoding
    (:func:`graspstate.domain.counts_to_pixels`: magnitudes from 0, clipped to 0-255), which is what
    the simulated pad reads and the datasets hold (the twin serves exactly that);
    ``raw``: counts against the unloaded baseline (:class:`~graspstate.hardware.xela.TactileEncoder`),
    whose scale must match how a real dataset was encoded.
    """

    def __init__(self, encoding: str, counts_per_pixel=(8.0, 8.0, 16.0), baseline_frames: int = 10):
        self.encoding = encoding
        self.raw = TactileEncoder(tuple(counts_per_pixel), baseline_frames) if encoding == "raw" else None

    def __call__(self, reading: XelaReading) -> np.ndarray | None:
        if self.raw is not None:
            return self.raw.encode(reading.counts)
        if reading.calibrated is None:
            raise RigError(f"XELA sensor {reading.sensor!r} sends no calibrated values; set xela.encoding: raw")
        if reading.taxels != 16:
            raise RigError(f"XELA sensor {reading.sensor!r} has {reading.taxels} taxels; this rig's pad has 16 (4x4)")
        return counts_to_pixels(reading.calibrated.reshape(4, 4, 3))


class Rig:
    """Transports of one rig config; ``image_size`` is the model's (camera frames are resized to it)."""

    def __init__(self, config: RigConfig, image_size: int | None = None):
        self.config = config
        self.image_size = config.camera.size or image_size
        self.gripper: RG2Client | None = None
        self.tactile: XelaClient | None = None
        self.camera: Camera | None = None
        self.arm = None
        self.decoder = TactileDecoder(config.xela.encoding, config.xela.counts_per_pixel, config.xela.baseline_frames)

    @property
    def is_twin(self) -> bool:
        return isinstance(self.arm, TwinArmClient)

    def connect(self) -> "Rig":
        c, wait = self.config, self.config.safety.start_timeout_s
        try:
            self.gripper = RG2Client(c.rg2.host, c.rg2.port, c.rg2.unit,
                                     GripperLimits(force_quantum_n=c.rg2.force_quantum_n),
                                     fingertip_offset=c.rg2.fingertip_offset, timeout_s=c.rg2.timeout_s,
                                     busy_timeout_s=c.rg2.busy_timeout_s)
            self.gripper.connect()
            self.tactile = XelaClient(c.xela.url, c.xela.sensor).start(wait_s=wait)
            self.camera = Camera(c.camera.source, self.image_size, c.camera.crop,
                                 reader=c.camera.reader).start(wait_s=wait)
            if c.arm.kind == "twin":
                self.arm = TwinArmClient(c.arm.host, c.arm.port).connect()
            else:
                self.arm = URArm(c.arm.host, acceleration_m_s2=c.arm.acceleration_m_s2)
            self.arm.pose()  # the arm answers before anything moves
        except BaseException:
            self.close()
            raise
        return self

    def prepare(self, object_name: str, seed: int = 0) -> float | None:
        """Put the object in the gripper's reach: the twin resets (returns its trial clock's start,
        epoch s); on the real rig the operator places it (None)."""
        if self.is_twin:
            return float(self.arm.request("reset", object=object_name, seed=seed)["t0"])
        input(f"place {object_name} between the open fingers and press Enter ")
        return None

    def truth(self, upto: int) -> dict | None:
        """The twin's true state per tick 0..``upto`` and the outcome at ``upto`` (None on a real rig)."""
        if not self.is_twin:
            return None
        reply = self.arm.request("truth", upto=int(upto))
        return {"columns": reply["columns"], "rows": reply["rows"], "outcome": reply["outcome"]}

    def counters(self) -> dict:
        out = {}
        for name in ("gripper", "tactile", "camera", "arm"):
            dev = getattr(self, name)
            if dev is not None and hasattr(dev, "counters"):
                out[name] = dict(dev.counters)
        if self.tactile is not None:
            out["tactile"]["missed"] = self.tactile.missed
        return out

    def close(self) -> None:
        for dev in (self.arm, self.camera, self.tactile, self.gripper):
            if dev is not None:
                try:
                    dev.close()
                except Exception:  # noqa: BLE001 - closing everything even when one fails
                    pass

    def __enter__(self) -> "Rig":
        return self.connect()

    def __exit__(self, *exc) -> None:
        self.close()
