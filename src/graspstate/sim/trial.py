"""One grasp trial on the simulated rig, and the steppable session the closed loop drives.

Protocol (the paper's, DESIGN.md §5): the fingers start a few mm outside the object, close at the
preset width with the preset force limit, squeeze, lift 12 mm at 10 mm/s, hold briefly: ~1.5 s, as
long as the real recordings. The camera is sampled at 30 Hz and the pad on the real pad's clock
(~66 Hz with its fitted step jitter, :func:`tactile_schedule`). Everything goes through :class:`GraspSession`, so a
recorded trial and a closed-loop run share one physics code path.

Labels come from the physics: *sliding* if the object slips relative to the fingers by more than
``slip_threshold_mm`` during lift/hold (a drop is a large slip), else *excessive* if the squeeze ever
exceeded the object's damage limit, else *appropriate*.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields

import mujoco
import numpy as np

from graspstate.config import Config
from graspstate.data.layout import CaseName, CaseRecording
from graspstate.domain import APPROPRIATE, CAMERA_HZ, EXCESSIVE, SLIDING
from graspstate.sim.camera import check_view, draw_look, expose, nominal_look, write_textures
from graspstate.sim.objects import ObjectSpec
from graspstate.sim.scene import (
    MAX_WIDTH_MM, SceneVariation, build_mjcf, clamp_command, joint_to_width, width_to_joint,
)
from graspstate.sim.sensor_fit import load_fit
from graspstate.sim.sensors import TactileSensorModel, TaxelPad, WristCamera, tactile_to_image

# TrialConfig fields that may be negative: the camera's fixed shift from its nominal pose
SIGNED_FIELDS = frozenset({"camera_dx_mm", "camera_dy_mm", "camera_dz_mm", "camera_pitch_deg", "camera_roll_deg",
                           "camera_fov_deg"})
PHASES = ("approach", "close", "lift", "hold")
MAX_VIEW_JITTER = 2.0  # view_jitter above 1 trains on views wider than the ranges the shifts are tested at
# Columns of ``state_per_visual_frame`` (one row per visual frame) and of SessionState.as_row().
_SENSOR = TactileSensorModel.fitted()  # the defaults of the tactile_* fields below
_CLOCK = load_fit()["clock"]
STATE_COLUMNS = (
    "time_ms", "phase", "state", "width_mm", "deformation_mm", "slip_mm", "slip_speed_mm_s",
    "object_lift_mm", "stage_lift_mm", "normal_force_n", "command_width_mm", "command_force_n",
    "in_contact",
)


_CLOCK_FIELDS = ("tactile_hz", "tactile_step_sd_ms", "tactile_step_min_ms", "tactile_step_max_ms")


@dataclass(frozen=True)
class TrialConfig(Config):
    """Timing of the protocol and the labelling thresholds (loadable from YAML: ``from_yaml``)."""

    approach_margin_mm: float = 8.0  # fingers start this much wider than the object
    close_start_s: float = 0.02  # idle before closing: the sensors read the empty grasp first
    close_speed_mm_s: float = 120.0  # rate of the width set-point (RG2-like)
    # the real recordings: ~1.5 s per trial (91-101 tactile rows), most of it the lift (the paper's
    # 30-40 camera frames per trial)
    lift_start_s: float = 0.45
    lift_mm: float = 13.0
    lift_speed_mm_s: float = 10.0
    hold_s: float = 0.1
    # a recorded case starts here (the real recordings start with the grasp closed, just before
    # the lift); the session itself, and the closed loop, run from 0
    record_start_s: float = 0.4
    # pad centres at this share of the object's height: above the middle, so a slipping pad runs
    # off the top and the load falls during the lift
    grasp_height_share: float = 0.6
    # the object's stress relaxation (a standard linear solid): from the first touch its stiffness
    # falls by this share with this time constant, so a width-limited (loose) grip that first
    # carries the object loses normal force, and the object lifts partly, then slips down, as the
    # real sliding recordings show; a force-limited grip keeps its force and squeezes a little deeper
    relax_share: float = 0.4
    relax_time_s: float = 0.5
    camera_hz: float = CAMERA_HZ
    # the tactile clock of the real pad (fitted, sim/xela_fit.yaml): mean rate and the spread and
    # range of its steps; each step is drawn per trial and lands on the nearest physics step
    tactile_hz: float = _CLOCK["tactile_hz"]
    tactile_step_sd_ms: float = _CLOCK["step_ms_std"]
    tactile_step_min_ms: float = _CLOCK["step_ms_min"]
    tactile_step_max_ms: float = _CLOCK["step_ms_max"]
    slip_threshold_mm: float = 3.0  # relative slip that makes a trial "sliding" (15 % of the lift)
    slip_speed_threshold_mm_s: float = 4.0  # instantaneous slip speed that makes a frame "sliding"
    # appearance randomisation per trial (scene.SceneVariation): the chance of random checker
    # colours instead of the catalogue's, and the +- relative jitter of the object's depth/height
    random_colours: float = 0.0
    size_jitter: float = 0.0
    # the taxel pad's sensor model (sensors.TactileSensorModel, same names without "tactile_");
    # the defaults are the fit shipped in sim/xela_fit.yaml (graspstate fit-sensor)
    tactile_half_force_x: float = _SENSOR.half_force_x
    tactile_half_force_y: float = _SENSOR.half_force_y
    tactile_half_force_z: float = _SENSOR.half_force_z
    tactile_full_x: float = _SENSOR.full_x
    tactile_full_y: float = _SENSOR.full_y
    tactile_full_z: float = _SENSOR.full_z
    tactile_object_gain_log_sd: float = _SENSOR.object_gain_log_sd
    tactile_taxel_gain_log_sd: float = _SENSOR.taxel_gain_log_sd
    tactile_ratio_y_log_sd: float = _SENSOR.ratio_y_log_sd
    tactile_ratio_z_log_sd: float = _SENSOR.ratio_z_log_sd
    tactile_object_ratio_y_log_sd: float = _SENSOR.object_ratio_y_log_sd
    tactile_object_ratio_z_log_sd: float = _SENSOR.object_ratio_z_log_sd
    tactile_shear_counts_per_n: float = _SENSOR.shear_counts_per_n
    tactile_noise_x: float = _SENSOR.noise_x
    tactile_noise_y: float = _SENSOR.noise_y
    tactile_noise_z: float = _SENSOR.noise_z
    tactile_dead_x: float = _SENSOR.dead_x
    tactile_dead_y: float = _SENSOR.dead_y
    tactile_dead_z: float = _SENSOR.dead_z
    tactile_relax_per_s: float = _SENSOR.relax_per_s
    tactile_tilt_mm: float = _SENSOR.tilt_mm
    tactile_tilt_mean_mm: float = _SENSOR.tilt_mean_mm
    tactile_foundation_n_per_mm: float = _SENSOR.foundation_n_per_mm
    time_base_ms: float = 1.5645566e12  # epoch-ms style time stamps start here (a real-data era)
    # the wrist camera and the scene's look (sim/camera.py; ranges in sim/camera.yaml); visual only,
    # drawn from a stream of their own, so they never change a trial's physics or tactile readings
    photo_textures: float = 0.0  # chance of a procedural photo-like object texture instead of the checker
    scene_randomisation: float = 0.0  # share of camera.yaml's lighting/exposure/clutter/table ranges
    view_jitter: float = 0.0  # scale of camera.yaml's per-trial camera pose jitter ranges (> 1: wider still)
    camera_dx_mm: float = 0.0  # a fixed shift of the camera from its nominal pose (signed)
    camera_dy_mm: float = 0.0
    camera_dz_mm: float = 0.0
    camera_pitch_deg: float = 0.0
    camera_roll_deg: float = 0.0
    camera_fov_deg: float = 0.0

    def validate(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            low_ok = f.name in SIGNED_FIELDS or value >= 0
            if not isinstance(value, (int, float)) or not np.isfinite(value) or not low_ok:
                raise ValueError(f"TrialConfig.{f.name}={value!r}: expected a finite number"
                                 + ("" if f.name in SIGNED_FIELDS else " >= 0"))
        for name in ("photo_textures", "scene_randomisation"):
            if getattr(self, name) > 1:
                raise ValueError(f"TrialConfig.{name}={getattr(self, name)!r}: expected a share in [0, 1]")
        if self.view_jitter > MAX_VIEW_JITTER:
            raise ValueError(f"TrialConfig.view_jitter={self.view_jitter!r}: expected a scale of camera.yaml's "
                             f"jitter ranges in [0, {MAX_VIEW_JITTER:g}]")
        try:
            check_view(self)
        except ValueError as exc:
            raise ValueError(f"TrialConfig: the camera_* shift and view_jitter give {exc}") from None
        for name in ("close_speed_mm_s", "lift_speed_mm_s", "camera_hz", "tactile_hz", "slip_threshold_mm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"TrialConfig.{name} must be > 0")
        if self.lift_start_s <= self.close_start_s:
            raise ValueError("TrialConfig.lift_start_s must come after close_start_s")
        if self.relax_share >= 1 or self.relax_time_s <= 0:
            raise ValueError("TrialConfig.relax_share must be below 1 and relax_time_s > 0")
        if not 0.2 <= self.grasp_height_share <= 0.8:
            raise ValueError("TrialConfig.grasp_height_share must be in [0.2, 0.8] (a share of the object's height)")
        if self.record_start_s >= self.duration_s:
            raise ValueError("TrialConfig.record_start_s must come before the end of the trial")
        if self.random_colours > 1 or self.size_jitter >= 0.5:
            raise ValueError("TrialConfig.random_colours must be in [0, 1] and size_jitter in [0, 0.5)")
        if self.tactile_hz < self.camera_hz:
            raise ValueError("TrialConfig.tactile_hz must be >= camera_hz")
        try:
            self.sensor_model()
        except ValueError as exc:
            raise ValueError(f"TrialConfig: {exc} (set through the tactile_* fields)") from None

    def sensor_model(self) -> TactileSensorModel:
        """The taxel pad's sensor model from the ``tactile_*`` fields."""
        prefix = "tactile_"
        return TactileSensorModel(**{f.name[len(prefix):]: getattr(self, f.name) for f in fields(self)
                                     if f.name.startswith(prefix) and f.name not in _CLOCK_FIELDS})

    @property
    def lift_end_s(self) -> float:
        return self.lift_start_s + self.lift_mm / self.lift_speed_mm_s

    @property
    def duration_s(self) -> float:
        return self.lift_end_s + self.hold_s


