"""The dataset generator: calibrate each object, plan balanced presets, run trials in parallel,
write the GSA layout (atomically, resumable) and a manifest of presets and outcomes.

Balancing (the paper picked widths/forces "to balance the number of routines with different
labels"): a short force sweep per object (no rendering) finds its slip force (least force that lifts
without slip) and damage force (force whose squeeze reaches the damage limit). Each planned trial
aims at one label and draws its preset from that label's region, using two mechanisms so that
neither force nor width alone gives the label away:

* force-limited (fingers commanded well inside the object): force below the slip force -> sliding,
  between the two -> appropriate, above the damage force -> excessive;
* width-limited (target width stops the fingers first): width just inside the object -> a weak grip
  (sliding) even at high force, a squeeze short of the damage limit (appropriate) at high force, or
  (``GenerateOptions.near_limit_share`` of the excessive trials) a squeeze just past it, 1.1-1.7
  damage limits: the crushes a gripper commanded to a width inside the object makes, and the states
  a controller relaxing a crushing grip passes through, which force-limited crushes (far past the
  limit) leave out.

The label written is always the one the physics produced. Trial seeds and presets are a pure
function of (seed, object, trial index), so an interrupted run resumes by skipping the planned
trials whose case folder (any label) exists; the manifest is rebuilt from the case folders.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import json
import multiprocessing as mp
import os
import shutil
import tempfile
import zlib
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from graspstate import atomic
from graspstate.atomic import TMP_PREFIX
from graspstate.atomic import write_text as atomic_write_text
from graspstate.cluster import EXECUTORS, ray_map
from graspstate.config import Config, ConfigError, option
from graspstate.data.layout import CaseName, format_width, write_case
from graspstate.data.manifest import MANIFEST_JSON, config_hash, object_hash, read_manifest
from graspstate.domain import APPROPRIATE, EXCESSIVE, SLIDING
from graspstate.errors import UserError
from graspstate.sim.objects import Catalogue, ObjectSpec, load_catalogue
from graspstate.sim.scene import FINGER_KP, MAX_FORCE_N, MAX_WIDTH_MM, MIN_FORCE_N
from graspstate.sim.trial import TrialConfig, TrialOutcome, run_trial

CALIBRATION_FORCES = (3.0, 4.5, 6.0, 7.5, 9.0, 11.0, 14.0, 18.0, 25.0, 40.0)
FINGER_KP_N_PER_MM = FINGER_KP / 1000.0
WIDTH_LIMITED_SHARE = 0.15  # planned appropriate grips that the width, not the force, stops
NEAR_LIMIT_SQUEEZE = (1.1, 1.7)  # width-limited excessive trials: squeeze in damage limits
MANIFEST_CSV, CALIBRATION_JSON, LOCK_FILE = "manifest.csv", "calibration.json", ".simulate.lock"
OUTCOME_EXTRA = "trial_outcome"  # per-case .npy: label, max slip, peak/final deformation, limit, lift, seed
OUTCOME_FIELDS = ("label", "max_slip_mm", "peak_deformation_mm", "final_deformation_mm",
                  "damage_limit_mm", "final_object_lift_mm", "seed")
MANIFEST_COLUMNS = ("object", "trial", "case", "seed", "width_mm", "force_n", "target_label", "mechanism",
                    "label", "max_slip_mm", "peak_deformation_mm", "final_deformation_mm",
                    "damage_limit_mm", "final_object_lift_mm", "held_out")


def trial_seed(seed: int, object_name: str, index: int) -> int:
    """A per-trial seed that depends only on the run seed, the object and the trial index."""
    return int(np.random.SeedSequence([seed, zlib.crc32(object_name.encode()), index]).generate_state(1)[0])


# ------------------------------------------------------------------ calibration

@dataclass(frozen=True)
class Calibration:
    """Where an object's labels change along the force axis (force-limited grasp)."""

    object: str
    slip_force_n: float  # least force with no slip above it
    damage_force_n: float  # force whose peak squeeze reaches the damage limit
    stiffness_n_per_mm: float  # slope of force over peak squeeze (a summary for the manifest)
    forces: tuple[float, ...]
    max_slip_mm: tuple[float, ...]
    peak_deformation_mm: tuple[float, ...]

    @classmethod
    def from_sweep(cls, spec: ObjectSpec, forces, outcomes: list[TrialOutcome], config: TrialConfig) -> "Calibration":
        forces = np.asarray(forces, float)
        slip = np.array([o.max_slip_mm for o in outcomes])
        deform = np.array([o.peak_deformation_mm for o in outcomes])
        slipping = slip > config.slip_threshold_mm
        if slipping.all():
            slip_force = MAX_FORCE_N + 1.0
        elif not slipping.any():
            slip_force = MIN_FORCE_N
        else:
            last = int(np.nonzero(slipping)[0].max())
            slip_force = float(forces[last + 1] if last + 1 < len(forces) else MAX_FORCE_N + 1.0)
            slip_force = 0.5 * (forces[last] + slip_force) if last + 1 < len(forces) else slip_force
        order = np.argsort(forces)
        deform_sorted = np.maximum.accumulate(deform[order])
        damage_force = float(np.interp(spec.damage_limit_mm, deform_sorted, forces[order],
                                       left=MIN_FORCE_N, right=MAX_FORCE_N + 1.0))
        stiffness = float(np.polyfit(deform[order], forces[order], 1)[0])
        return cls(spec.name, float(slip_force), damage_force, max(stiffness, 0.05), tuple(forces.tolist()),
                   tuple(slip.tolist()), tuple(deform.tolist()))


    def squeeze_at(self, force_n: float) -> float:
        """Peak squeeze (mm) a force-limited grasp reaches at ``force_n`` (interpolated sweep)."""
        return float(np.interp(force_n, self.forces, np.maximum.accumulate(self.peak_deformation_mm)))


