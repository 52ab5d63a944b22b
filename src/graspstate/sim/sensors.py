"""The simulated rig's two sensors: the 4x4 three-axis taxel pad and the offscreen wrist camera.

Taxels: MuJoCo's touch-grid plugin reads nothing on flex contacts (DESIGN.md §5), so the pad's
reading is built from ``mj_contactForce`` over the pad's contact points. Each contact's force is
spread over the taxels with a Gaussian kernel (the elastomer cover of a uSkin spreads a point load
over neighbouring taxels), so a contact's share is preserved and the total equals the contact force.
Over the part of the pad the object's face covers, the load is shared as a tilted face pressed into
an elastic foundation would share it (:func:`foundation_shares`, a tilt drawn per trial): a light
grip loads the nearest taxels only, a firm one all of them with a gradient.

Tactile image (the GSA layout's 4x4 RGB JPG, R, G, B = x, y, z), as the real recordings encode a
XELA reading (fitted by ``graspstate fit-sensor``, :mod:`graspstate.sim.sensor_fit`): every axis is a
magnitude in counts from a zero floor, clipped to 0-255 and rounded, and

* every axis follows the normal load through a saturating response,
  ``A_axis * g_trial * g_taxel * F / (F + F_half_axis / 16)`` per taxel (F in N), ``x`` the
  strongest and steepest, ``y``/``z`` weaker and less steep, times a per-taxel ratio (log-normal);
* ``y`` adds ``k`` * |vertical shear| (the weight carried during the lift), ``z`` ``k`` * |horizontal shear|;
* a held load reads a little less over time (creep, the fitted relative fall per second);
* white noise per axis; channels dead per trial (reading 0) with the fitted share per axis.

The trial gain ``g_trial`` and the taxel gains are drawn per trial with the fitted spreads between
objects and over the pad, so levels vary between trials as they do between real objects and a
model cannot lean on one object's level. The parameters come from the fitted file shipped with the
package (``sim/xela_fit.yaml``) and can be overridden through ``TrialConfig.tactile_*``.
"""

from __future__ import annotations

import os
import threading
import sys
from dataclasses import dataclass, fields
from pathlib import Path

import mujoco
import numpy as np

from graspstate.checks import check_number_fields
from graspstate.domain import TAXEL_GRID, TAXELS, counts_to_pixels
from graspstate.sim.scene import PAD_HALF_MM

TAXEL_ROWS, TAXEL_COLS = TAXEL_GRID
N_TAXELS = TAXELS
FULL_SCALE_COUNTS = 255.0
SPREAD_SIGMA_TAXELS = 0.6  # Gaussian spread of a point load, in taxel pitches
ELASTOMER_TAU_S = 0.03  # the pad's cover follows the contact force with this time constant (chosen)
# The pad and the object's face are never exactly parallel: per trial the gap between them grows
# across the pad by a random tilt (sd of the gap step per taxel pitch), and the cover presses back
# like an elastic foundation (per-taxel stiffness), so a light grip loads only the nearest taxels
# and a firm one all of them with a gradient, as the real recordings show. Only the product of the
# two matters; the stiffness is chosen, the tilt is fitted to the real recordings by
# ``scripts/fit_contact_tilt.py`` (the compare distance over a grid, docs/results/sim-to-real.md).
CONTACT_TILT_MM = 0.25  # sd of the gap step per taxel pitch (6 mm): ~2.4 degrees (fitted, see above)
# The real pad is not only tilted at random: on every real object a light grip loads the first two
# rows of the recorded grid first (their share of x: 0.78 sliding, 0.54 appropriate, 0.49 excessive),
# i.e. the fingers close a little out of parallel. The mean row tilt (gap growing from row 0 to
# row 3) is fitted by the same script on the compare distance, which counts that share.
CONTACT_TILT_MEAN_MM = 0.10  # mm per taxel pitch (fitted: x_top_share distance 0.052 vs 0.163 at 0)
FOUNDATION_N_PER_MM = 1.0  # per taxel
# The y rise over a real lift (fitted, counts) is turned into counts per newton of shear with the
# shear one pad carries for a reference object of 0.2 kg (half its weight): the real objects'
# weights are not recorded, so this reference is the one assumption of the shear gain.
REFERENCE_PAD_SHEAR_N = 0.2 * 9.81 / 2


