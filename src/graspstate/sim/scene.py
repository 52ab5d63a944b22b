"""MJCF for the simulated rig: a parallel-jaw gripper with the OnRobot RG2's range on a lift stage,
a wrist camera, a 4x4 taxel pad on the left finger, and one deformable (flex) object on a table.

Physics choices (DESIGN.md §5): the object is a ``flexcomp`` with ``dof="trilinear"`` and linear
elasticity, stepped with ``integrator="discrete"`` at 1 ms; elliptic friction cones with a high
``impratio`` keep MuJoCo's soft-contact creep far below the slip threshold. The fingers are
position servos whose ``forcerange`` is the commanded force limit, which is how the RG2 behaves:
it drives to the target width and stalls at the force limit when the object is in the way.
The table is frictionless (``condim=1`` with priority over the object): the object only rests on it
between the closing fingers, and frictionless contacts cost a third of the solver work.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from graspstate.domain import GRIPPER_MAX_FORCE_N as MAX_FORCE_N
from graspstate.domain import GRIPPER_MAX_WIDTH_MM as MAX_WIDTH_MM
from graspstate.domain import GRIPPER_MIN_FORCE_N as MIN_FORCE_N
from graspstate.domain import GRIPPER_MIN_WIDTH_MM as MIN_WIDTH_MM
from graspstate.sim.objects import ObjectSpec

if TYPE_CHECKING:
    from graspstate.sim.camera import Look

PAD_HALF_MM = (4.0, 12.0, 12.0)  # pad box half sizes: thickness (x), width (y), height (z)
FLEX_RADIUS_MM = 1.0  # collision radius of the flex vertices
VERTEX_PITCH_MM = (12.0, 12.0, 8.0)  # target spacing of the flex vertices (finer in height: taxel rows)
# 1/360 s: the 30 Hz camera (every 12 steps) and the 60 Hz pad, sampled half a period out of phase
# (every 6 steps from step 3), land exactly on steps; the trilinear flex is stable at this step.
TIMESTEP_S = 1.0 / 360.0
FINGER_KP, FINGER_KV = 5000.0, 60.0  # finger servo gains (N/m, N s/m)
LIFT_KP, LIFT_KV = 2.0e5, 4.0e3


def clamp_command(width_mm: float, force_n: float) -> tuple[float, float]:
    """The RG2 accepts 0-110 mm and 3-40 N; out-of-range commands are clamped, as the real one does."""
    return (float(np.clip(width_mm, MIN_WIDTH_MM, MAX_WIDTH_MM)), float(np.clip(force_n, MIN_FORCE_N, MAX_FORCE_N)))


@dataclass(frozen=True)
class SceneVariation:
    """Per-trial randomisation drawn from the trial's seed (so labels are not a function of presets alone)."""

    offset_mm: tuple[float, float] = (0.0, 0.0)  # object centre offset in x (grasp axis) and y
    yaw_deg: float = 0.0
    friction_scale: float = 1.0
    mass_scale: float = 1.0
    young_scale: float = 1.0
    light_offset: tuple[float, float] = (0.0, 0.0)
    # appearance randomisation (off by default): checker colours replacing the catalogue's, and a
    # scale of the object's depth (y) and height (z); the grasp-axis width stays nominal, so the
    # presets planned from it keep their meaning
    colours: tuple[tuple[float, float, float], tuple[float, float, float]] | None = None
    depth_height_scale: tuple[float, float] = (1.0, 1.0)

    @classmethod
    def draw(cls, rng: np.random.Generator, random_colours: float = 0.0, size_jitter: float = 0.0) -> "SceneVariation":
        """One trial's variation. ``random_colours``: the chance of random checker colours;
        ``size_jitter``: depth and height scaled by ``1 +- size_jitter``. With both 0 no further
        numbers are drawn, so the physics draws (and the trials of a seed) do not change."""
        base = dict(
            offset_mm=(float(rng.uniform(-2, 2)), float(rng.uniform(-3, 3))),
            yaw_deg=float(rng.uniform(-4, 4)),
            friction_scale=float(rng.uniform(0.92, 1.08)),
            mass_scale=float(rng.uniform(0.95, 1.05)),
            young_scale=float(rng.uniform(0.93, 1.07)),
            light_offset=(float(rng.uniform(-0.2, 0.2)), float(rng.uniform(-0.2, 0.2))),
        )
        if random_colours > 0 and rng.random() < random_colours:
            base["colours"] = random_checker_colours(rng)
        if size_jitter > 0:
            base["depth_height_scale"] = tuple(float(v) for v in rng.uniform(1 - size_jitter, 1 + size_jitter, 2))
        return cls(**base)