def _calibration_job(job: tuple[ObjectSpec, float, int, TrialConfig]) -> TrialOutcome:
    spec, force, seed, config = job
    return run_trial(spec, 0.0, force, seed=seed, config=config, render=False).outcome


# ------------------------------------------------------------------ planning

@dataclass(frozen=True)
class PlannedTrial:
    object: str
    index: int
    seed: int
    width_mm: float
    force_n: int
    target_label: int
    mechanism: str  # "force" (force-limited) or "width" (width-limited)


def _between(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform in [lo, hi]; an empty range collapses to ``lo`` (the physics still decides the label)."""
    return float(rng.uniform(lo, hi)) if hi > lo else float(lo)


def plan_object(spec: ObjectSpec, cal: Calibration, n_trials: int, seed: int,
                near_limit_share: float = 0.0) -> list[PlannedTrial]:
    """Presets for ``n_trials`` trials aiming at sliding / appropriate / excessive in turn;
    ``near_limit_share`` of the excessive ones width-limited just past the damage limit."""
    w0 = spec.width_mm
    f_slip, f_dmg = cal.slip_force_n, cal.damage_force_n
    lo_f, hi_f = MIN_FORCE_N, MAX_FORCE_N
    if not (lo_f <= f_slip < f_dmg < hi_f):
        raise ValueError(
            f"object {spec.name!r}: calibrated slip force {f_slip:.1f} N and damage force {f_dmg:.1f} N do not "
            f"leave room for all three labels inside {lo_f:g}-{hi_f:g} N; tune its catalogue entry")
    # sliding grasps come from a loose width, as in every real recording (all at the RG2's least
    # force, with a width that barely closes on the object); the squeeze aims below what would
    # carry the weight
    force_sliding = False
    carry_squeeze = spec.estimated_slip_force_n() / max(cal.stiffness_n_per_mm, 0.05)
    # width-limited appropriate grasps: a squeeze whose elastic force carries the weight with margin
    # (Coulomb's estimate too: a force-limited grip is helped by the object wedging between the pads)
    hold_force = 1.5 * max(f_slip, spec.estimated_slip_force_n())
    # ... and no more than ~1.6x that force: the real appropriate grips sit near the least force
    # that holds (see below), so a width-limited one does too
    lo_d = cal.squeeze_at(hold_force) + 0.5
    hi_d = min(0.85 * spec.damage_limit_mm, max(lo_d + 0.5, cal.squeeze_at(1.6 * hold_force)))
    width_mechanism = {SLIDING: True, APPROPRIATE: lo_d < hi_d and hold_force < hi_f, EXCESSIVE: False}
    near_lo, near_hi = (k * spec.damage_limit_mm for k in NEAR_LIMIT_SQUEEZE)
    # force-limited appropriate grasps keep a margin from both thresholds, or sit midway when the
    # thresholds are too close for margins; near the least force that holds, as every real
    # appropriate recording is (the RG2's 3-6 N, ~1-2x the least holding force; 20-40 N crushes),
    # so an appropriate grip is well apart from a crushing one in force, as on the real rig
    appropriate_forces = (1.05 * f_slip + 0.3, min(0.8 * f_dmg, 1.5 * f_slip + 1.5))
    if appropriate_forces[1] < appropriate_forces[0]:
        appropriate_forces = (0.5 * (f_slip + f_dmg),) * 2
    used: set[tuple[str, int]] = set()
    plans = []
    for i in range(n_trials):
        target = (SLIDING, APPROPRIATE, EXCESSIVE)[i % 3]
        rng = np.random.default_rng(trial_seed(seed, spec.name, 10_000 + i))
        for _attempt in range(200):
            # a few width-limited appropriate grips (every real one is force-limited at 3-6 N)
            mech = "width" if rng.random() < WIDTH_LIMITED_SHARE and width_mechanism[target] else "force"
            if target == EXCESSIVE and near_limit_share > 0:
                # its own draw, so a zero share leaves every other trial's preset as it was
                mech = "width" if rng.random() < near_limit_share else "force"
            if target == SLIDING and not force_sliding:
                mech = "width"
            if target == SLIDING and mech == "force":
                force = _between(rng, lo_f, max(lo_f + 0.5, 0.85 * f_slip))
            elif target == SLIDING:  # grip too loose: target width just inside the object
                force = _between(rng, f_slip, hi_f)
            elif target == APPROPRIATE and mech == "force":
                force = _between(rng, *appropriate_forces)
            elif target == APPROPRIATE:  # high force, but the width stops the squeeze short of damage
                force = _between(rng, min(1.2 * f_dmg, hi_f), hi_f)
            elif mech == "width":  # excessive, but the width stops the squeeze just past the limit
                force = _between(rng, min(1.5 * f_dmg, hi_f), hi_f)
            else:
                force = _between(rng, min(1.12 * f_dmg + 0.5, hi_f), hi_f)
            force = int(np.clip(round(force), lo_f, hi_f))
            if mech == "force":
                squeeze = cal.squeeze_at(force)
                width = _between(rng, max(0.0, w0 - 1.6 * squeeze - 15.0), max(0.0, w0 - 1.3 * squeeze - 3.0))
            elif target == SLIDING:
                width = w0 - _between(rng, -1.5, max(0.0, min(1.0, 0.5 * carry_squeeze)))
            else:
                squeeze = _between(rng, near_lo, near_hi) if target == EXCESSIVE else _between(rng, lo_d, hi_d)
                # the finger servos are springs in series with the object: each finger stops short of
                # its target by force / kp, so aim deeper by 2 k squeeze / kp
                width = w0 - squeeze * (1.0 + 2.0 * cal.stiffness_n_per_mm / FINGER_KP_N_PER_MM)
            width = float(np.clip(round(width, 2), 0.0, MAX_WIDTH_MM))
            key = (format_width(width), force)
            if key not in used:
                used.add(key)
                break
        else:
            raise RuntimeError(f"object {spec.name!r}: could not draw {n_trials} distinct presets")
        plans.append(PlannedTrial(spec.name, i, trial_seed(seed, spec.name, i), width, force, target, mech))
    return plans


def existing_case(root: Path, plan: PlannedTrial) -> Path | None:
    """The case folder of a planned trial if it was already written (whatever its label)."""
    for label in (SLIDING, APPROPRIATE, EXCESSIVE):
        p = root / plan.object / str(CaseName(plan.width_mm, plan.force_n, label))
        if p.is_dir():
            return p
    return None


# ------------------------------------------------------------------ running

@dataclass(frozen=True)
class GenerateOptions(Config):
    """What ``simulate`` makes; validated so a bad CLI value fails before any work starts."""

    trials_per_object: int = option(60, "trials simulated per object (labels balanced by the planner)", min=1)
    seed: int = option(0, "seed of the trial plan and of every trial", min=0)
    workers: int = option(1, "parallel worker processes", min=1)
    image_size: int = option(112, "wrist-camera frame side in pixels (square), as rendered and stored", min=8, max=1024)
    held_out: tuple[str, ...] | None = option(None, "objects kept out of training (default: the catalogue's three)",
                                              nargs="*")
    progress: bool = option(True, "progress bars", cli=False)
    executor: str = option("local", "local: this machine's processes; ray: a Ray cluster's workers", choices=EXECUTORS)
    address: str | None = option(None, "the Ray cluster's address (default: a local one with workers CPUs)")
    near_limit_share: float = option(
        0.0, "share of the excessive trials that a width target stops just past the damage limit (1.1-1.7 limits) "
             "instead of a force limit far past it", min=0, max=1)

    def validate(self) -> None:
        if self.address is not None and self.executor != "ray":
            raise ConfigError(f"address {self.address!r} is only used with executor 'ray'")


def _trial_job(job: tuple[Path, ObjectSpec, PlannedTrial, int, TrialConfig]) -> dict:
    root, spec, plan, image_size, config = job
    result = run_trial(spec, plan.width_mm, plan.force_n, seed=plan.seed, image_size=image_size, config=config)
    o = result.outcome
    result.recording.extras[OUTCOME_EXTRA] = np.array([getattr(o, f) for f in OUTCOME_FIELDS[:-1]] + [plan.seed], np.float64)
    write_case(root, spec.name, CaseName(plan.width_mm, plan.force_n, o.label), result.recording)
    return _row(plan, o.as_dict(), str(CaseName(plan.width_mm, plan.force_n, o.label)))


def _trial_job_packed(job: tuple[Path, ObjectSpec, PlannedTrial, int, TrialConfig]) -> tuple[dict, dict[str, bytes]]:
    """``_trial_job`` on a cluster worker: the case is written to a scratch folder and sent back as
    bytes, so the driver's ``--out`` need not be visible to the workers."""
    _root, spec, plan, image_size, config = job
    with tempfile.TemporaryDirectory(prefix="graspstate-trial-") as scratch:
        row = _trial_job((Path(scratch), spec, plan, image_size, config))
        folder = Path(scratch) / spec.name / row["case"]
        files = {p.relative_to(folder).as_posix(): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}
    return row, files


def _place_case(root: Path, object_name: str, case: str, files: dict[str, bytes]) -> None:
    """Write a case received from a worker like ``write_case`` does: a hidden folder, then a rename."""
    def fill(tmp: Path) -> None:
        for name, data in files.items():
            (tmp / name).parent.mkdir(parents=True, exist_ok=True)
            (tmp / name).write_bytes(data)

    atomic.write_dir(root / object_name / case, fill, replace=False)


def _row(plan: PlannedTrial, outcome: dict, case: str) -> dict:
    row = {"object": plan.object, "trial": plan.index, "case": case, "seed": plan.seed,
           "width_mm": plan.width_mm, "force_n": plan.force_n, "target_label": plan.target_label,
           "mechanism": plan.mechanism}
    row.update({k: outcome[k] for k in OUTCOME_FIELDS[:-1]})
    row["label"] = int(row["label"])
    return row


def _row_from_disk(plan: PlannedTrial, folder: Path) -> dict:
    values = np.load(folder / f"{OUTCOME_EXTRA}.npy")
    outcome = dict(zip(OUTCOME_FIELDS, values.tolist()))
    return _row(plan, outcome, folder.name)


def _pool_map(fn, jobs: list, workers: int, desc: str, progress: bool, opts: GenerateOptions | None = None):
    """Yield fn(job) results as they finish: in-process for one worker, else spawned processes, or
    the Ray cluster's workers when ``opts.executor`` is "ray"."""
    bar = tqdm(total=len(jobs), desc=desc, disable=not progress, unit="trial")
    try:
        if opts is not None and opts.executor == "ray":
            for result in ray_map(fn, jobs, address=opts.address, local_cpus=workers):
                yield result
                bar.update()
            return
        if workers == 1 or len(jobs) <= 1:
            for job in jobs:
                yield fn(job)
                bar.update()
            return
        # forkserver: workers fork from a clean server process that has imported the simulator once,
        # so they start fast and inherit no OpenGL context from this process. An executor, not a
        # Pool: a Pool replaces a worker that dies and waits for its lost trial forever; the
        # executor reports it (BrokenProcessPool).
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["graspstate.sim.generate"])
        pool = ProcessPoolExecutor(min(workers, len(jobs)), mp_context=ctx)
        try:
            for future in as_completed([pool.submit(fn, job) for job in jobs]):
                yield future.result()
                bar.update()
        except BrokenProcessPool as exc:
            raise WorkerDied(f"{desc}: a worker process died ({exc}); the trials finished so far are on disk, "
                             "and the same command resumes from them") from None
        finally:
            pool.shutdown(wait=False, cancel_futures=True)  # an error or an early stop leaves no queued trial
    finally:
        bar.close()