@dataclass(frozen=True)
class TactileSensorModel:
    """How the GSA/XELA pad turns taxel forces into counts (see the module docstring).

    ``ideal()`` gives a noiseless, gain-1 pad with no dead channels; ``fitted()`` the parameters of
    the shipped fit (the default of every ``TrialConfig``).
    """

    half_force_x: float = 1.0  # pad-total normal force at half response, per axis (per taxel: / 16)
    half_force_y: float = 1.0
    half_force_z: float = 1.0
    full_x: float = 200.0  # response at infinite force before the gains, per axis (counts)
    full_y: float = 50.0
    full_z: float = 50.0
    object_gain_log_sd: float = 0.0  # per-trial gain, log-normal
    taxel_gain_log_sd: float = 0.0  # per-taxel gain, log-normal
    ratio_y_log_sd: float = 0.0  # per-taxel spread of y (and z) about x, log-normal with mean 1
    ratio_z_log_sd: float = 0.0
    # per-trial factor on every taxel's y/x (and z/x): the shear and tangential response differ
    # between objects (surface, shape) as much as the normal one does, log-normal with mean 1
    object_ratio_y_log_sd: float = 0.0
    object_ratio_z_log_sd: float = 0.0
    shear_counts_per_n: float = 0.0  # y/z counts per N of per-taxel shear
    noise_x: float = 0.0  # white noise per reading (counts)
    noise_y: float = 0.0
    noise_z: float = 0.0
    dead_x: float = 0.0  # share of channels dead (reading 0) per trial
    dead_y: float = 0.0
    dead_z: float = 0.0
    relax_per_s: float = 0.0  # relative fall of a held load's reading per second (elastomer creep)
    tilt_mm: float = 0.0  # sd of the pad-object gap step per taxel pitch, drawn per trial (see CONTACT_TILT_MM)
    tilt_mean_mm: float = 0.0  # mean of the row tilt: > 0, the gap grows from row 0 to row 3 (CONTACT_TILT_MEAN_MM)
    foundation_n_per_mm: float = FOUNDATION_N_PER_MM  # per-taxel stiffness of the contact (elastic foundation)

    def __post_init__(self) -> None:
        check_number_fields(self, low=0.0)
        for name in ("dead_x", "dead_y", "dead_z"):
            if getattr(self, name) >= 1:
                raise ValueError(f"TactileSensorModel.{name}={getattr(self, name)!r}: expected a share below 1")
        for name in ("half_force_x", "half_force_y", "half_force_z", "foundation_n_per_mm"):
            if getattr(self, name) <= 0:
                raise ValueError(f"TactileSensorModel.{name} must be > 0")

    @classmethod
    def ideal(cls) -> "TactileSensorModel":
        """No noise, no gain spread, no dead channels (the fitted response curves stay)."""
        f = cls.fitted()
        return cls(half_force_x=f.half_force_x, half_force_y=f.half_force_y, half_force_z=f.half_force_z,
                   full_x=f.full_x, full_y=f.full_y, full_z=f.full_z)

    @classmethod
    def from_fit(cls, fit: dict) -> "TactileSensorModel":
        """The model of a ``fit-sensor`` result (``sensor_fit.load_fit``)."""
        s = fit["sensor"]
        noise, dead = s["noise_counts"], s["dead_channel_share"]
        half, full = s["response_half_force_n"], s["response_full_counts"]
        return cls(
            half_force_x=half[0], half_force_y=half[1], half_force_z=half[2],
            full_x=full[0], full_y=full[1], full_z=full[2],
            object_gain_log_sd=s["object_gain_log_sd"], taxel_gain_log_sd=s["taxel_gain_log_sd"],
            ratio_y_log_sd=s["ratio_y_log_sd"], ratio_z_log_sd=s["ratio_z_log_sd"],
            object_ratio_y_log_sd=s.get("object_ratio_y_log_sd", 0.0),
            object_ratio_z_log_sd=s.get("object_ratio_z_log_sd", 0.0),
            shear_counts_per_n=s["lift_y_rise_counts"] / (REFERENCE_PAD_SHEAR_N / N_TAXELS),
            noise_x=noise[0], noise_y=noise[1], noise_z=noise[2],
            dead_x=dead[0], dead_y=dead[1], dead_z=dead[2], relax_per_s=s.get("relax_per_s", 0.0),
            tilt_mm=CONTACT_TILT_MM, tilt_mean_mm=CONTACT_TILT_MEAN_MM,
        )

    @classmethod
    def fitted(cls) -> "TactileSensorModel":
        global _FITTED
        if _FITTED is None:
            from graspstate.sim.sensor_fit import load_fit

            _FITTED = cls.from_fit(load_fit())
        return _FITTED


