"""The simulated rig's two sensors: the 4x4 three-axis taxel pad and the offscreen wrist camera.

Taxels: MuJoCo's touch-grid plugin reads nothing on flex contacts (DESIGN.md §5), so the pad's
reading is built from ``mj_contactForce`` over the pad's contact points. Each contact's force is
spread over the taxels with a Gaussian kernel (the elastomer cover of a uSkin spreads a point load
over neighbouring taxels), so a contact's share is preserved and the total equals the contact force.

Tactile image (the GSA layout's 4x4 RGB JPG, R, G, B = x, y, z): the shared encoding of
:func:`graspstate.domain.tactile_to_pixels` at the simulator's full scale
(``domain.TACTILE_FULL_SCALE_N``)::

    R = 128 + 127 * shear_x / TACTILE_SHEAR_FULL_SCALE_N     (x: along the pad, horizontal)
    G = 128 + 127 * shear_y / TACTILE_SHEAR_FULL_SCALE_N     (y: along the pad, vertical, up > 0)
    B = 255 * normal / TACTILE_NORMAL_FULL_SCALE_N           (z: pressing into the pad > 0)

clipped to 0-255 and rounded; forces are per taxel in newtons.

The pad's output is not the contact force itself: :class:`TactileSensorModel` turns it into what a
XELA uSkin reports (per-taxel gains and offsets, baseline drift, crosstalk between neighbouring
taxels, white noise, saturation, and a few dead or stuck channels, as in the real recordings). A
noiseless force readout would make the tactile stream an unrealistic shortcut.
"""

from __future__ import annotations

import os
import threading
import sys
from dataclasses import dataclass, fields

import mujoco
import numpy as np

from graspstate.checks import check_number_fields
from graspstate.domain import TACTILE_FULL_SCALE_N, TAXEL_GRID, pixels_to_tactile, tactile_to_pixels
from graspstate.sim.scene import PAD_HALF_MM

TAXEL_ROWS, TAXEL_COLS = TAXEL_GRID
SPREAD_SIGMA_TAXELS = 0.6  # Gaussian spread of a point load, in taxel pitches


@dataclass(frozen=True)
class TactileSensorModel:
    """How a uSkin-like pad distorts the true taxel forces; every field 0 gives the ideal sensor.

    Per trial (drawn once from the trial's seed): a sensitivity gain per taxel and axis,
    uniform in ``1 +- gain_spread``; a baseline offset per taxel and axis, N(0, ``offset_n``);
    a baseline drift rate, N(0, ``drift_n_per_s``) per second; dead channels (read 0) with
    probability ``dead_channel_prob`` and channels stuck at full scale (like the real recordings'
    channels pinned at 1.0) with probability ``stuck_channel_prob``. Per reading: each taxel also
    picks up ``crosstalk`` times the load of each of its 4-neighbours, white noise N(0, ``noise_n``)
    is added, and the normal axis saturates at ``saturation_n`` (shear at ``shear_saturation_n``;
    0 disables saturation).
    """

    noise_n: float = 0.03
    offset_n: float = 0.05
    gain_spread: float = 0.25
    drift_n_per_s: float = 0.03
    crosstalk: float = 0.06
    saturation_n: float = 1.5
    shear_saturation_n: float = 0.6
    dead_channel_prob: float = 0.02
    stuck_channel_prob: float = 0.01

    def __post_init__(self) -> None:
        check_number_fields(self, low=0.0)
        for name in ("gain_spread", "dead_channel_prob", "stuck_channel_prob"):
            if getattr(self, name) >= 1:
                raise ValueError(f"TactileSensorModel.{name}={getattr(self, name)!r}: expected a number below 1")
        if self.dead_channel_prob + self.stuck_channel_prob >= 1:
            raise ValueError("TactileSensorModel: dead_channel_prob + stuck_channel_prob must be below 1")

    @classmethod
    def ideal(cls) -> "TactileSensorModel":
        """The undistorted force readout (every effect off)."""
        return cls(**{f.name: 0.0 for f in fields(cls)})