class WorkerDied(RuntimeError):
    """A simulator worker process ended without returning its trial (killed, out of memory, crashed)."""


def calibrate_objects(root: Path, specs: list[ObjectSpec], opts: GenerateOptions, config: TrialConfig) -> dict[str, Calibration]:
    """Force sweeps of the objects not yet calibrated under ``root`` (cached in calibration.json)."""
    path = root / CALIBRATION_JSON
    as_json = lambda obj: json.loads(json.dumps(obj))  # noqa: E731 - compare like the cached JSON
    key = as_json({"seed": opts.seed, "config": asdict(config), "forces": list(CALIBRATION_FORCES)})
    cached = json.loads(path.read_text()) if path.exists() else {}
    cals = {}
    todo = []
    for spec in specs:
        entry = cached.get(spec.name)
        if entry and entry.get("key") == key and entry.get("spec") == as_json(asdict(spec)):
            cals[spec.name] = Calibration(**{k: tuple(v) if isinstance(v, list) else v for k, v in entry["calibration"].items()})
        else:
            todo.append(spec)
    jobs = [(s, f, trial_seed(opts.seed, s.name, 1_000_000 + j), config) for s in todo for j, f in enumerate(CALIBRATION_FORCES)]
    outcomes = list(_pool_map(_calibration_job_indexed, list(enumerate(jobs)), opts.workers, "calibrate", opts.progress,
                              opts))
    outcomes.sort(key=lambda t: t[0])
    n = len(CALIBRATION_FORCES)
    for i, spec in enumerate(todo):
        sweep = [o for _, o in outcomes[i * n:(i + 1) * n]]
        cals[spec.name] = Calibration.from_sweep(spec, CALIBRATION_FORCES, sweep, config)
        cached[spec.name] = {"key": key, "spec": asdict(spec), "calibration": asdict(cals[spec.name])}
    if todo:
        atomic_write_text(path, json.dumps(cached, indent=1))
    return cals


