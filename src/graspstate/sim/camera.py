"""The wrist camera's view: its pose (nominal, shifted or jittered per trial), the scene's look
(lighting, exposure, background clutter, procedural textures) and the rendered, exposed frame.

Ranges live in the data file ``camera.yaml`` (:func:`load_camera_ranges`). A trial's look is drawn
from its own random stream (``seed`` and a fixed tag), separate from the physics and the tactile
sensor's draws: switching the visual randomisation on or off never changes a trial's physics, its
label or its tactile readings. Everything here is visual only (no contacts, no mass).
"""

from __future__ import annotations

import functools
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path

import cv2
import mujoco
import numpy as np
import yaml

from graspstate.sim.textures import make_texture

CAMERA_RANGES_PATH = Path(__file__).with_name("camera.yaml")
POSE_COLUMNS = ("x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg", "fovy_deg")
LOOK_STREAM_TAG = 0x15CA  # the look's random stream: default_rng([seed, LOOK_STREAM_TAG])
NOMINAL_TABLE_SEED = 7  # the table's texture when the scene is not randomised
OBJECT_TEXTURE_PX, TABLE_TEXTURE_PX, CLUTTER_TEXTURE_PX = 128, 128, 64
CLUTTER_SHAPES = ("box", "cylinder", "sphere", "capsule")
MAX_CLUTTER = 12


@dataclass(frozen=True)
class CameraPose:
    """Camera pose in the lift stage's frame: position (mm), pitch below the horizontal looking
    towards +y, roll about the view axis, vertical field of view (degrees)."""

    x_mm: float
    y_mm: float
    z_mm: float
    pitch_deg: float
    roll_deg: float
    fovy_deg: float

    def __post_init__(self) -> None:
        if not 5.0 <= self.pitch_deg <= 90.0:
            raise ValueError(f"camera pitch {self.pitch_deg:g} deg outside 5-90 (must look down at the fingers)")
        if not 10.0 <= self.fovy_deg <= 120.0:
            raise ValueError(f"camera field of view {self.fovy_deg:g} deg outside 10-120")
        if abs(self.roll_deg) > 45.0:
            raise ValueError(f"camera roll {self.roll_deg:g} deg outside +-45")

    def xyaxes(self) -> tuple[float, ...]:
        """MJCF ``xyaxes``: the camera looks along its -z, x to the right, y up."""
        th, ph = math.radians(self.pitch_deg), math.radians(self.roll_deg)
        x = np.array([1.0, 0.0, 0.0])
        y = np.array([0.0, math.sin(th), math.cos(th)])
        xr, yr = math.cos(ph) * x + math.sin(ph) * y, -math.sin(ph) * x + math.cos(ph) * y
        return tuple(float(v) for v in (*xr, *yr))

    def as_row(self) -> np.ndarray:
        return np.array([getattr(self, c) for c in POSE_COLUMNS], np.float64)


@dataclass(frozen=True)
class CameraRanges:
    """The contents of ``camera.yaml`` (see the file for what each range means)."""

    nominal: CameraPose
    supersample: int
    jitter: dict[str, float]
    lighting: dict
    exposure: dict
    clutter: dict


def _pair(value, where: str, low: float = -math.inf, high: float = math.inf) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: expected [low, high], got {value!r}") from None
    if not (low <= lo <= hi <= high):
        raise ValueError(f"{where}: expected {low:g} <= low <= high <= {high:g}, got {value!r}")
    return lo, hi


def _number(value, where: str, low: float = 0.0) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < low:
        raise ValueError(f"{where}: expected a number >= {low:g}, got {value!r}")
    return float(value)