@dataclass(frozen=True)
class SessionState:
    """The true state of the simulated rig at one instant (what the closed loop is scored against);
    its ``state`` field is the instantaneous ``domain.GraspState`` label."""

    time_ms: float
    phase: int  # index into PHASES
    state: int  # instantaneous label: 0 sliding, 1 appropriate, 2 excessive
    width_mm: float  # gap between the pads
    deformation_mm: float  # loss of the object's width along the grasp axis
    slip_mm: float  # how far the object has fallen behind the fingers since the lift began
    slip_speed_mm_s: float
    object_lift_mm: float
    stage_lift_mm: float
    normal_force_n: float  # summed true normal force on the taxel pad (before the sensor model)
    command_width_mm: float
    command_force_n: float
    in_contact: bool  # both pads touch the object

    def as_row(self) -> np.ndarray:
        return np.array([float(getattr(self, c)) for c in STATE_COLUMNS], dtype=np.float64)


@dataclass
class Tick:
    """One camera tick: the new frame (None when rendering is off) and the tactile frames since the last."""

    frame: np.ndarray | None
    time_ms: float
    tactile: np.ndarray  # float32 [n, 4, 4, 3] pad readings in counts (x normal load, y, z; sensors.py)
    tactile_times_ms: np.ndarray  # float64 [n]
    state: SessionState
    tactile_forces: np.ndarray | None = None  # float32 [n, 4, 4, 3] true forces, N (shear x, shear y, normal)