def _calibration_job_indexed(item: tuple[int, tuple]) -> tuple[int, TrialOutcome]:
    i, job = item
    return i, _calibration_job(job)


def run_settings(options: GenerateOptions, config: TrialConfig, specs: list[ObjectSpec] = ()) -> dict:
    """What must stay the same for a resumed run to add to an existing dataset; ``objects`` maps
    each object to a hash of its catalogue entry (a changed ``--catalogue`` changes it)."""
    settings = {"seed": options.seed, "image_size": options.image_size, "trial_config": asdict(config),
            "objects": {s.name: object_hash(asdict(s)) for s in specs}}
    if options.near_limit_share:  # absent when 0: datasets made before the option resume as before
        settings["near_limit_share"] = options.near_limit_share
    return settings


def check_writable_dataset(root: Path) -> dict | None:
    """The folder's manifest; refuse a folder that holds something but no manifest (a foreign dataset)."""
    doc = read_manifest(root)
    if doc is None:
        ours = {CALIBRATION_JSON, MANIFEST_CSV, LOCK_FILE}  # what a first run writes before its manifest
        foreign = sorted(p.name for p in root.iterdir() if p.name not in ours and not p.name.startswith("."))
        if foreign:
            raise UserError(root, f"holds {len(foreign)} entr{'y' if len(foreign) == 1 else 'ies'} "
                                  f"(e.g. {foreign[0]!r}) but no {MANIFEST_JSON}: not a dataset written by "
                                  "graspstate simulate; use an empty or new --out")
    return doc