def load_camera_ranges(path: str | Path = CAMERA_RANGES_PATH) -> CameraRanges:
    """Read and check ``camera.yaml``; a bad field fails naming the file and the field."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the camera ranges ({exc})") from exc
    sections = ("nominal", "view_jitter", "lighting", "exposure", "clutter")
    if not isinstance(raw, dict) or any(not isinstance(raw.get(s), dict) for s in sections):
        raise ValueError(f"{path}: expected the mappings {list(sections)}")
    n = raw["nominal"]
    try:
        pos = [float(v) for v in n["pos_mm"]]
        if len(pos) != 3:
            raise ValueError
        nominal = CameraPose(*pos, float(n["pitch_deg"]), float(n["roll_deg"]), float(n["fovy_deg"]))
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"{path}: nominal: expected pos_mm [x, y, z], pitch_deg, roll_deg, fovy_deg ({exc})") from None
    supersample = n.get("supersample", 1)
    if isinstance(supersample, bool) or not isinstance(supersample, int) or not 1 <= supersample <= 4:
        raise ValueError(f"{path}: nominal.supersample: expected an integer 1-4, got {supersample!r}")
    jitter = {k: _number(raw["view_jitter"].get(k), f"{path}: view_jitter.{k}")
              for k in ("x_mm", "y_mm", "z_mm", "pitch_deg", "roll_deg", "fovy_deg")}
    li, ex, cl = raw["lighting"], raw["exposure"], raw["clutter"]
    lighting = {k: _pair(li.get(k), f"{path}: lighting.{k}", 0.0, 2.0)
                for k in ("ambient", "diffuse", "lamp_diffuse", "colour_temperature")}
    lighting["lamp_offset_m"] = _number(li.get("lamp_offset_m"), f"{path}: lighting.lamp_offset_m")
    exposure = {"gain_ev": _number(ex.get("gain_ev"), f"{path}: exposure.gain_ev"),
                "gamma": _pair(ex.get("gamma"), f"{path}: exposure.gamma", 0.2, 5.0),
                "white_balance": _number(ex.get("white_balance"), f"{path}: exposure.white_balance"),
                "noise_dn": _pair(ex.get("noise_dn"), f"{path}: exposure.noise_dn", 0.0, 64.0),
                "vignetting": _pair(ex.get("vignetting"), f"{path}: exposure.vignetting", 0.0, 1.0)}
    count = _pair(cl.get("count"), f"{path}: clutter.count", 0, MAX_CLUTTER)
    area = cl.get("area_mm")
    if not (isinstance(area, list) and len(area) == 4 and area[0] < area[1] and area[2] < area[3]):
        raise ValueError(f"{path}: clutter.area_mm: expected [x_min, x_max, y_min, y_max], got {area!r}")
    clutter = {"count": (int(count[0]), int(count[1])), "size_mm": _pair(cl.get("size_mm"), f"{path}: clutter.size_mm", 1.0, 200.0),
               "keep_out_mm": _number(cl.get("keep_out_mm"), f"{path}: clutter.keep_out_mm"),
               "area_mm": tuple(float(v) for v in area)}
    return CameraRanges(nominal, supersample, jitter, lighting, exposure, clutter)


_RANGES: CameraRanges | None = None


def camera_ranges() -> CameraRanges:
    """The packaged ``camera.yaml`` (read once per process)."""
    global _RANGES
    if _RANGES is None:
        _RANGES = load_camera_ranges()
    return _RANGES


@dataclass(frozen=True)
class ClutterItem:
    shape: str
    size_m: tuple[float, float, float]
    pos_m: tuple[float, float, float]  # on the table: z is the half height
    yaw_deg: float
    rgba: tuple[float, float, float, float]
    texture: int  # index into Look.clutter_textures


@dataclass
class Look:
    """One trial's camera pose and scene appearance (visual only)."""

    pose: CameraPose
    headlight: tuple[float, float]  # ambient, diffuse
    lamp_pos: tuple[float, float, float]
    lamp_rgb: tuple[float, float, float]
    gain: np.ndarray  # per-channel exposure gain (exposure x white balance)
    gamma: float
    noise_dn: float
    vignetting: float
    table_texture: np.ndarray
    object_texture: np.ndarray | None  # None: the checker
    clutter: list[ClutterItem] = field(default_factory=list)
    clutter_textures: list[np.ndarray] = field(default_factory=list)
    frame_rng: np.random.Generator = field(default_factory=lambda: np.random.default_rng(0))
    supersample: int = 1

    def summary(self) -> dict:
        """What a case records about its look (JSON-able)."""
        return {"pose": asdict(self.pose), "headlight": list(self.headlight), "lamp_rgb": list(self.lamp_rgb),
                "gain": [float(g) for g in self.gain], "gamma": self.gamma, "noise_dn": self.noise_dn,
                "vignetting": self.vignetting, "photo_texture": self.object_texture is not None,
                "clutter": len(self.clutter)}