class _SensorInstance:
    """One pad's drawn imperfections (fixed for a trial) and the per-reading distortion."""

    def __init__(self, model: TactileSensorModel, rng: np.random.Generator):
        shape = (TAXEL_ROWS, TAXEL_COLS, 3)
        self.model, self.rng = model, rng
        self.gain = rng.uniform(1.0 - model.gain_spread, 1.0 + model.gain_spread, shape)
        self.offset = rng.normal(0.0, 1.0, shape) * model.offset_n
        self.drift = rng.normal(0.0, 1.0, shape) * model.drift_n_per_s
        u = rng.random(shape)
        self.dead = u < model.dead_channel_prob
        self.stuck = (~self.dead) & (u < model.dead_channel_prob + model.stuck_channel_prob)
        self.full_scale = np.broadcast_to(np.array(TACTILE_FULL_SCALE_N), shape)

    def _finish(self, reading: np.ndarray) -> np.ndarray:
        m = self.model
        if m.saturation_n > 0:
            reading[..., 2] = np.minimum(reading[..., 2], m.saturation_n)
        if m.shear_saturation_n > 0:
            reading[..., :2] = np.clip(reading[..., :2], -m.shear_saturation_n, m.shear_saturation_n)
        reading[self.dead] = 0.0
        reading[self.stuck] = self.full_scale[self.stuck]
        return reading

    def idle(self, time_s: float) -> np.ndarray:
        """The noise-free reading of an unloaded pad at ``time_s`` (offset + drift, dead/stuck channels)."""
        return self._finish(self.offset + self.drift * time_s)

    def apply(self, forces: np.ndarray, time_s: float) -> np.ndarray:
        """True taxel forces [4, 4, 3] (N) -> what the sensor reports at ``time_s``."""
        m = self.model
        coupled = forces
        if m.crosstalk > 0:
            padded = np.pad(forces, ((1, 1), (1, 1), (0, 0)))
            neighbours = padded[:-2, 1:-1] + padded[2:, 1:-1] + padded[1:-1, :-2] + padded[1:-1, 2:]
            coupled = forces + m.crosstalk * neighbours
        reading = self.gain * coupled + self.offset + self.drift * time_s
        if m.noise_n > 0:
            reading = reading + self.rng.normal(0.0, m.noise_n, reading.shape)
        return self._finish(reading)


class TaxelPad:
    """Bins the contact forces on one pad geom into a [4, 4, 3] array (shear x, shear y, normal) in N.

    Row 0 is the top row of the pad, column 0 the -y edge; taxels are numbered row by row.
    :meth:`read` reports through ``sensor`` (the ideal readout when None); the undistorted forces
    of the last reading stay in ``last_true`` (the ground truth, e.g. the state's normal force).
    """

    def __init__(self, model: mujoco.MjModel, geom_name: str, inward_axis: float = 1.0,
                 sensor: TactileSensorModel | None = None, rng: np.random.Generator | None = None):
        self.model = model
        self.geom_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom_name)
        if self.geom_id < 0:
            raise ValueError(f"the scene has no geom named {geom_name!r} for the taxel pad")
        self.inward = float(inward_axis)  # +1: the pad's local +x points at the object
        half_w, half_h = PAD_HALF_MM[1] / 1000.0, PAD_HALF_MM[2] / 1000.0
        pitch_u, pitch_v = 2 * half_w / TAXEL_COLS, 2 * half_h / TAXEL_ROWS
        self._centres_u = -half_w + pitch_u * (np.arange(TAXEL_COLS) + 0.5)
        self._centres_v = half_h - pitch_v * (np.arange(TAXEL_ROWS) + 0.5)  # row 0 at the top
        self._sigma = SPREAD_SIGMA_TAXELS * 0.5 * (pitch_u + pitch_v)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.sensor = _SensorInstance(sensor if sensor is not None else TactileSensorModel.ideal(), self.rng)
        self.last_true = np.zeros((TAXEL_ROWS, TAXEL_COLS, 3), dtype=np.float32)
        self._f6 = np.zeros(6)

    def contact_forces(self, data: mujoco.MjData) -> list[tuple[np.ndarray, np.ndarray]]:
        """(pad-local position, pad-local force on the pad) for every contact touching the pad."""
        rot = data.geom_xmat[self.geom_id].reshape(3, 3)
        centre = data.geom_xpos[self.geom_id]
        out = []
        for i in range(data.ncon):
            c = data.contact[i]
            if c.geom[0] != self.geom_id and c.geom[1] != self.geom_id:
                continue
            mujoco.mj_contactForce(self.model, data, i, self._f6)
            on_geom2 = c.frame.reshape(3, 3).T @ self._f6[:3]  # world frame, acting on geom2
            on_pad = on_geom2 if c.geom[1] == self.geom_id else -on_geom2
            out.append((rot.T @ (c.pos - centre), rot.T @ on_pad))
        return out

    def true_forces(self, data: mujoco.MjData) -> np.ndarray:
        """The undistorted contact forces now: float64 [4, 4, 3] = (shear x, shear y, normal), in N."""
        forces = np.zeros((TAXEL_ROWS, TAXEL_COLS, 3))
        for pos, f in self.contact_forces(data):
            du = (self._centres_u - pos[1]) ** 2
            dv = (self._centres_v - pos[2]) ** 2
            w = np.exp(-(dv[:, None] + du[None, :]) / (2 * self._sigma**2))
            w /= w.sum()
            # normal: the object pushes the pad outwards, i.e. against its inward axis
            forces += w[..., None] * np.array([f[1], f[2], -self.inward * f[0]])
        return forces

    def read(self, data: mujoco.MjData) -> np.ndarray:
        """The sensor's reading now: float32 [4, 4, 3] = (shear x, shear y, normal) per taxel, in N."""
        forces = self.true_forces(data)
        self.last_true = forces.astype(np.float32)
        return self.sensor.apply(forces, float(data.time)).astype(np.float32)