def check_resumable(root: Path, settings: dict, doc: dict | None = None) -> None:
    """Refuse to mix settings in one dataset: a rerun may add trials or objects, nothing else."""
    path = root / MANIFEST_JSON
    doc = read_manifest(root) if doc is None else doc
    if doc is None:
        return
    previous = doc["settings"]
    share, before = settings.get("near_limit_share", 0.0), previous.get("near_limit_share", 0.0)
    if share != before:
        raise UserError(path, f"this dataset was planned with near_limit_share {before!r}, not {share!r}; "
                              "resume with the same settings or use a new --out")
    for name, digest in settings.get("objects", {}).items():
        old = previous.get("objects", {}).get(name)
        if old is not None and old != digest:
            raise UserError(path, f"object {name!r} was generated from a different catalogue entry "
                                  f"(hash {old} there, {digest} now: a changed --catalogue); "
                                  "use the same catalogue or a new --out")
    for key, value in settings.items():
        value = json.loads(json.dumps(value))
        if key != "objects" and key in previous and previous[key] != value:
            what = "trial config" if key == "trial_config" else key
            if isinstance(value, dict) and isinstance(previous[key], dict):
                diff = "; ".join(f"{k}: {previous[key].get(k, '<absent>')!r} there, {value.get(k, '<absent>')!r} now"
                                 for k in sorted(set(value) | set(previous[key]))
                                 if previous[key].get(k, "<absent>") != value.get(k, "<absent>"))
            else:
                diff = f"{previous[key]!r} there, {value!r} now"
            raise UserError(path, f"this dataset was generated with a different {what} ({diff}); "
                                  "resume with the same settings or use a new --out")