def _around(rng: np.random.Generator, lo: float, hi: float, scale: float) -> float:
    """Uniform in [lo, hi] shrunk about its midpoint by ``scale`` (0: the midpoint)."""
    mid, half = (lo + hi) / 2.0, (hi - lo) / 2.0 * scale
    return float(rng.uniform(mid - half, mid + half)) if half > 0 else mid


def view_pose(config, rng: np.random.Generator, ranges: CameraRanges) -> CameraPose:
    """The nominal pose + the config's fixed shift + (view_jitter > 0) a uniform per-trial jitter."""
    n, j, s = ranges.nominal, ranges.jitter, float(config.view_jitter)
    shift = (config.camera_dx_mm, config.camera_dy_mm, config.camera_dz_mm,
             config.camera_pitch_deg, config.camera_roll_deg, config.camera_fov_deg)
    base = n.as_row() + np.asarray(shift, np.float64)
    if s > 0:
        base = base + np.array([rng.uniform(-s * j[c], s * j[c]) for c in POSE_COLUMNS])
    return CameraPose(*(float(v) for v in base))


def check_view(config, ranges: CameraRanges | None = None) -> None:
    """Raise ValueError when the config's shift plus its full jitter can leave the valid poses."""
    ranges = ranges or camera_ranges()
    n, j, s = ranges.nominal, ranges.jitter, float(config.view_jitter)
    shift = np.array([config.camera_dx_mm, config.camera_dy_mm, config.camera_dz_mm,
                      config.camera_pitch_deg, config.camera_roll_deg, config.camera_fov_deg], np.float64)
    half = s * np.array([j[c] for c in POSE_COLUMNS])
    for corner in (-1.0, 1.0):
        CameraPose(*(float(v) for v in n.as_row() + shift + corner * half))


def draw_look(config, seed: int, ranges: CameraRanges | None = None) -> Look:
    """The look of the trial with this ``seed`` under a TrialConfig-like ``config`` (fields
    ``view_jitter``, ``camera_*`` shifts, ``scene_randomisation``, ``photo_textures``)."""
    ranges = ranges or camera_ranges()
    rng = np.random.default_rng([int(seed), LOOK_STREAM_TAG])
    pose = view_pose(config, rng, ranges)
    s = float(config.scene_randomisation)
    li, ex, cl = ranges.lighting, ranges.exposure, ranges.clutter
    headlight = (_around(rng, *li["ambient"], s), _around(rng, *li["diffuse"], s))
    off = s * li["lamp_offset_m"]
    lamp_pos = (float(rng.uniform(-off, off)) if off else 0.0, -0.3 + (float(rng.uniform(-off, off)) if off else 0.0), 0.6)
    level = _around(rng, *li["lamp_diffuse"], s)
    temp = _around(rng, *li["colour_temperature"], s)
    lamp_rgb = (level * temp, level, level / temp)
    wb = 1.0 + rng.uniform(-s * ex["white_balance"], s * ex["white_balance"], 3) if s > 0 else np.ones(3)
    gain = wb * 2.0 ** (float(rng.uniform(-s * ex["gain_ev"], s * ex["gain_ev"])) if s > 0 else 0.0)
    gamma = _around(rng, *ex["gamma"], s)
    noise = _around(rng, *ex["noise_dn"], s)
    vignetting = _around(rng, *ex["vignetting"], s)
    table_rng = rng if s > 0 else np.random.default_rng(NOMINAL_TABLE_SEED)
    table = make_texture(table_rng, TABLE_TEXTURE_PX, None if s > 0 else "wood")
    photo = rng.random() < float(config.photo_textures)
    obj_tex = make_texture(rng, OBJECT_TEXTURE_PX) if photo else None
    items: list[ClutterItem] = []
    textures: list[np.ndarray] = []
    lo, hi = cl["count"]
    n_items = int(rng.integers(lo, lo + int(round(s * (hi - lo))) + 1)) if s > 0 else 0
    if n_items:
        textures = [make_texture(rng, CLUTTER_TEXTURE_PX) for _ in range(2)]
        x0, x1, y0, y1 = (v / 1000.0 for v in cl["area_mm"])
        keep = cl["keep_out_mm"] / 1000.0
        for _ in range(n_items):
            for _attempt in range(20):
                x, y = float(rng.uniform(x0, x1)), float(rng.uniform(y0, y1))
                if math.hypot(x, y) >= keep:
                    break
            else:
                continue
            shape = CLUTTER_SHAPES[int(rng.integers(len(CLUTTER_SHAPES)))]
            a, b, c = (float(rng.uniform(*cl["size_mm"])) / 2000.0 for _ in range(3))
            size = {"box": (a, b, c), "cylinder": (a, c, 0.0), "sphere": (a, 0.0, 0.0), "capsule": (a * 0.6, c, 0.0)}[shape]
            half_h = {"box": c, "cylinder": c, "sphere": a, "capsule": a * 0.6}[shape]
            tint = tuple(float(v) for v in rng.uniform(0.5, 1.0, 3)) + (1.0,)
            items.append(ClutterItem(shape, size, (x, y, half_h), float(rng.uniform(0, 180)), tint,
                                     int(rng.integers(len(textures)))))
    frame_rng = np.random.default_rng([int(seed), LOOK_STREAM_TAG, 1])
    return Look(pose, headlight, lamp_pos, lamp_rgb, np.asarray(gain, np.float32), gamma, noise, vignetting, table,
                obj_tex, items, textures, frame_rng, ranges.supersample)