_FITTED: TactileSensorModel | None = None


class _SensorInstance:
    """One pad's per-trial draws (gains, ratios, dead channels) and the per-reading encoding."""

    def __init__(self, model: TactileSensorModel, rng: np.random.Generator):
        shape = (TAXEL_ROWS, TAXEL_COLS)
        self.model, self.rng = model, rng
        self.trial_gain = float(np.exp(rng.normal(0.0, model.object_gain_log_sd)))
        self.gain = self.trial_gain * np.exp(rng.normal(0.0, model.taxel_gain_log_sd, shape))
        self.ratio_y = np.exp(rng.normal(-model.ratio_y_log_sd**2 / 2, model.ratio_y_log_sd, shape))
        self.ratio_z = np.exp(rng.normal(-model.ratio_z_log_sd**2 / 2, model.ratio_z_log_sd, shape))
        u = rng.random((*shape, 3))
        self.dead = u < np.array([model.dead_x, model.dead_y, model.dead_z])
        self.noise = np.array([model.noise_x, model.noise_y, model.noise_z])
        # the pad-object gap per taxel (mm, before the contact closes it): a plane tilted at random
        rows, cols = np.meshgrid(np.arange(shape[0]) - (shape[0] - 1) / 2, np.arange(shape[1]) - (shape[1] - 1) / 2,
                                 indexing="ij")
        tilt_rows, tilt_cols = rng.normal(0.0, model.tilt_mm, 2) if model.tilt_mm > 0 else (0.0, 0.0)
        tilt_rows += model.tilt_mean_mm
        self.gap = tilt_rows * rows + tilt_cols * cols
        # drawn last, so the other draws stay those of a pad without the per-trial ratios
        self.ratio_y = self.ratio_y * np.exp(rng.normal(-model.object_ratio_y_log_sd**2 / 2, model.object_ratio_y_log_sd))
        self.ratio_z = self.ratio_z * np.exp(rng.normal(-model.object_ratio_z_log_sd**2 / 2, model.object_ratio_z_log_sd))
        self._loaded_since: float | None = None

    def counts(self, forces: np.ndarray) -> np.ndarray:
        """Noise-free encoded reading (counts, before clipping) of true forces [4, 4, 3] (N)."""
        m = self.model
        normal = np.maximum(forces[..., 2], 0.0)[..., None]
        half = np.array([m.half_force_x, m.half_force_y, m.half_force_z]) / N_TAXELS
        full = np.array([m.full_x, m.full_y, m.full_z])
        out = full * self.gain[..., None] * normal / (normal + half)
        out[..., 1] *= self.ratio_y
        out[..., 2] *= self.ratio_z
        out[..., 1] += m.shear_counts_per_n * self.gain * np.abs(forces[..., 1])
        out[..., 2] += m.shear_counts_per_n * self.gain * np.abs(forces[..., 0])
        return out

    def apply(self, forces: np.ndarray, time_s: float = 0.0) -> np.ndarray:
        """True taxel forces [4, 4, 3] (N) -> the reading in counts, float [4, 4, 3], within 0-255."""
        forces = np.asarray(forces, dtype=np.float64)
        reading = self.counts(forces)
        if self.model.relax_per_s > 0:  # creep since the load came on (reset when it goes)
            loaded = forces[..., 2].sum() > 0.05
            self._loaded_since = (self._loaded_since if self._loaded_since is not None else time_s) if loaded else None
            if loaded:
                reading *= max(0.0, 1.0 - self.model.relax_per_s * (time_s - self._loaded_since))
        if self.noise.any():
            reading = reading + self.rng.normal(0.0, 1.0, reading.shape) * self.noise
        reading = np.clip(reading, 0.0, FULL_SCALE_COUNTS)
        reading[self.dead] = 0.0
        return reading