def write_manifest(root: Path, rows: list[dict], split: dict, calibration: dict[str, Calibration],
                   settings: dict) -> None:
    """manifest.json (settings + split + calibration + rows) and manifest.csv (rows), atomically."""
    rows = sorted(rows, key=lambda r: (r["object"], r["trial"]))
    held = set(split["test"])
    for r in rows:
        r["held_out"] = r["object"] in held
    doc = {"format": "graspstate-sim-dataset", "config_hash": config_hash(settings), "settings": settings,
           "split": split, "calibration": {k: asdict(v) for k, v in calibration.items()}, "trials": rows}
    atomic_write_text(root / MANIFEST_JSON, json.dumps(doc, indent=1))
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(MANIFEST_COLUMNS), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    atomic_write_text(root / MANIFEST_CSV, buf.getvalue())


def simulate(out: os.PathLike | str, objects: list[str] | None = None, options: GenerateOptions = GenerateOptions(),
             config: TrialConfig = TrialConfig(), catalogue: Catalogue | None = None) -> list[dict]:
    """Generate (or resume) a simulated GSA dataset under ``out``; returns the manifest rows."""
    root = Path(out)
    catalogue = catalogue or load_catalogue()
    specs = catalogue.select(objects)
    held = list(catalogue.held_out if options.held_out is None else options.held_out)
    for name in held:
        catalogue.get(name)  # unknown held-out names fail here, naming the catalogue's objects
    split = {"train": [n for n in catalogue.objects if n not in held], "test": held}
    root.mkdir(parents=True, exist_ok=True)
    check_writable_dataset(root)  # before the lock file: a foreign folder is left exactly as it was
    with _dataset_lock(root):
        return _simulate_locked(root, specs, split, options, config)