@dataclass(frozen=True)
class TrialOutcome:
    """Summary of a finished (or running) session, and its physics label."""

    label: int
    lifted_without_slip: bool
    max_slip_mm: float
    peak_deformation_mm: float
    final_deformation_mm: float
    damage_limit_mm: float
    final_object_lift_mm: float

    @property
    def damaged(self) -> bool:
        return self.peak_deformation_mm > self.damage_limit_mm

    def as_dict(self) -> dict:
        return {**asdict(self), "damaged": self.damaged}


def tactile_schedule(config: TrialConfig, dt_ms: float, last_step: int, rng: np.random.Generator) -> np.ndarray:
    """Physics steps at which the pad is read: steps of ``1000 / tactile_hz`` ms with the fitted
    jitter (normal, clipped to the fitted range), starting half a step in, each on the nearest
    physics step and never two on one step, up to ``last_step``."""
    period = 1000.0 / config.tactile_hz
    n = int(last_step * dt_ms / period) + 4
    lo = max(config.tactile_step_min_ms, dt_ms)
    hi = max(config.tactile_step_max_ms, lo)
    steps = np.clip(rng.normal(period, config.tactile_step_sd_ms, n), lo, hi) if config.tactile_step_sd_ms > 0 \
        else np.full(n, period)
    times = 0.5 * period + np.concatenate([[0.0], np.cumsum(steps[:-1])])
    idx = np.rint(times / dt_ms).astype(int)
    k = np.arange(len(idx))
    idx = np.maximum.accumulate(idx - k) + k  # strictly increasing
    return idx[idx <= last_step]


