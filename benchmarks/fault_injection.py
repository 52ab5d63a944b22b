"""Kill -9 graspstate at random points of simulate, train, sweep and export, resume, and check the result.

For each job a reference runs uninterrupted. Then, per episode, the job starts in a fresh folder,
is killed with SIGKILL (its whole process group, simulate's workers included) after a random delay,
checked, resumed, killed again, checked, and resumed to the end. After every kill:

- **half-written visible**: every file a reader would see (no path part starting with ``.``) must
  parse completely: JSON/JSONL/YAML/CSV, ``.npy``, JPG/PNG (decoded), ``.safetensors``, ``.pt``,
  ``.onnx`` (``onnx.checker``); a simulated case folder must be whole (both time lists, the outcome);
- **lost**: a file that was visible before the kill and is gone after it (a failed write that removed
  what was there; files the job itself replaces are re-checked, not counted, when they reappear).

After the final resume the folder must hold exactly the reference's files (**lost** / **extra**), and
every one must hold the same data (**mismatched**): tensors compared (``.npy``, decoded JPG/PNG
pixels, safetensors, the model/optimizer tensors of ``.pt``, ONNX initializers), JSON/CSV compared
with timing fields (seconds, latency, dates) left out. Printed: kills, files checked, and the counts.

    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/fault_injection.py          # >= 20 kills
    MUJOCO_GL=egl PYTHONPATH=src .venv/bin/python benchmarks/fault_injection.py --jobs export --kills 2
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))  # tests.factories

TIMING = re.compile(r"(second|latency|elapsed|_ms$|^time$|date|generated|throughput|per_s|tick_ms|duration)", re.I)
STARTUP_S = 4.0  # a resumed command's imports before it touches the folder again
SKIP_NAMES = re.compile(r"(events\.out\.tfevents|\.lock$)")


# ------------------------------------------------------------------ reading every kind of output


def visible_files(root: Path) -> list[Path]:
    """Files a reader sees: no hidden part below ``root``, no TensorBoard events, no lock files."""
    if not root.exists():
        return []
    out = []
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root)
        if p.is_file() and not any(part.startswith(".") for part in rel.parts) and not SKIP_NAMES.search(p.name):
            out.append(p)
    return out


def load(path: Path):
    """The file's content as comparable data; raises when the file is incomplete or corrupt."""
    suffix = path.suffix.lower()
    if suffix == ".json":
        return json.loads(path.read_bytes())
    if suffix == ".jsonl":
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    if suffix in (".yaml", ".yml"):
        import yaml

        return yaml.safe_load(path.read_text())
    if suffix == ".csv":
        rows = list(csv.reader(io.StringIO(path.read_text())))
        if rows and any(len(r) != len(rows[0]) for r in rows):
            raise ValueError("rows of different lengths")
        return rows
    if suffix == ".npy":
        return np.load(path, allow_pickle=False)
    if suffix in (".jpg", ".png"):
        from PIL import Image

        with Image.open(path) as im:
            im.load()
            return np.asarray(im)
    if suffix == ".safetensors":
        from safetensors.torch import load_file

        return load_file(str(path))
    if suffix == ".pt":
        import torch

        state = torch.load(path, map_location="cpu", weights_only=False)
        return {k: state[k] for k in ("model", "optimizer") if k in state}
    if suffix == ".onnx":
        import onnx
        from onnx import numpy_helper

        model = onnx.load(str(path))
        onnx.checker.check_model(model)
        return {t.name: numpy_helper.to_array(t) for t in model.graph.initializer}
    return path.read_bytes().decode("utf-8")


def half_case_folders(root: Path) -> list[str]:
    """Simulated case folders visible without all their parts (a half-written case)."""
    bad = []
    for outcome_dir in sorted(p for p in root.glob("*/*") if p.is_dir() and not p.name.startswith(".")
                              and not p.parent.name.startswith(".")):
        if (outcome_dir / "visual").is_dir() or (outcome_dir / "tactile").is_dir():
            need = [outcome_dir / "visual" / "visual_time_list.npy", outcome_dir / "tactile" / "tactile_time_list.npy"]
            if (root / "manifest.json").exists():
                need.append(outcome_dir / "trial_outcome.npy")
            if not all(p.exists() for p in need):
                bad.append(str(outcome_dir))
    return bad


def _strip_timing(value):
    if isinstance(value, dict):
        return {k: _strip_timing(v) for k, v in value.items() if not TIMING.search(str(k))}
    if isinstance(value, list):
        return [_strip_timing(v) for v in value]
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    return value