@contextlib.contextmanager
def _dataset_lock(root: Path):
    """One writer per dataset folder: a second ``simulate`` into it is refused, not interleaved."""
    with open(root / LOCK_FILE, "a") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise UserError(root, "another graspstate simulate is writing into this folder") from None
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def _simulate_locked(root: Path, specs: list[ObjectSpec], split: dict, options: GenerateOptions,
                     config: TrialConfig) -> list[dict]:
    doc = check_writable_dataset(root)
    # With the lock held, every temporary here is a killed run's leftover (legacy names included).
    for stale in sorted(root.glob(f"{TMP_PREFIX}*")) + sorted(root.glob(f"*/{TMP_PREFIX}*")):
        shutil.rmtree(stale) if stale.is_dir() else stale.unlink()
    settings = run_settings(options, config, specs)
    check_resumable(root, settings, doc)
    if doc is not None:  # objects of earlier runs stay in the manifest, with their hashes
        settings["objects"] = {**doc["settings"].get("objects", {}), **settings["objects"]}
    kept = [r for r in (doc or {}).get("trials", []) if r.get("object") not in {s.name for s in specs}]
    cals = calibrate_objects(root, specs, options, config)
    plans = [p for s in specs for p in plan_object(s, cals[s.name], options.trials_per_object, options.seed,
                                         options.near_limit_share)]
    by_name = {s.name: s for s in specs}
    rows, todo = list(kept), []
    for p in plans:
        folder = existing_case(root, p)
        if folder is not None and (folder / f"{OUTCOME_EXTRA}.npy").exists():
            rows.append(_row_from_disk(p, folder))
        else:
            todo.append((root, by_name[p.object], p, options.image_size, config))
    write_manifest(root, rows, split, cals, settings)
    on_ray = options.executor == "ray"
    job = _trial_job_packed if on_ray else _trial_job
    for i, row in enumerate(_pool_map(job, todo, options.workers, "simulate", options.progress, options)):
        if on_ray:
            row, files = row
            _place_case(root, row["object"], row["case"], files)
        rows.append(row)
        if i % 10 == 9 or i == len(todo) - 1:
            write_manifest(root, rows, split, cals, settings)
    return sorted(rows, key=lambda r: (r["object"], r["trial"]))


def format_summary(rows: list[dict]) -> str:
    """Per-object label counts (sliding / appropriate / excessive) and the held-out marks."""
    counts: dict[str, list[int]] = {}
    held: dict[str, bool] = {}
    for r in rows:
        counts.setdefault(r["object"], [0, 0, 0])[int(r["label"])] += 1
        held[r["object"]] = bool(r.get("held_out", False))
    lines = [f"{'object':14s} {'sliding':>8s} {'approp.':>8s} {'excess.':>8s}  split"]
    for name in sorted(counts):
        s, a, e = counts[name]
        lines.append(f"{name:14s} {s:8d} {a:8d} {e:8d}  {'test' if held[name] else 'train'}")
    tot = np.sum(list(counts.values()), axis=0) if counts else np.zeros(3, int)
    lines.append(f"{'total':14s} {tot[0]:8d} {tot[1]:8d} {tot[2]:8d}")
    return "\n".join(lines)