class TaxelPad:
    """Bins the contact forces on one pad geom into a [4, 4, 3] array (shear x, shear y, normal) in N.

    Row 0 is the top row of the pad, column 0 the -y edge; taxels are numbered row by row.
    :meth:`read` reports through ``sensor`` (the fitted model when None); the undistorted forces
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
        self._pitch = (pitch_u, pitch_v)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.sensor = _SensorInstance(sensor if sensor is not None else TactileSensorModel.fitted(), self.rng)
        self.last_true = np.zeros((TAXEL_ROWS, TAXEL_COLS, 3), dtype=np.float32)
        self._felt: np.ndarray | None = None
        self._felt_time = 0.0
        self._f6 = np.zeros(6)

    def contact_forces(self, data: mujoco.MjData) -> list[tuple[np.ndarray, np.ndarray, float]]:
        """(pad-local position, pad-local force on the pad, signed distance) for every contact on the pad."""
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
            out.append((rot.T @ (c.pos - centre), rot.T @ on_pad, float(c.dist)))
        return out

    def true_forces(self, data: mujoco.MjData) -> np.ndarray:
        """The undistorted contact forces now: float64 [4, 4, 3] = (shear x, shear y, normal), in N.

        The pad's total contact force (exact, from the solver) is shared over the taxels as an
        elastomer cover presses back: in proportion to the local indentation, over the part of each
        taxel the object's face covers. The solver's own split between the few flex vertices
        touching the pad is statically indeterminate and flickers from step to step, so it is not
        used: the load is shared by the coverage, from the extent of the object's vertices facing
        the pad (so a pad sliding off the object's top loses load row by row).
        """
        forces = np.zeros((TAXEL_ROWS, TAXEL_COLS, 3))
        contacts = self.contact_forces(data)
        if not contacts:
            return forces
        total = np.sum([f for _, f, _ in contacts], axis=0)
        # normal: the object pushes the pad outwards, i.e. against its inward axis
        load = np.array([total[1], total[2], -self.inward * total[0]])
        forces += load * self._shares(data, contacts, max(float(load[2]), 0.0))[..., None]
        return forces

    def _shares(self, data: mujoco.MjData, contacts, load_n: float) -> np.ndarray:
        """Each taxel's share of the pad's normal load ``load_n`` (N) [4, 4] (sums to 1)."""
        pos = np.array([c[0] for c in contacts])
        depth = np.array([max(-c[2], 0.0) for c in contacts])
        cu, cv = np.meshgrid(self._centres_u, self._centres_v)  # [rows, cols]
        # a face tilt fitted through the few contact depths flickers with the solver's noise, so
        # the indentation is taken as even over the covered part; the pad's taxel gains (fitted
        # spread) make the pattern uneven, as on the real pad
        indent = np.ones(cu.shape)
        rot = data.geom_xmat[self.geom_id].reshape(3, 3)
        local = (data.flexvert_xpos - data.geom_xpos[self.geom_id]) @ rot  # [V, 3] pad frame
        near = np.abs(local[:, 0] * self.inward - PAD_HALF_MM[0] / 1000.0) < 0.015
        verts = local[near] if near.sum() >= 2 else local
        cover = (_overlap(self._centres_u, self._pitch[0], verts[:, 1].min(), verts[:, 1].max())[None, :]
                 * _overlap(self._centres_v, self._pitch[1], verts[:, 2].min(), verts[:, 2].max())[:, None])
        weight = cover * indent
        if weight.sum() <= 1e-9:  # touching at the very rim: fall back to the contact points
            weight = np.zeros(cu.shape)
            for (p, _, _), d in zip(contacts, depth + 1e-6):
                weight += d * np.exp(-((cu - p[1]) ** 2 + (cv - p[2]) ** 2) / (2 * self._sigma**2))
            return weight / weight.sum()
        return foundation_shares(weight, self.sensor.gap, load_n, self.sensor.model.foundation_n_per_mm)

    def read(self, data: mujoco.MjData) -> np.ndarray:
        """The sensor's reading now: float32 [4, 4, 3] counts (x normal load, y, z), see the module.

        The elastomer responds with a time constant (``ELASTOMER_TAU_S``): the taxels see the
        contact force low-passed, which also removes the solver's step-to-step contact chatter of a
        sliding grasp (tens of counts, where the real pad's row-to-row change is ~3)."""
        forces = self.true_forces(data)
        self.last_true = forces.astype(np.float32)
        t = float(data.time)
        if self._felt is None or t <= self._felt_time:
            self._felt = forces
        else:
            self._felt = elastomer_follow(self._felt, forces, t - self._felt_time)
        self._felt_time = t
        return self.sensor.apply(self._felt, t).astype(np.float32)


def elastomer_follow(felt: np.ndarray, forces: np.ndarray, dt_s: float) -> np.ndarray:
    """What the cover feels ``dt_s`` after feeling ``felt`` under ``forces``: a first-order lag
    with ``ELASTOMER_TAU_S``."""
    return felt + (1.0 - np.exp(-dt_s / ELASTOMER_TAU_S)) * (forces - felt)


def foundation_shares(cover: np.ndarray, gap: np.ndarray, load_n: float, stiffness: float) -> np.ndarray:
    """Shares of a normal load pressed through an elastic foundation onto a tilted face.

    Taxel ``i`` (covered by the object's face to the share ``cover_i``) carries
    ``stiffness * cover_i * max(0, depth - gap_i)``; the common depth is the one whose loads sum to
    ``load_n`` (water filling over the taxels sorted by gap). With no tilt (all gaps equal) the
    shares are the cover's, as without a foundation.
    """
    cover = np.asarray(cover, np.float64)
    total = cover.sum()
    if total <= 0:
        raise ValueError("foundation_shares: no covered taxel")
    if load_n <= 0 or np.ptp(gap[cover > 0]) == 0:
        return cover / total
    c, g = cover.ravel(), np.asarray(gap, np.float64).ravel()
    order = [i for i in np.argsort(g, kind="stable") if c[i] > 0]
    need = load_n / stiffness
    depth = g[order[-1]]
    acc_c = acc_cg = 0.0
    for j, i in enumerate(order):
        acc_c += c[i]
        acc_cg += c[i] * g[i]
        depth = (need + acc_cg) / acc_c  # the depth if only the taxels so far touch
        if j + 1 == len(order) or depth <= g[order[j + 1]]:
            break
    loads = c * np.maximum(depth - g, 0.0)
    return (loads / loads.sum()).reshape(cover.shape)


def _overlap(centres: np.ndarray, pitch: float, lo: float, hi: float) -> np.ndarray:
    """Share of each taxel cell (centre +- pitch / 2) inside [lo, hi]."""
    return np.clip((np.minimum(centres + pitch / 2, hi) - np.maximum(centres - pitch / 2, lo)) / pitch, 0.0, 1.0)


def tactile_to_image(reading: np.ndarray) -> np.ndarray:
    """Pad readings [..., 4, 4, 3] in counts -> the GSA tactile pixels (uint8, R, G, B = x, y, z)."""
    return counts_to_pixels(reading)


# Frames rendered before a redrawn window, so that the elastomer's lag starts from the felt load
# (12 frames at ~66 Hz: 0.18 s, six time constants).
REDRAW_HISTORY_FRAMES = 12


@dataclass(frozen=True)
class PadRedraw:
    """Training-time augmentation: a window's tactile frames encoded again from the simulator's true
    taxel forces (``tactile_forces.npy`` of a generated case) by a freshly drawn pad.

    A generated case carries one pad draw (trial gain, per-taxel gains and y/z ratios, dead
    channels, noise); a model trained on 13 x 24 of them learns some draws' patterns and misses
    a crush read through another (docs/control.md, "One draw per seed"). Redrawing the pad for a
    ``share`` of the training windows shows every window through many draws, so the label can only
    be learnt from what the forces say. The stored forces already carry the trial's contact (tilt,
    coverage); the elastomer's lag, creep, noise, clipping and the dataset's 4:2:0 JPEG are applied
    as the simulator applies them (creep counted from the first rendered frame). ``model`` must be
    the sensor model the dataset was generated with (the fitted one by default).
    """

    share: float = 1.0
    model: TactileSensorModel | None = None  # None: TactileSensorModel.fitted()
    jpeg_quality: int | None = 95

    def __post_init__(self) -> None:
        if not 0.0 <= self.share <= 1.0:
            raise ValueError(f"PadRedraw.share={self.share!r}: expected a share in [0, 1]")

    history_frames = REDRAW_HISTORY_FRAMES  # not a field: the lag's warm-up, the same for every redraw

    @classmethod
    def for_dataset(cls, root, share: float) -> "PadRedraw":
        """The redraw for a generated dataset under ``root``: its manifest's sensor model (the
        ``tactile_*`` fields of the trial config it was generated with)."""
        from graspstate.data.layout import DataFormatError
        from graspstate.data.manifest import MANIFEST_JSON, read_manifest

        doc = read_manifest(root)
        if doc is None:
            raise DataFormatError(Path(root) / MANIFEST_JSON, "missing: a tactile redraw needs a dataset made by "
                                  "`graspstate simulate` (its manifest names the sensor model, its cases hold the "
                                  "true taxel forces)")
        from graspstate.sim.trial import TrialConfig  # trial imports this module

        trial = TrialConfig.from_dict(doc.get("settings", {}).get("trial_config", {}), source=str(Path(root) / MANIFEST_JSON))
        return cls(share=share, model=trial.sensor_model())  # fields the manifest does not name: the defaults (the fit)

    def render(self, forces: np.ndarray, times_ms: np.ndarray, rng: np.random.Generator,
               keep: np.ndarray | None = None) -> np.ndarray:
        """True forces [n, 4, 4, 3] (N) at ``times_ms`` [n] -> tactile pixels uint8 [n, 4, 4, 3] as stored;
        with ``keep`` (frame indices) only those frames (the earlier ones still feed the lag; the
        JPEG, most of the cost, is paid for the kept frames only)."""
        forces = np.asarray(forces, np.float64)
        if forces.ndim != 4 or forces.shape[1:] != (TAXEL_ROWS, TAXEL_COLS, 3) or len(times_ms) != len(forces):
            raise ValueError(f"PadRedraw.render: expected forces [n, 4, 4, 3] with n time stamps, got "
                             f"{forces.shape} and {len(times_ms)}")
        pad = _SensorInstance(self.model or TactileSensorModel.fitted(), rng)
        counts = np.empty(forces.shape, np.float64)
        felt, prev = forces[0], float(times_ms[0])
        for i, (f, t) in enumerate(zip(forces, times_ms)):
            felt = elastomer_follow(felt, f, (float(t) - prev) / 1000.0) if i else f
            prev = float(t)
            counts[i] = pad.apply(felt, prev / 1000.0)
        pixels = tactile_to_image(counts.astype(np.float32))
        if keep is not None:
            pixels = pixels[np.asarray(keep)]
        if self.jpeg_quality is not None:
            from graspstate.data.layout import jpeg_roundtrip

            pixels = np.stack([jpeg_roundtrip(frame, self.jpeg_quality) for frame in pixels])
        return pixels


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
            errors.append(f"MUJOCO_GL={name!r}: {type(exc).__name__}: {exc}")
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