def random_checker_colours(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Two checker colours of unrelated hue, one light and one dark, so the squares (and so the
    object's motion and squeeze) stay visible whatever the colours."""
    hue = float(rng.random())
    light = colorsys.hsv_to_rgb(hue, float(rng.uniform(0.2, 0.9)), float(rng.uniform(0.8, 1.0)))
    dark = colorsys.hsv_to_rgb((hue + float(rng.uniform(0.25, 0.75))) % 1.0, float(rng.uniform(0.4, 1.0)),
                               float(rng.uniform(0.2, 0.55)))
    pair = (tuple(float(c) for c in light), tuple(float(c) for c in dark))
    return pair if rng.random() < 0.5 else (pair[1], pair[0])


def _fmt(*values: float) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def grasp_height_m(spec: ObjectSpec, height_scale: float = 1.0, share: float = 0.5) -> float:
    """Height of the pad centres: ``share`` of the object's height (0.5: mid-height). Above the
    middle, a pad that slips up the object runs off its top and loses load, as real sliding
    grasps do."""
    return spec.size_mm[2] * height_scale * share / 1000.0 + FLEX_RADIUS_MM / 1000.0


def _rg2_finger_visuals(side: str, sign: float, pt: float, pw: float, ph: float) -> str:
    """Visual-only geoms (no contacts, no mass) of an OnRobot RG2-like finger around its pad: the
    aluminium fingertip above the rubber pad and the two parallel link bars up towards the palm."""
    tip_x = -sign * pt * 0.25  # the tip sits on the pad's outer side (sign: +1 right finger, -1 left)
    link_top_x = -sign * 0.012  # the bars lean in towards the palm's hinges
    geoms = [f'<geom name="tip_{side}" type="box" size="{_fmt(pt * 1.25, pw * 1.05, ph * 0.45)}" '
             f'pos="{_fmt(tip_x, 0, ph * 1.45)}" rgba="0.78 0.79 0.8 1" {_VISUAL}/>',
             ]
    for k, y in enumerate((-pw * 0.62, pw * 0.62)):
        geoms.append(f'<geom name="bar_{side}{k}" type="capsule" size="0.0035" '
                     f'fromto="{_fmt(tip_x, y, ph * 1.8, tip_x + link_top_x, y, ph + 0.068)}" rgba="0.86 0.87 0.88 1" {_VISUAL}/>')
    return "\n        ".join(geoms)


_VISUAL = 'contype="0" conaffinity="0" mass="0"'


def _clutter_mjcf(look: "Look", table_z: float) -> tuple[str, str]:
    """(assets, worldbody geoms) of the look's background clutter (visual only)."""
    assets, geoms = [], []
    for i, _ in enumerate(look.clutter_textures):
        assets.append(f'<texture name="clutter_tex{i}" type="2d" builtin="flat" rgb1="0.5 0.5 0.5" width="64" height="64"/>')
        assets.append(f'<material name="clutter_mat{i}" texture="clutter_tex{i}" texrepeat="2 2" texuniform="true"/>')
    for i, item in enumerate(look.clutter):
        x, y, half_h = item.pos_m
        geoms.append(f'<geom name="clutter{i}" type="{item.shape}" size="{_fmt(*item.size_m)}" pos="{_fmt(x, y, table_z + half_h)}" '
                     f'euler="0 0 {item.yaw_deg:.4g}" material="clutter_mat{item.texture}" rgba="{_fmt(*item.rgba)}" {_VISUAL}/>')
    return "\n    ".join(assets), "\n    ".join(geoms)


def build_mjcf(spec: ObjectSpec, variation: SceneVariation = SceneVariation(), image_size: int = 112,
               start_gap_mm: float = MAX_WIDTH_MM, look: "Look | None" = None,
               grasp_share: float = 0.5) -> str:
    """The MJCF text of the rig holding ``spec``; the fingers start ``start_gap_mm`` apart, the pads
    at ``grasp_share`` of the object's height.

    ``look`` (``camera.draw_look``; default the nominal one) sets the camera pose, the lights, the
    background clutter and which textures the camera sees. It changes nothing of the physics: every
    geom it adds is visual only. Procedural textures are placeholders here, filled in by
    ``camera.write_textures`` once the model is compiled.
    """
    from graspstate.sim.camera import nominal_look

    look = look or nominal_look()
    pose = look.pose
    render_px = max(int(image_size) * look.supersample, 64)
    ky, kz = variation.depth_height_scale
    sx, sy, sz = (s * k / 1000.0 for s, k in zip(spec.size_mm, (1.0, ky, kz)))
    counts = [max(4, int(round(s * 1000.0 / p)) + 1) for s, p in zip((sx, sy, sz), VERTEX_PITCH_MM)]
    spacing = [s / (c - 1) for s, c in zip((sx, sy, sz), counts)]
    r = FLEX_RADIUS_MM / 1000.0
    oz = sz / 2.0 + r + 0.0005
    ox, oy = (v / 1000.0 for v in variation.offset_mm)
    pt, pw, ph = (v / 1000.0 for v in PAD_HALF_MM)
    zc = grasp_height_m(spec, kz, grasp_share)
    rgb1, rgb2 = variation.colours or (spec.rgb1, spec.rgb2)
    open_half = MAX_WIDTH_MM / 2000.0
    q0 = (MAX_WIDTH_MM - float(np.clip(start_gap_mm, MIN_WIDTH_MM, MAX_WIDTH_MM))) / 2000.0
    young = spec.young_pa * variation.young_scale
    friction = spec.friction * variation.friction_scale
    mass = spec.mass_kg * variation.mass_scale
    lx, ly = variation.light_offset
    lamp = look.lamp_pos
    if look.object_texture is None:
        obj_texture = (f'<texture name="obj_tex" type="2d" builtin="checker" rgb1="{_fmt(*rgb1)}" rgb2="{_fmt(*rgb2)}" '
                       'width="64" height="64"/>')
        obj_repeat = "3 3"
    else:
        h, w = look.object_texture.shape[:2]
        obj_texture = f'<texture name="obj_tex" type="2d" builtin="flat" rgb1="0.5 0.5 0.5" width="{w}" height="{h}"/>'
        obj_repeat = "1 1"
    clutter_assets, clutter_geoms = _clutter_mjcf(look, 0.0)
    return f"""
<mujoco model="graspstate_rig_{spec.name}">
  <compiler autolimits="true"/>
  <option timestep="{TIMESTEP_S:.10g}" integrator="discrete" cone="elliptic" impratio="10" gravity="0 0 -9.81"/>
  <visual>
    <quality shadowsize="0" offsamples="0"/>
    <global offwidth="{render_px}" offheight="{render_px}"/>
    <headlight ambient="{_fmt(*[look.headlight[0]] * 3)}" diffuse="{_fmt(*[look.headlight[1]] * 3)}"/>
  </visual>
  <asset>
    {obj_texture}
    <material name="obj_mat" texture="obj_tex" texrepeat="{obj_repeat}"/>
    <texture name="table_tex" type="2d" builtin="flat" rgb1="0.55 0.5 0.45" width="128" height="128"/>
    <material name="table_mat" texture="table_tex" texrepeat="12 12" texuniform="true"/>
    {clutter_assets}
  </asset>
  <worldbody>
    <light pos="{_fmt(lx + lamp[0], ly + lamp[1], lamp[2])}" dir="{_fmt(-lx - lamp[0], -ly - lamp[1], -lamp[2])}" diffuse="{_fmt(*look.lamp_rgb)}"/>
    <geom name="table" type="plane" size="0.4 0.4 0.4" material="table_mat" condim="1" priority="2"/>
    {clutter_geoms}
    <body name="stage" pos="0 0 {zc:.6g}" gravcomp="1">
      <joint name="lift" type="slide" axis="0 0 1"/>
      <geom name="palm" type="box" size="0.07 0.015 0.012" pos="0 0 {ph + 0.075:.6g}" mass="0.4" rgba="0.82 0.83 0.84 1" contype="0" conaffinity="0" group="3"/>
      <geom name="palm_plate" type="box" size="0.045 0.012 0.006" pos="0 0.004 {ph + 0.074:.6g}" rgba="0.8 0.81 0.82 1" {_VISUAL}/>
      <geom name="camera_mount" type="box" size="0.012 0.01 0.01" pos="{_fmt(pose.x_mm / 1000.0, pose.y_mm / 1000.0 - 0.012, pose.z_mm / 1000.0)}" rgba="0.1 0.1 0.1 1" {_VISUAL}/>
      <camera name="wrist" pos="{_fmt(pose.x_mm / 1000.0, pose.y_mm / 1000.0, pose.z_mm / 1000.0)}" xyaxes="{_fmt(*pose.xyaxes())}" fovy="{pose.fovy_deg:.6g}"/>
      <body name="finger_left" pos="{-open_half - pt:.6g} 0 0" gravcomp="1">
        <joint name="finger_left" type="slide" axis="1 0 0" range="0 {open_half:.6g}"/>
        <geom name="pad_left" type="box" size="{_fmt(pt, pw, ph)}" mass="0.08" rgba="0.12 0.12 0.13 1" friction="0.1 0.005 0.0001"/>
        <geom name="link_left" type="box" size="{_fmt(pt * 0.8, pw * 0.7, 0.04)}" pos="{-pt * 0.2:.6g} 0 {ph + 0.04:.6g}" mass="0.02" group="3" contype="0" conaffinity="0"/>
        {_rg2_finger_visuals("left", -1.0, pt, pw, ph)}
      </body>
      <body name="finger_right" pos="{open_half + pt:.6g} 0 0" gravcomp="1">
        <joint name="finger_right" type="slide" axis="-1 0 0" range="0 {open_half:.6g}"/>
        <geom name="pad_right" type="box" size="{_fmt(pt, pw, ph)}" mass="0.08" rgba="0.12 0.12 0.13 1" friction="0.1 0.005 0.0001"/>
        <geom name="link_right" type="box" size="{_fmt(pt * 0.8, pw * 0.7, 0.04)}" pos="{pt * 0.2:.6g} 0 {ph + 0.04:.6g}" mass="0.02" group="3" contype="0" conaffinity="0"/>
        {_rg2_finger_visuals("right", 1.0, pt, pw, ph)}
      </body>
    </body>
    <flexcomp name="object" type="{spec.shape}" dim="3" dof="trilinear" count="{counts[0]} {counts[1]} {counts[2]}"
              spacing="{_fmt(*spacing)}" radius="{r:.6g}" mass="{mass:.6g}" material="obj_mat"
              pos="{_fmt(ox, oy, oz)}" euler="0 0 {variation.yaw_deg:.6g}">
      <elasticity young="{young:.6g}" poisson="{spec.poisson:.6g}" damping="{spec.damping:.6g}"/>
      <contact selfcollide="none" condim="3" priority="1" friction="{friction:.6g} 0.005 0.0001" solref="0.005 1"/>
    </flexcomp>
  </worldbody>
  <actuator>
    <position name="finger_left" joint="finger_left" kp="{FINGER_KP:g}" kv="{FINGER_KV:g}" forcerange="-40 40" ctrlrange="0 {open_half:.6g}"/>
    <position name="finger_right" joint="finger_right" kp="{FINGER_KP:g}" kv="{FINGER_KV:g}" forcerange="-40 40" ctrlrange="0 {open_half:.6g}"/>
    <position name="lift" joint="lift" kp="{LIFT_KP:g}" kv="{LIFT_KV:g}"/>
  </actuator>
  <keyframe>
    <key name="start" qpos="0 {q0:.6g} {q0:.6g} {' '.join(['0'] * 24)}" ctrl="{q0:.6g} {q0:.6g} 0"/>
  </keyframe>
</mujoco>
"""


def width_to_joint(width_mm: float) -> float:
    """Finger joint position (m, each finger) for an opening of ``width_mm`` between the pads."""
    return (MAX_WIDTH_MM - width_mm) / 2000.0


def joint_to_width(q_left: float, q_right: float) -> float:
    return MAX_WIDTH_MM - 1000.0 * (q_left + q_right)


__all__ = [
    "MIN_WIDTH_MM", "MAX_WIDTH_MM", "MIN_FORCE_N", "MAX_FORCE_N", "PAD_HALF_MM", "SceneVariation", "random_checker_colours",
    "build_mjcf", "clamp_command", "width_to_joint", "joint_to_width", "grasp_height_m",
]