def tactile_to_image(forces: np.ndarray) -> np.ndarray:
    """Taxel forces [..., 4, 4, 3] (N) -> the GSA tactile pixels (uint8, R, G, B = x, y, z)."""
    return tactile_to_pixels(forces, TACTILE_FULL_SCALE_N)


def image_to_tactile(pixels: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tactile_to_image` (up to rounding and clipping), in N."""
    return pixels_to_tactile(pixels, TACTILE_FULL_SCALE_N)


# ---------------------------------------------------------------- offscreen camera

class RenderingUnavailable(RuntimeError):
    """No offscreen OpenGL backend works; the message says how to choose one with MUJOCO_GL."""


_BACKEND: type | None = None


def _import_backend(name: str) -> type:
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        if os.environ.get("PYOPENGL_PLATFORM", "osmesa") != "osmesa":
            # PyOpenGL binds its platform on first import: re-bind it for OSMesa
            os.environ["PYOPENGL_PLATFORM"] = "osmesa"
            for mod in [m for m in sys.modules if m == "OpenGL" or m.startswith("OpenGL.")]:
                del sys.modules[mod]
            sys.modules.pop("mujoco.osmesa", None)
        from mujoco.osmesa import GLContext
    elif name == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise RenderingUnavailable(f"MUJOCO_GL={name!r} is not supported here: use egl or osmesa")
    ctx = GLContext(8, 8)  # prove the backend works before handing it to the renderer
    ctx.make_current()
    ctx.free()
    return GLContext


def gl_backend() -> type:
    """The OpenGL context class: MUJOCO_GL when set, else EGL with OSMesa as the fallback."""
    global _BACKEND
    if _BACKEND is not None:
        return _BACKEND
    # Mesa's software rasteriser would start a thread per core; for 112-pixel frames that only
    # contends with the physics and with the other generator workers: one core per process.
    os.environ.setdefault("LP_NUM_THREADS", "1")
    requested = os.environ.get("MUJOCO_GL", "").strip().lower()
    candidates = [requested] if requested else ["egl", "osmesa"]
    errors = []
    for name in candidates:
        try:
            _BACKEND = _import_backend(name)
            break
        except RenderingUnavailable:
            raise
        except Exception as exc:  # noqa: BLE001 - every backend failure is reported below
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    else:
        raise RenderingUnavailable(
            "no offscreen OpenGL backend for the wrist camera (tried " + "; ".join(errors) + "). "
            "Set MUJOCO_GL=egl (needs libEGL, e.g. Mesa) or MUJOCO_GL=osmesa (needs libOSMesa)."
        )
    return _BACKEND


_CONTEXTS: dict[tuple[int, int, int], object] = {}


def _shared_context(width: int, height: int):
    """One OpenGL context per frame size per thread, reused by every trial: creating one (and
    JIT-compiling Mesa's shaders for it) costs ~0.1 s, a tenth of a whole trial. Per thread
    because an EGL context is current on one thread only (the twin renders on its own)."""
    key = (threading.get_ident(), width, height)
    if key not in _CONTEXTS:
        _CONTEXTS[key] = gl_backend()(width, height)
    ctx = _CONTEXTS[key]
    ctx.make_current()
    return ctx


class WristCamera:
    """Offscreen RGB renderer of the gripper's wrist camera (shadows/multisampling off for speed).

    The MuJoCo render context belongs to the model; the OpenGL context is shared per process.
    """

    def __init__(self, model: mujoco.MjModel, size: int, camera: str = "wrist"):
        if not 8 <= int(size) <= 1024:
            raise ValueError(f"image size {size} outside 8-1024 pixels")
        self.size = int(size)
        if model.vis.global_.offwidth < self.size or model.vis.global_.offheight < self.size:
            raise ValueError(f"the model's offscreen buffer is smaller than {self.size}x{self.size}")
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if cam_id < 0:
            raise ValueError(f"the scene has no camera named {camera!r}")
        self.model = model
        self._ctx = _shared_context(self.size, self.size)
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_50)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._scene = mujoco.MjvScene(model, maxgeom=1000)
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._camera.fixedcamid = cam_id
        self._rect = mujoco.MjrRect(0, 0, self.size, self.size)
        self._buffer = np.empty((self.size, self.size, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The current view as uint8 [size, size, 3], top row first."""
        if self._mjr is None:
            raise RuntimeError("the camera is closed")
        self._ctx.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        mujoco.mjr_render(self._rect, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._buffer, None, self._rect, self._mjr)
        return np.flipud(self._buffer).copy()

    def close(self) -> None:
        if self._mjr is not None:
            self._ctx.make_current()
            self._mjr.free()
            self._mjr = None