def same(a, b, name: str) -> bool:
    """Equal data: tensors exactly (NaN equal to NaN), documents without their timing fields."""
    import torch

    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return isinstance(a, np.ndarray) and isinstance(b, np.ndarray) and a.shape == b.shape and \
            a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        return isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor) and a.shape == b.shape and \
            a.dtype == b.dtype and bool(torch.equal(a, b) or (a.is_floating_point() and
                                                              torch.allclose(a, b, rtol=0, atol=0, equal_nan=True)))
    if isinstance(a, dict) and isinstance(b, dict):
        a, b = _strip_timing(a), _strip_timing(b)
        return a.keys() == b.keys() and all(same(a[k], b[k], name) for k in a)
    if name.endswith(".csv") and isinstance(a, list) and isinstance(b, list):  # rows; timing columns dropped
        if not (a and b):
            return a == b
        keep = [i for i, h in enumerate(a[0]) if not TIMING.search(h)]
        return a[0] == b[0] and [[r[i] for i in keep] for r in a] == [[r[i] for i in keep] for r in b]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y, name) for x, y in zip(a, b))
    if isinstance(a, str) and isinstance(b, str) and name.endswith(".md"):
        strip = lambda s: [ln for ln in s.splitlines() if not TIMING.search(ln)]  # noqa: E731
        return strip(a) == strip(b)
    return _strip_timing(a) == _strip_timing(b)


# ------------------------------------------------------------------ the jobs


class Job:
    """One command: how to start it in a folder, how to resume it, what folders it writes."""

    def __init__(self, name: str, start, resume, outputs, prepare=None):
        self.name, self.start, self.resume, self.outputs, self.prepare = name, start, resume, outputs, prepare


def make_jobs(work: Path) -> dict[str, Job]:
    from tests.factories import write_tiny_dataset

    data = write_tiny_dataset(work / "data", image_size=16)
    train_yaml = work / "train.yaml"
    train_yaml.write_text(json.dumps({
        "model": "compact_c3d", "model_config": {"width": 4}, "data": str(data), "image_size": 16, "batch_size": 4,
        "epochs": 2, "checkpoint_every_steps": 1, "seed": 3, "device": "cpu"}))
    sweep_yaml = work / "sweep.yaml"
    sweep_yaml.write_text(json.dumps({"model": "compact_c3d", "model_config": {"width": 4}, "batch_size": 4,
                                      "device": "cpu", "seed": 1}))

    def simulate(out):
        return ["simulate", "--out", str(out / "sim"), "--objects", "cake_box", "foam_cube", "--trials-per-object", "3",
                "--image-size", "16", "--workers", "2", "--no-progress"]

    def train(out, resume=False):
        return ["train", "--config", str(train_yaml), "--out", str(out / "run"), "--cache-dir", str(out / "cache"),
                "--no-progress", *(["--resume"] if resume else [])]

    def sweep(out):
        return ["sweep", "--table", "modality", "--data", str(data), "--out", str(out / "sweep"), "--config",
                str(sweep_yaml), "--scale", "epochs=1,fraction=0.5,image_cap=16", "--cache-dir", str(out / "cache"),
                "--no-progress"]

    checkpoint = work / "checkpoint"

    def export(out):
        return ["export", "--checkpoint", str(checkpoint / "run" / "best"), "--out", str(out / "onnx" / "m.onnx")]

    def prepare_export(out):
        # a good export of another model is already there: a killed or failed export must keep it whole
        if not (checkpoint / "run" / "best").exists():
            run([*train(checkpoint)])
        run(["export", "--model", "compact_c3d", "--image-size", "16", "--out", str(out / "onnx" / "m.onnx"),
             "--no-verify"])

    return {
        "simulate": Job("simulate", simulate, simulate, ["sim"]),
        "train": Job("train", lambda o: train(o), lambda o: train(o, True), ["run", "cache"]),
        "sweep": Job("sweep", sweep, sweep, ["sweep", "cache"]),
        "export": Job("export", export, export, ["onnx"], prepare_export),
    }


def _env() -> dict:
    return {**os.environ, "PYTHONPATH": str(REPO / "src"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}


def run(argv: list[str]) -> float:
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "graspstate", *argv], env=_env(), cwd=REPO,
                          capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"graspstate {' '.join(argv)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    return time.monotonic() - started