_NOMINAL_CONFIG = dict(view_jitter=0.0, camera_dx_mm=0.0, camera_dy_mm=0.0, camera_dz_mm=0.0, camera_pitch_deg=0.0,
                       camera_roll_deg=0.0, camera_fov_deg=0.0, scene_randomisation=0.0, photo_textures=0.0)


@functools.lru_cache(maxsize=1)
def nominal_look() -> Look:
    """The fixed look: nominal pose, lighting and exposure, no clutter, the checker on the object."""
    from types import SimpleNamespace

    return draw_look(SimpleNamespace(**_NOMINAL_CONFIG), 0)


def write_textures(model: mujoco.MjModel, look: Look) -> None:
    """Copy the look's procedural textures into the compiled model (before any render context
    uploads them): ``table_tex``, ``obj_tex`` (when it has a photo texture), ``clutter_tex<i>``."""
    named = {"table_tex": look.table_texture}
    if look.object_texture is not None:
        named["obj_tex"] = look.object_texture
    named.update({f"clutter_tex{i}": t for i, t in enumerate(look.clutter_textures)})
    for name, img in named.items():
        tid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_TEXTURE, name)
        if tid < 0:
            raise RuntimeError(f"the scene has no texture {name!r} for the look")
        h, w, c = int(model.tex_height[tid]), int(model.tex_width[tid]), int(model.tex_nchannel[tid])
        if img.shape != (h, w, 3) or c != 3:
            raise RuntimeError(f"texture {name!r}: the scene has {h}x{w}x{c}, the look {img.shape}")
        adr = int(model.tex_adr[tid])
        model.tex_data[adr:adr + h * w * 3] = img.reshape(-1)


def expose(frame: np.ndarray, look: Look, size: int) -> np.ndarray:
    """What the camera's sensor makes of a rendered frame: area-resized to ``size`` (the dataset's
    crop-and-resize), exposure gain and white balance, gamma, vignetting, per-pixel noise."""
    if frame.shape[0] != size:
        frame = cv2.resize(frame, (size, size), interpolation=cv2.INTER_AREA)
    img = frame.astype(np.float32) * (look.gain / 255.0)
    img = np.clip(img, 0.0, 1.0) ** look.gamma
    if look.vignetting > 0:
        yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
        r2 = ((xx - (size - 1) / 2) ** 2 + (yy - (size - 1) / 2) ** 2) / (2 * ((size - 1) / 2) ** 2)
        img *= (1.0 - look.vignetting * r2)[..., None]
    img = img * 255.0
    if look.noise_dn > 0:
        img += look.frame_rng.standard_normal(img.shape, dtype=np.float32) * look.noise_dn
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


__all__ = [
    "CAMERA_RANGES_PATH", "POSE_COLUMNS", "CameraPose", "CameraRanges", "ClutterItem", "Look", "camera_ranges", "check_view",
    "draw_look", "expose", "nominal_look", "load_camera_ranges", "view_pose", "write_textures",
]