def label_from_physics(max_slip_mm: float, peak_deformation_mm: float, damage_limit_mm: float,
                       config: TrialConfig) -> int:
    if max_slip_mm > config.slip_threshold_mm:
        return SLIDING
    if peak_deformation_mm > damage_limit_mm:
        return EXCESSIVE
    return APPROPRIATE


class GraspSession:
    """A steppable grasp: reset at a preset width/force, advance one camera tick at a time.

    ``command(width_mm, force_n)`` changes the grip at any time (clamped to the RG2's 0-110 mm and
    3-40 N); the width set-point moves at ``close_speed_mm_s``, the force limit applies at once.

    ``external_lift=True`` (the digital twin): the stage lifts only when :meth:`start_lift` is
    called (an arm command) and :meth:`stop_lift` freezes it; the session then runs for
    ``max_duration_s`` instead of the protocol's duration.
    """

    def __init__(self, spec: ObjectSpec, width_mm: float, force_n: float, seed: int = 0,
                 image_size: int = 112, config: TrialConfig = TrialConfig(), render: bool = True,
                 external_lift: bool = False, max_duration_s: float | None = None):
        self.spec, self.config, self.seed = spec, config, int(seed)
        rng = np.random.default_rng(self.seed)
        self.variation = SceneVariation.draw(rng, config.random_colours, config.size_jitter)
        self._start_gap = min(MAX_WIDTH_MM, spec.width_mm + config.approach_margin_mm)
        # the look (camera pose, lights, clutter, textures) has its own stream: physics unchanged
        self.look = draw_look(config, self.seed) if render else nominal_look()
        self.model = mujoco.MjModel.from_xml_string(
            build_mjcf(spec, self.variation, image_size, start_gap_mm=self._start_gap, look=self.look,
                       grasp_share=config.grasp_height_share))
        if render:
            write_textures(self.model, self.look)
        self.data = mujoco.MjData(self.model)
        mujoco.mj_resetDataKeyframe(self.model, self.data, 0)
        mujoco.mj_forward(self.model, self.data)
        m = self.model
        self._act = {n: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, n) for n in ("finger_left", "finger_right", "lift")}
        self._qadr = {n: m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, n)] for n in ("finger_left", "finger_right", "lift")}
        self._pad_right = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "pad_right")
        # trilinear node bodies object_<i>_<j>_<k>: the first four have i = 0 (the -x face)
        self._node_bodies = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"object_{i}_{j}_{k}")
                                      for i in (0, 1) for j in (0, 1) for k in (0, 1)])
        if np.any(self._node_bodies < 0):
            raise RuntimeError("the object flex has no trilinear node bodies object_<i>_<j>_<k>")
        self.pad = TaxelPad(m, "pad_left", inward_axis=1.0, sensor=config.sensor_model(), rng=rng)
        self.camera = WristCamera(m, image_size * self.look.supersample) if render else None
        self.image_size = int(image_size)

        dt_ms = 1000.0 * m.opt.timestep
        self._dt_ms = dt_ms
        duration = max_duration_s if external_lift and max_duration_s else config.duration_s
        self._total_steps = int(round(duration * 1000.0 / dt_ms))
        n_cam = int(np.floor(duration * config.camera_hz + 1e-9)) + 1
        self._camera_steps = np.rint(np.arange(n_cam) * 1000.0 / config.camera_hz / dt_ms).astype(int)
        self._tactile_steps = tactile_schedule(config, dt_ms, int(self._camera_steps[-1]),
                                               np.random.default_rng([self.seed, 66]))
        self._next_camera = 0
        self._next_tactile = 0
        self._step = 0

        self.command_width_mm, self.command_force_n = clamp_command(width_mm, force_n)
        self.preset = (self.command_width_mm, self.command_force_n)
        self._width_setpoint = self._start_gap
        self._apply_force_limit()
        self._rest_extent = self._object_extent_x()
        self._rest_z = self._object_z()
        self._lift_ref: tuple[float, float] | None = None
        # lift start (s) and speed; external lifts start on start_lift(), a stop freezes the stage
        self._lift_t0: float | None = None if external_lift else config.lift_start_s
        self._lift_speed, self._lift_mm = config.lift_speed_mm_s, config.lift_mm
        self._lift_frozen_mm: float | None = None
        self._slip_hist: list[tuple[float, float]] = []
        self.max_slip_mm = 0.0
        self.peak_deformation_mm = 0.0
        self._last_state: SessionState | None = None
        self._base_stiffness = m.flex_stiffness.copy()
        self._touch_time: float | None = None

    # ------------------------------------------------------------------ commands
    def start_lift(self, dz_mm: float | None = None, speed_mm_s: float | None = None,
                   at_s: float | None = None) -> None:
        """Lift (external lifts) ``dz_mm`` at ``speed_mm_s`` (default: the config's), from session
        time ``at_s`` (default: now; a time already past also means now)."""
        if self._lift_t0 is not None and self._lift_frozen_mm is None:
            return  # already lifting
        self._lift_mm = self.config.lift_mm if dz_mm is None else float(dz_mm)
        self._lift_speed = self.config.lift_speed_mm_s if speed_mm_s is None else float(speed_mm_s)
        self._lift_t0 = self.time_s if at_s is None else max(float(at_s), self.time_s)
        self._lift_frozen_mm = None

    def stop_lift(self) -> None:
        """Freeze the stage at its current set-point (an arm stop)."""
        if self._lift_frozen_mm is None:
            self._lift_frozen_mm = self._lift_setpoint_mm()

    @property
    def gripper_moving(self) -> bool:
        """The width set-point is still travelling to the commanded width (an RG2 reports busy)."""
        return abs(self._width_setpoint - self.command_width_mm) > 0.01

    @property
    def start_gap_mm(self) -> float:
        """Where the fingers start: ``approach_margin_mm`` outside the object."""
        return self._start_gap

    @property
    def lifting(self) -> bool:
        """The lift has begun (it may have finished or been stopped since)."""
        return self._lift_t0 is not None and self.time_s >= self._lift_t0

    def _lift_setpoint_mm(self) -> float:
        if self._lift_frozen_mm is not None:
            return self._lift_frozen_mm
        if self._lift_t0 is None:
            return 0.0
        return float(np.clip((self.time_s - self._lift_t0) * self._lift_speed, 0.0, self._lift_mm))

    def command(self, width_mm: float, force_n: float) -> None:
        """New target width and force limit (clamped to the gripper's range)."""
        self.command_width_mm, self.command_force_n = clamp_command(width_mm, force_n)
        self._apply_force_limit()

    def _apply_force_limit(self) -> None:
        for name in ("finger_left", "finger_right"):
            self.model.actuator_forcerange[self._act[name]] = (-self.command_force_n, self.command_force_n)

    # ------------------------------------------------------------------ measurements
    def _object_extent_x(self) -> float:
        """The object's width along its own grasp axis (mm): the distance between the -x and +x
        faces of the trilinear node box, so a yawed or rotating object does not read as squeezed."""
        nodes = self.data.xpos[self._node_bodies]
        return 1000.0 * float(np.linalg.norm(nodes[4:].mean(0) - nodes[:4].mean(0)))

    def _object_z(self) -> float:
        return 1000.0 * float(self.data.flexvert_xpos[:, 2].mean())

    def _gap_mm(self) -> float:
        q = self.data.qpos
        return joint_to_width(q[self._qadr["finger_left"]], q[self._qadr["finger_right"]])

    def _stage_mm(self) -> float:
        return 1000.0 * float(self.data.qpos[self._qadr["lift"]])

    def _touching(self, geom_id: int) -> bool:
        geoms = self.data.contact.geom[: self.data.ncon]
        return bool(np.any(geoms == geom_id))

    @property
    def time_s(self) -> float:
        return self._step * self._dt_ms / 1000.0

    @property
    def done(self) -> bool:
        return self._next_camera >= len(self._camera_steps)

    @property
    def phase(self) -> int:
        t, c = self.time_s, self.config
        if t < c.close_start_s:
            return 0
        if not self.lifting:
            return 1
        return 2 if t < self._lift_t0 + self._lift_mm / self._lift_speed and self._lift_frozen_mm is None else 3

    # ------------------------------------------------------------------ stepping
    def _set_points(self) -> None:
        c, t = self.config, self.time_s
        if t >= c.close_start_s:
            step = c.close_speed_mm_s * self._dt_ms / 1000.0
            self._width_setpoint += float(np.clip(self.command_width_mm - self._width_setpoint, -step, step))
        q = width_to_joint(self._width_setpoint)
        self.data.ctrl[self._act["finger_left"]] = q
        self.data.ctrl[self._act["finger_right"]] = q
        self.data.ctrl[self._act["lift"]] = self._lift_setpoint_mm() / 1000.0
        self._relax(t)

    def _relax(self, t: float) -> None:
        """The object's stiffness now: relaxing from the first pad contact on (see ``relax_share``)."""
        c = self.config
        if c.relax_share <= 0:
            return
        if self._touch_time is None:
            if not self._touching(self.pad.geom_id):
                return
            self._touch_time = t
        factor = 1.0 - c.relax_share * (1.0 - np.exp(-(t - self._touch_time) / c.relax_time_s))
        self.model.flex_stiffness[:] = self._base_stiffness * factor

    def _track(self) -> None:
        """Slip and deformation bookkeeping (called at every sensor sample)."""
        deformation = max(0.0, self._rest_extent - self._object_extent_x())
        self.peak_deformation_mm = max(self.peak_deformation_mm, deformation)
        if self.lifting:
            if self._lift_ref is None:
                self._lift_ref = (self._stage_mm(), self._object_z())
            slip = (self._stage_mm() - self._lift_ref[0]) - (self._object_z() - self._lift_ref[1])
            self.max_slip_mm = max(self.max_slip_mm, slip)
            self._slip_hist.append((self.time_s, slip))

    def _state(self, normal_force: float) -> SessionState:
        c = self.config
        deformation = max(0.0, self._rest_extent - self._object_extent_x())
        slip = self._slip_hist[-1][1] if self._slip_hist else 0.0
        speed = 0.0
        if len(self._slip_hist) >= 2:
            t_now = self._slip_hist[-1][0]
            old = next(((t, s) for t, s in self._slip_hist if t >= t_now - 0.1), self._slip_hist[0])
            if t_now > old[0]:
                speed = (slip - old[1]) / (t_now - old[0])
        in_contact = self._touching(self.pad.geom_id) and self._touching(self._pad_right)
        if self.lifting and (speed > c.slip_speed_threshold_mm_s or not in_contact):
            state = SLIDING
        elif deformation > self.spec.damage_limit_mm:
            state = EXCESSIVE
        else:
            state = APPROPRIATE
        return SessionState(
            time_ms=c.time_base_ms + self._step * self._dt_ms, phase=self.phase, state=state,
            width_mm=self._gap_mm(), deformation_mm=deformation, slip_mm=slip, slip_speed_mm_s=speed,
            object_lift_mm=self._object_z() - self._rest_z, stage_lift_mm=self._stage_mm(),
            normal_force_n=normal_force, command_width_mm=self.command_width_mm,
            command_force_n=self.command_force_n, in_contact=in_contact,
        )

    def step_camera_tick(self) -> Tick:
        """Advance to the next camera frame; returns it with the tactile frames sampled on the way."""
        if self.done:
            raise RuntimeError("the session is done: no camera ticks left")
        target = self._camera_steps[self._next_camera]
        readings, times, true = [], [], []
        while True:
            while self._next_tactile < len(self._tactile_steps) and self._tactile_steps[self._next_tactile] == self._step:
                self._track()
                readings.append(self.pad.read(self.data))
                true.append(self.pad.last_true)
                times.append(self.config.time_base_ms + self._step * self._dt_ms)
                self._next_tactile += 1
            if self._step >= target:
                break
            self._set_points()
            mujoco.mj_step(self.model, self.data)
            self._step += 1
        self._track()
        if not readings:  # the state's normal force: the pad's true forces at its last reading
            self.pad.read(self.data)
        frame = expose(self.camera.render(self.data), self.look, self.image_size) if self.camera is not None else None
        self._next_camera += 1
        self._last_state = self._state(float(self.pad.last_true[..., 2].sum()))
        tactile = np.stack(readings) if readings else np.zeros((0, 4, 4, 3), np.float32)
        forces = np.stack(true) if true else np.zeros((0, 4, 4, 3), np.float32)
        return Tick(frame, self._last_state.time_ms, tactile, np.asarray(times, np.float64), self._last_state, forces)

    @property
    def state(self) -> SessionState | None:
        """The true state at the last camera tick (None before the first tick)."""
        return self._last_state

    def outcome(self) -> TrialOutcome:
        final_def = max(0.0, self._rest_extent - self._object_extent_x())
        label = label_from_physics(self.max_slip_mm, self.peak_deformation_mm, self.spec.damage_limit_mm, self.config)
        return TrialOutcome(
            label=label, lifted_without_slip=self.max_slip_mm <= self.config.slip_threshold_mm,
            max_slip_mm=self.max_slip_mm, peak_deformation_mm=self.peak_deformation_mm,
            final_deformation_mm=final_def, damage_limit_mm=self.spec.damage_limit_mm,
            final_object_lift_mm=self._object_z() - self._rest_z,
        )

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()
            self.camera = None

    def __enter__(self) -> "GraspSession":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class TrialResult:
    """A finished trial: the GSA recording (with ground truth in ``extras``) and its physics label."""

    object_name: str
    width_mm: float
    force_n: float
    seed: int
    outcome: TrialOutcome
    recording: CaseRecording | None
    states: list[SessionState] = field(default_factory=list)

    @property
    def label(self) -> int:
        return self.outcome.label

    @property
    def case_name(self) -> CaseName:
        return CaseName(round(self.width_mm, 2), int(round(self.force_n)), self.label)