def run_and_kill(argv: list[str], delay: float) -> tuple[bool, float]:
    """Start ``argv``; SIGKILL its process group after ``delay`` s. (killed, seconds it ran)."""
    started = time.monotonic()
    proc = subprocess.Popen([sys.executable, "-m", "graspstate", *argv], env=_env(), cwd=REPO,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        proc.wait(timeout=delay)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        return True, time.monotonic() - started
    if proc.returncode != 0:
        raise RuntimeError(f"graspstate {' '.join(argv)} exited {proc.returncode}:\n{proc.stderr.read()[-2000:]}")
    return False, time.monotonic() - started


# ------------------------------------------------------------------ checks


class Tally:
    def __init__(self):
        self.kills = self.checked = self.half = self.lost = self.extra = self.mismatched = self.compared = 0
        self.notes: list[str] = []

    def note(self, text: str) -> None:
        self.notes.append(text)
        print("  " + text, flush=True)


def snapshot(folders: list[Path], tally: Tally) -> set[str]:
    """Check every visible file and case folder now; the set of visible files."""
    seen = set()
    for folder in folders:
        for p in visible_files(folder):
            seen.add(str(p))
            tally.checked += 1
            try:
                load(p)
            except Exception as exc:  # noqa: BLE001 - any failure to read is a half-written file
                tally.half += 1
                tally.note(f"half-written: {p} ({type(exc).__name__}: {str(exc)[:120]})")
        for case in half_case_folders(folder):
            tally.half += 1
            tally.note(f"half-written case folder: {case}")
    return seen


def compare(ref: Path, out: Path, names: list[str], tally: Tally) -> None:
    for name in names:
        a = {str(p.relative_to(ref / name)): p for p in visible_files(ref / name)}
        b = {str(p.relative_to(out / name)): p for p in visible_files(out / name)}
        for rel in sorted(set(a) - set(b)):
            tally.lost += 1
            tally.note(f"lost: {out / name / rel}")
        for rel in sorted(set(b) - set(a)):
            tally.extra += 1
            tally.note(f"extra: {out / name / rel}")
        for rel in sorted(set(a) & set(b)):
            tally.compared += 1
            if not same(load(a[rel]), load(b[rel]), rel):
                tally.mismatched += 1
                tally.note(f"differs from the uninterrupted run: {out / name / rel}")


def episode(job: Job, ref: Path, out: Path, durations: dict, kills: int, rng: random.Random, tally: Tally) -> None:
    """Kill ``kills`` times (each resume after the first), then resume to the end and compare.

    The kill delay is drawn over the run time still expected (the machine's load changes it: a run
    that ends before its kill shortens the estimate for the next ones)."""
    if job.prepare:
        job.prepare(out)
    folders = [out / o for o in job.outputs]
    before = snapshot(folders, tally)
    argv = job.start(out)
    remaining = durations[job.name]
    for _ in range(kills):
        delay = rng.uniform(0.15, 0.9) * remaining
        killed, ran = run_and_kill(argv, delay)
        tally.kills += killed
        if not killed:
            durations[job.name] = min(durations[job.name], ran)
        remaining = max(remaining - ran, 0.0) + STARTUP_S
        after = snapshot(folders, tally)
        if job.name == "export":  # the one file it replaces: must never vanish
            for gone in sorted(before - after):
                tally.lost += 1
                tally.note(f"lost by a killed export: {gone}")
        print(f"  {job.name}: {'killed' if killed else 'finished before the kill'} after {ran:.1f} s; "
              f"{len(after)} visible file(s) checked", flush=True)
        before = after
        argv = job.resume(out)
        if not killed:
            break
    run(job.resume(out))
    compare(ref, out, job.outputs, tally)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", nargs="+", default=["simulate", "train", "sweep", "export"])
    parser.add_argument("--kills", type=int, default=20, help="at least this many SIGKILLs in all")
    parser.add_argument("--per-episode", type=int, default=2, help="kills before each episode's final resume")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--work", help="folder for the runs (default: a temporary one, removed)")
    args = parser.parse_args(argv)
    rng = random.Random(args.seed)
    work = Path(args.work) if args.work else Path(tempfile.mkdtemp(prefix="graspstate-faults-"))
    tally = Tally()
    started = time.monotonic()
    try:
        jobs = make_jobs(work)
        refs, durations = {}, {}
        for name in args.jobs:
            job = jobs[name]
            # runs happen in one folder per job, so paths recorded in outputs (configs, caches) agree;
            # the uninterrupted reference is moved aside once done
            here = work / f"run-{name}"
            if job.prepare:
                job.prepare(here)
            t0 = time.monotonic()
            run(job.start(here))
            durations[name] = time.monotonic() - t0
            refs[name] = here.rename(work / f"ref-{name}")
            print(f"reference {name}: {durations[name]:.1f} s", flush=True)
        k = 0
        while tally.kills < args.kills:
            name = args.jobs[k % len(args.jobs)]
            out = work / f"run-{name}"
            shutil.rmtree(out, ignore_errors=True)
            print(f"episode {k}: {name}", flush=True)
            episode(jobs[name], refs[name], out, durations, args.per_episode, rng, tally)
            shutil.rmtree(out, ignore_errors=True)
            k += 1
            if k > 4 * args.kills:
                raise RuntimeError("the jobs finish before the kill too often: no kills landed")
    finally:
        if not args.work:
            shutil.rmtree(work, ignore_errors=True)
    print(f"\n{tally.kills} kills (SIGKILL) over {k} episode(s) of {', '.join(args.jobs)} in "
          f"{time.monotonic() - started:.0f} s")
    print(f"{tally.checked} visible file reads after kills: {tally.half} half-written")
    print(f"final folders vs uninterrupted runs: {tally.compared} files compared, {tally.lost} lost, "
          f"{tally.extra} extra, {tally.mismatched} with different data")
    return 0 if not (tally.half or tally.lost or tally.extra or tally.mismatched) else 1


if __name__ == "__main__":
    raise SystemExit(main())
