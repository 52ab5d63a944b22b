"""The deformable objects the simulated rig grasps: a validated catalogue loaded from YAML.

Each object is a MuJoCo flex body (trilinear dofs, linear elasticity). The parameters that decide
the grasp state are the weight against the friction (slip threshold ~ m g / 2 mu) and the
stiffness against the damage limit (damage threshold ~ k * limit, k ~ E * area / width).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, fields
from pathlib import Path

import yaml

from graspstate.errors import UserError

SHAPES = ("box", "cylinder", "ellipsoid")
CATALOGUE_PATH = Path(__file__).with_name("catalogue.yaml")
GRAVITY = 9.81


@dataclass(frozen=True)
class ObjectSpec:
    """One deformable object. Sizes in mm (x is the grasp axis), mass in kg, stiffness in Pa.

    ``damage_limit_mm`` is the squeeze (loss of width along the grasp axis) beyond which a grasp
    counts as excessive.
    """

    name: str
    shape: str
    size_mm: tuple[float, float, float]  # full extents (x = grasp axis, y, z = height)
    mass_kg: float
    young_pa: float
    poisson: float
    damping: float  # flex elasticity damping (s), damps the elastic oscillation
    friction: float  # sliding friction coefficient against the finger pads and the table
    damage_limit_mm: float
    rgb1: tuple[float, float, float] = (0.9, 0.3, 0.1)  # checker colours, so motion is visible
    rgb2: tuple[float, float, float] = (0.1, 0.3, 0.9)

    def __post_init__(self) -> None:
        where = f"object {self.name!r}"
        if not self.name or not self.name.replace("_", "").isalnum():
            raise ValueError(f"{where}: name must be a non-empty identifier (letters, digits, _)")
        if self.shape not in SHAPES:
            raise ValueError(f"{where}: shape {self.shape!r}, expected one of {SHAPES}")
        for numeric in ("mass_kg", "young_pa", "poisson", "damping", "friction", "damage_limit_mm"):
            # PyYAML reads '3.0e4' (no exponent sign) as a string: accept numeric strings
            try:
                object.__setattr__(self, numeric, float(getattr(self, numeric)))
            except (TypeError, ValueError) as exc:
                raise ValueError(f"{where}: {numeric}={getattr(self, numeric)!r} is not a number") from exc
        object.__setattr__(self, "size_mm", _triple(self.size_mm, f"{where}: size_mm"))
        object.__setattr__(self, "rgb1", _triple(self.rgb1, f"{where}: rgb1"))
        object.__setattr__(self, "rgb2", _triple(self.rgb2, f"{where}: rgb2"))
        if not all(10.0 <= s <= 200.0 for s in self.size_mm):
            raise ValueError(f"{where}: size_mm {self.size_mm} must be within 10-200 mm per axis")
        if self.size_mm[0] > 100.0:
            raise ValueError(f"{where}: grasp-axis size {self.size_mm[0]} mm does not fit the 110 mm gripper")
        checks = {
            "mass_kg": (self.mass_kg, 0.005, 5.0),
            "young_pa": (self.young_pa, 1e3, 1e7),
            "poisson": (self.poisson, 0.0, 0.49),
            "damping": (self.damping, 0.0, 1.0),
            "friction": (self.friction, 0.05, 2.0),
            "damage_limit_mm": (self.damage_limit_mm, 0.5, 0.6 * self.size_mm[0]),
        }
        for field_name, (value, lo, hi) in checks.items():
            if not (lo <= float(value) <= hi):
                raise ValueError(f"{where}: {field_name}={value} outside [{lo:g}, {hi:g}]")
        for c in (*self.rgb1, *self.rgb2):
            if not 0.0 <= c <= 1.0:
                raise ValueError(f"{where}: colours must be in [0, 1], got {self.rgb1} / {self.rgb2}")

    @property
    def weight_n(self) -> float:
        return self.mass_kg * GRAVITY

    @property
    def width_mm(self) -> float:
        return self.size_mm[0]

    def estimated_slip_force_n(self) -> float:
        """Grip force below which the two pads cannot carry the weight (Coulomb, both pads)."""
        return self.weight_n / (2.0 * self.friction)

    def estimated_stiffness_n_per_mm(self) -> float:
        """Axial stiffness E*A/L of the squeezed body (trilinear flex deforms uniformly)."""
        x, y, z = (s / 1000.0 for s in self.size_mm)
        area = y * z * (1.0 if self.shape == "box" else 3.14159265 / 4.0)
        return self.young_pa * area / x / 1000.0

    def estimated_damage_force_n(self) -> float:
        return self.estimated_stiffness_n_per_mm() * self.damage_limit_mm


def _triple(value, where: str) -> tuple[float, float, float]:
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: expected three numbers, got {value!r}") from exc
    if len(out) != 3:
        raise ValueError(f"{where}: expected three numbers, got {value!r}")
    return out  # type: ignore[return-value]


class UnknownObjectError(UserError, KeyError):
    """A name that is not in the catalogue (a KeyError too, for callers that look names up)."""


@dataclass(frozen=True)
class Catalogue:
    """All objects by name plus the default held-out (test) objects."""

    objects: dict[str, ObjectSpec]
    held_out: tuple[str, ...]

    def __post_init__(self) -> None:
        unknown = [n for n in self.held_out if n not in self.objects]
        if unknown:
            raise ValueError(f"catalogue: held_out names {unknown} are not objects {sorted(self.objects)}")

    def get(self, name: str) -> ObjectSpec:
        if name not in self.objects:
            raise UnknownObjectError("catalogue", f"unknown object {name!r}; it has {sorted(self.objects)}")
        return self.objects[name]

    def select(self, names: list[str] | None) -> list[ObjectSpec]:
        """The named objects (all when ``names`` is None), in catalogue order."""
        if names is None:
            return list(self.objects.values())
        return [self.get(n) for n in names]

    @property
    def train_names(self) -> list[str]:
        return [n for n in self.objects if n not in self.held_out]


def load_catalogue(path: os.PathLike | str | None = None) -> Catalogue:
    """Read and validate the catalogue YAML (default: the packaged ``catalogue.yaml``)."""
    path = Path(path) if path is not None else CATALOGUE_PATH
    try:
        raw = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the object catalogue ({exc})") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("objects"), dict):
        raise ValueError(f"{path}: expected a mapping with an 'objects' mapping (name -> parameters)")
    allowed = {f.name for f in fields(ObjectSpec)} - {"name"}
    objects = {}
    for name, params in raw["objects"].items():
        if not isinstance(params, dict):
            raise ValueError(f"{path}: objects.{name} must be a mapping of parameters")
        extra = sorted(set(params) - allowed)
        if extra:
            raise ValueError(f"{path}: objects.{name}: unknown field(s) {extra}; allowed {sorted(allowed)}")
        try:
            objects[str(name)] = ObjectSpec(name=str(name), **params)
        except TypeError as exc:
            raise ValueError(f"{path}: objects.{name}: {exc}") from exc
        except ValueError as exc:
            raise ValueError(f"{path}: {exc}") from exc
    return Catalogue(objects, tuple(raw.get("held_out", ())))
