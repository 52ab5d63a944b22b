"""The vocabulary every layer shares: grasp states, sensor rates and grids, the gripper, the
tactile pixel encoding and the paper's model sizes.

One home, imported by ``data``, ``sim``, ``models``, ``training``, ``control``, ``hardware`` and
``app``; it imports nothing from graspstate, so any layer may use it without pulling in another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np


# ---------------------------------------------------------------------- grasp states


class GraspState(IntEnum):
    """The three grasp states (the GSA case-name label): a grasp slips, holds, or crushes."""

    SLIDING = 0
    APPROPRIATE = 1
    EXCESSIVE = 2


SLIDING, APPROPRIATE, EXCESSIVE = GraspState.SLIDING, GraspState.APPROPRIATE, GraspState.EXCESSIVE
LABELS: tuple[str, ...] = tuple(s.name.lower() for s in GraspState)  # ("sliding", "appropriate", "excessive")
NUM_CLASSES = len(GraspState)


# ---------------------------------------------------------------------- sensors and inputs

CAMERA_HZ, TACTILE_HZ = 30.0, 60.0  # the rig's nominal rates (wrist camera, XELA pad)
TACTILE_PER_VISUAL = 2  # tactile frames per visual frame: a window of m camera frames holds 2m taxel frames
TAXEL_GRID: tuple[int, int] = (4, 4)  # XELA uSkin pad: 4 x 4 taxels, numbered row by row
TAXELS = TAXEL_GRID[0] * TAXEL_GRID[1]
INPUT_CHANNELS = 3  # RGB for the camera, (x, y, z) for the taxels
MODALITIES: tuple[str, ...] = ("fusion", "visual", "tactile")


# ---------------------------------------------------------------------- tactile pixel encoding

# A tactile frame is stored as 4x4 RGB pixels, R, G, B = x, y, z. A reading ``v`` (in any unit)
# becomes ``zero + span * v / full_scale`` per axis, rounded and clipped to 0-255: shear is centred
# on 128 (+-127 at +-full scale), normal force starts at 0 (255 at full scale).
TACTILE_PIXEL_ZERO = (128.0, 128.0, 0.0)
TACTILE_PIXEL_SPAN = (127.0, 127.0, 255.0)
# Full scale of the simulator's tactile JPGs in N (shear x, shear y, normal).
TACTILE_SHEAR_FULL_SCALE_N = 1.0
TACTILE_NORMAL_FULL_SCALE_N = 6.0
TACTILE_FULL_SCALE_N = (TACTILE_SHEAR_FULL_SCALE_N, TACTILE_SHEAR_FULL_SCALE_N, TACTILE_NORMAL_FULL_SCALE_N)


def tactile_to_pixels(values: np.ndarray, full_scale=TACTILE_FULL_SCALE_N) -> np.ndarray:
    """Readings ``[..., 3]`` (x, y, z; ``full_scale`` in the same unit) -> tactile pixels, uint8."""
    v = np.asarray(values, dtype=np.float64)
    scale = np.asarray(full_scale, dtype=np.float64)
    px = np.asarray(TACTILE_PIXEL_ZERO) + np.asarray(TACTILE_PIXEL_SPAN) * v / scale
    return np.clip(np.rint(px), 0, 255).astype(np.uint8)


def counts_to_pixels(counts: np.ndarray) -> np.ndarray:
    """The real GSA recordings' encoding (fitted by ``graspstate fit-sensor``): every axis a
    magnitude in counts from a zero floor, x the normal load; rounded and clipped to 0-255.
    The simulated pad (``sim.sensors``) writes it; readings ``[..., 3]`` -> uint8 pixels."""
    return np.clip(np.rint(np.asarray(counts, dtype=np.float64)), 0, 255).astype(np.uint8)


def pixels_to_tactile(pixels: np.ndarray, full_scale=TACTILE_FULL_SCALE_N) -> np.ndarray:
    """Inverse of :func:`tactile_to_pixels` (up to rounding and clipping), float32."""
    p = np.asarray(pixels, dtype=np.float32)
    zero, span = (np.asarray(a, dtype=np.float32) for a in (TACTILE_PIXEL_ZERO, TACTILE_PIXEL_SPAN))
    return ((p - zero) * np.asarray(full_scale, dtype=np.float32) / span).astype(np.float32)


# ---------------------------------------------------------------------- the gripper

# The OnRobot RG2's command range (DESIGN.md §5).
GRIPPER_MIN_WIDTH_MM, GRIPPER_MAX_WIDTH_MM = 0.0, 110.0
GRIPPER_MIN_FORCE_N, GRIPPER_MAX_FORCE_N = 3.0, 40.0


@dataclass(frozen=True)
class GripperCommand:
    """A width (mm) / force (N) command for the parallel gripper."""

    width_mm: float
    force_n: float


@dataclass(frozen=True)
class GripperLimits:
    """The gripper's command range; ``force_quantum_n`` = 2.0 models the older RG2's 2 N steps."""

    min_force_n: float = GRIPPER_MIN_FORCE_N
    max_force_n: float = GRIPPER_MAX_FORCE_N
    min_width_mm: float = GRIPPER_MIN_WIDTH_MM
    max_width_mm: float = GRIPPER_MAX_WIDTH_MM
    force_quantum_n: float | None = None

    def __post_init__(self) -> None:
        for name in ("min_force_n", "max_force_n", "min_width_mm", "max_width_mm", "force_quantum_n"):
            value = getattr(self, name)  # domain imports nothing: checks.check_finite's rule, inline
            if value is not None and not math.isfinite(value):
                raise ValueError(f"GripperLimits.{name}: expected a finite number, got {value!r}")
        if not 0 <= self.min_force_n < self.max_force_n:
            raise ValueError(f"GripperLimits: need 0 <= min_force_n < max_force_n, got {self.min_force_n}, {self.max_force_n}")
        if not 0 <= self.min_width_mm < self.max_width_mm:
            raise ValueError(f"GripperLimits: need 0 <= min_width_mm < max_width_mm, got {self.min_width_mm}, {self.max_width_mm}")
        if self.force_quantum_n is not None and self.force_quantum_n <= 0:
            raise ValueError(f"GripperLimits.force_quantum_n must be > 0 or None, got {self.force_quantum_n}")

    def clamp(self, width_mm: float, force_n: float) -> GripperCommand:
        """The nearest command the gripper accepts (force rounded to its quantum, then clamped)."""
        if not (math.isfinite(width_mm) and math.isfinite(force_n)):
            raise ValueError(f"gripper command must be finite, got width {width_mm} mm, force {force_n} N")
        force = force_n
        if self.force_quantum_n:
            q = self.force_quantum_n
            lo, hi = math.ceil(self.min_force_n / q) * q, math.floor(self.max_force_n / q) * q
            force = min(max(math.floor(force / q + 0.5) * q, lo), hi)  # half up, not to even
        force = min(max(force, self.min_force_n), self.max_force_n)
        width = min(max(width_mm, self.min_width_mm), self.max_width_mm)
        return GripperCommand(float(width), float(force))


# ---------------------------------------------------------------------- the paper's model sizes

# The paper's "Size (M)" rows (Tables II-V): millions of parameters of C3D-VTFN at its defaults
# except the one setting (``length`` = the window length, ``interval``, ``image_size``,
# ``modality``). Table II prints "78.53 ... 78.54" for the whole length row.
PAPER_SIZES_M: dict[str, dict[Any, float]] = {
    "length": {3: 78.53, 4: 78.53, 5: 78.53, 6: 78.54, 7: 78.54, 8: 78.54},
    "interval": {1: 78.53, 2: 78.53, 3: 78.53},
    "image_size": {32: 55.53, 64: 64.37, 112: 78.53, 224: 92.69, 512: 106.84},
    "modality": {"tactile": 0.01, "visual": 78.52, "fusion": 78.53},
}