def run_trial(spec: ObjectSpec, width_mm: float, force_n: float, seed: int = 0, image_size: int = 112,
              config: TrialConfig = TrialConfig(), render: bool = True) -> TrialResult:
    """Run the fixed-preset protocol through a :class:`GraspSession` and record both sensors.

    With ``render=False`` no frames are made and ``recording`` is None (used for calibration).
    """
    frames, vtimes, tactile, ttimes, states, true = [], [], [], [], [], []
    record_from_ms = config.time_base_ms + 1000.0 * config.record_start_s
    with GraspSession(spec, width_mm, force_n, seed, image_size, config, render) as session:
        while not session.done:
            tick = session.step_camera_tick()
            if tick.time_ms < record_from_ms:  # before the recording starts: physics only
                continue
            frames.append(tick.frame)
            vtimes.append(tick.time_ms)
            tactile.extend(tick.tactile)
            true.extend(tick.tactile_forces)
            ttimes.extend(tick.tactile_times_ms)
            states.append(tick.state)
        outcome = session.outcome()
        width, force = session.preset
        pose = session.look.pose.as_row()
    recording = None
    if render:
        recording = CaseRecording(
            visual=np.stack(frames), visual_times=np.asarray(vtimes, np.float64),
            tactile=tactile_to_image(np.stack(tactile)), tactile_times=np.asarray(ttimes, np.float64),
            extras={"tactile_forces": np.stack(true).astype(np.float32),
                    "state_per_visual_frame": np.stack([s.as_row() for s in states]),
                    "camera_pose": pose},
        )
    return TrialResult(spec.name, width, force, int(seed), outcome, recording, states)
