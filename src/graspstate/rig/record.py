"""``graspstate record``: the paper's data collection on a rig, written in the GSA layout.

``presets.yaml`` lists, per object, the grasps to record::

    seed: 0
    objects:
      tofu_box:
        - {width_mm: 62, force_n: 5, label: sliding}
        - {width_mm: 55, force_n: 12, label: appropriate}
        - {width_mm: 44, force_n: 32}          # no label: the twin's physics label

Each trial runs the live loop's protocol without adjustment (grip at the preset, lift, hold) and
keeps every camera frame and tactile frame with its time stamp (epoch ms). The case is written
with :func:`graspstate.data.layout.write_case`: into a hidden temporary folder, then renamed, so a
killed ``record`` leaves no half-written case under a real name (readers skip hidden folders) and
a rerun skips the cases already on disk. A real rig needs a label per preset (the operator knows
which state the preset produces); against the twin a missing label is the simulator's.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from graspstate.control.policies import HoldController
from graspstate.data.layout import CaseName, CaseRecording, write_case
from graspstate.domain import LABELS, GripperLimits
from graspstate.rig.config import RigConfig
from graspstate.rig.devices import Rig


@dataclass(frozen=True)
class Preset:
    object: str
    width_mm: float
    force_n: float
    label: str | None = None


def load_presets(path: Path | str) -> tuple[list[Preset], int]:
    """The presets and the seed of ``presets.yaml``; errors name the file and the entry."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except (OSError, yaml.YAMLError) as exc:
        raise ValueError(f"{path}: cannot read the presets ({exc})") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("objects"), dict) or not raw["objects"]:
        raise ValueError(f"{path}: expected 'objects:' mapping each object name to a list of presets")
    unknown = sorted(set(raw) - {"objects", "seed"})
    if unknown:
        raise ValueError(f"{path}: unknown key(s) {unknown}; expected 'objects' and optionally 'seed'")
    out = []
    for name, entries in raw["objects"].items():
        if not isinstance(entries, list) or not entries:
            raise ValueError(f"{path}: objects.{name}: expected a list of {{width_mm, force_n[, label]}}")
        for k, e in enumerate(entries):
            where = f"{path}: objects.{name}[{k}]"
            if not isinstance(e, dict) or not {"width_mm", "force_n"} <= set(e) or set(e) - {"width_mm", "force_n", "label"}:
                raise ValueError(f"{where}: expected {{width_mm, force_n[, label]}}, got {e!r}")
            label = e.get("label")
            if label is not None and label not in LABELS:
                raise ValueError(f"{where}.label: expected one of {list(LABELS)}, got {label!r}")
            try:
                width, force = float(e["width_mm"]), float(e["force_n"])
            except (TypeError, ValueError):
                raise ValueError(f"{where}: width_mm and force_n must be numbers") from None
            if not (0 <= width <= 110 and 0 < force <= 40):
                raise ValueError(f"{where}: width {width} mm / force {force} N outside the RG2's 0-110 mm / 3-40 N")
            out.append(Preset(str(name), width, force, label))
    return out, int(raw.get("seed", 0))


class Recorder:
    """One trial's frames and their stamps (the live loop's ``recorder``)."""

    def __init__(self) -> None:
        self.frames: list[np.ndarray] = []
        self.frame_times: list[float] = []
        self.taxels: list[np.ndarray] = []
        self.taxel_times: list[float] = []

    def visual(self, frame: np.ndarray, stamp_s: float) -> None:
        self.frames.append(np.asarray(frame, dtype=np.uint8))
        self.frame_times.append(stamp_s * 1000.0)

    def tactile(self, pixels: np.ndarray, stamp_s: float) -> None:
        self.taxels.append(np.asarray(pixels, dtype=np.uint8))
        self.taxel_times.append(stamp_s * 1000.0)

    def recording(self, extras: dict | None = None) -> CaseRecording:
        if not self.frames or not self.taxels:
            raise RuntimeError(f"nothing to write: {len(self.frames)} camera and {len(self.taxels)} tactile frames")
        return CaseRecording(np.stack(self.frames), np.asarray(self.frame_times), np.stack(self.taxels),
                             np.asarray(self.taxel_times), extras or {})


def record(rig_config: RigConfig, presets_path: Path | str, out: Path | str, image_size: int = 112,
           rig: Rig | None = None) -> list[dict]:
    """Record every preset of ``presets.yaml`` into ``out`` (GSA layout); returns one row per case."""
    presets, seed = load_presets(presets_path)
    out = Path(out)
    own = rig is None
    rig = rig or Rig(rig_config, image_size).connect()
    limits = GripperLimits(force_quantum_n=rig_config.rg2.force_quantum_n)
    rows = []
    try:
        for p in presets:
            if p.label is not None and (out / p.object / str(_case(p, p.label))).is_dir():
                rows.append({"object": p.object, "case": str(_case(p, p.label)), "skipped": "exists"})
                continue  # resumed: recorded by an earlier run
            rec = Recorder()
            trace, extras = run_protocol(rig, p, seed, limits, rec)
            if extras["fault"]:
                print(f"graspstate record: {p.object} {p.width_mm} mm / {p.force_n} N not written: {extras['fault']}",
                      file=sys.stderr)
                rows.append({"object": p.object, "case": None, "fault": extras["fault"]})
                continue
            label = p.label
            if label is None:
                if not trace.outcome:
                    raise ValueError(f"{p.object} {p.width_mm} mm / {p.force_n} N: a real rig needs a label per preset")
                label = LABELS[int(trace.outcome["label"])]
            name = _case(p, label)
            extras_npy = {}
            if extras.get("truth_rows"):
                extras_npy["state_per_visual_frame"] = np.asarray(extras["truth_rows"], dtype=np.float64)
            path = write_case(out, p.object, name, rec.recording(extras_npy), overwrite=False) \
                if not (out / p.object / str(name)).exists() else None
            rows.append({"object": p.object, "case": str(name), "path": str(path) if path else None,
                         "visual_frames": len(rec.frames), "tactile_frames": len(rec.taxels),
                         "skipped": None if path else "exists"})
            print(f"{p.object}/{name}: {len(rec.frames)} camera, {len(rec.taxels)} tactile frames", flush=True)
    finally:
        if own:
            rig.close()
    return rows


def _case(p: Preset, label: str) -> CaseName:
    return CaseName(round(p.width_mm, 2), int(round(p.force_n)), LABELS.index(label))


def run_protocol(rig: Rig, preset: Preset, seed: int, limits: GripperLimits, recorder: Recorder):
    """One grasp-and-lift without adjustment, every frame to ``recorder``."""
    from graspstate.rig.live import run_trial

    return run_trial(rig, None, HoldController(limits), preset.object, "preset", preset.width_mm, preset.force_n,
                     seed, recorder=recorder)
